"""The next-event step: one light sample at a vertex, its BRDF value and MIS weight, and the
MIS weight of the BRDF-sampled ray that finds a light. Used by direct illumination, the path
tracer and distribution ray tracing, so that all three weigh the same two techniques the same
way (`jaxmc.estimators.mis_weights`, with one rule for zero densities).

A vertex is described by `Vertex`: its position and geometric normal (on the viewer's side),
the shading frame built from that normal, the outgoing direction in that frame, the material
index and whether the material is a Dirac (specular) one.
"""

from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .. import warp
from .._distributions._base import safe_divide
from ..estimators import mis_weights
from ._emitters import LightSampler
from ._geometry import Hit
from ._scene import Scene, apply_material, material_eval, material_pdf, visible

LIGHT_DIMENSION = 3
"""Uniforms one light sample reads (emitter choice, two for the point on it)."""


class Vertex(eqx.Module):
    """A surface point being shaded.

    Attributes:
        position: the point, `(3,)`.
        normal: unit geometric normal on the viewer's side, `(3,)`.
        frame: `warp.coordinate_system(normal)`, `(3, 3)`.
        wo: unit direction toward the viewer in `frame`, `(3,)`.
        material: material index, int `()`.
        is_delta: whether the material is a Dirac one (light sampling cannot reach it), `()`.
    """

    position: Float[Array, "3"]
    normal: Float[Array, "3"]
    frame: Float[Array, "3 3"]
    wo: Float[Array, "3"]
    material: Int[Array, ""]
    is_delta: Bool[Array, ""]


def vertex(scene: Scene, position: Array, normal: Array, wo_world: Array, material) -> Vertex:
    """The `Vertex` at `position` `(3,)` with geometric `normal` `(3,)` facing `wo_world`."""
    frame = warp.coordinate_system(normal)
    material = jnp.asarray(material)
    is_delta = apply_material(scene, material, lambda m: jnp.asarray(type(m).is_delta))
    return Vertex(position, normal, frame, warp.to_local(frame, wo_world), material, is_delta)


def light_sampler(scene: Scene) -> LightSampler:
    """The scene's light sampler (power selection, cone sampling of spheres, rectangles as
    `scene.rectangle_sampling` says)."""
    return LightSampler(scene.emitters, rectangle_sampling=scene.rectangle_sampling)


def light_sample(
    scene: Scene,
    at: Vertex,
    u: Float[Array, "3"],
    *,
    mis: bool,
    counts: tuple[float, float] = (1.0, 1.0),
    heuristic: str = "power",
    technique_pdf: Callable[[Array], Array] | None = None,
) -> Float[Array, "3"]:
    """One next-event estimate f L_e V cos / p_l at `at` (solid-angle measure), shape `(3,)`.

    With `mis`, times the light technique's weight against BRDF sampling
    (`mis_weights([p_l, p_b], counts, heuristic)[0]`, `counts` = (light samples, BRDF samples)
    of the combination). 0 for a Dirac material, an occluded or zero-density sample.
    `technique_pdf(wi_local) -> ()` replaces the material's density p_b when directions come
    from another technique (a guided mixture; None: the material's own sampling).
    """
    dtype = at.position.dtype
    sample = light_sampler(scene).sample(at.position, u)
    wi = warp.to_local(at.frame, sample.direction.astype(dtype))
    f = material_eval(scene, at.material, at.wo, wi)
    cosine = jnp.maximum(wi[2], 0.0)
    pdf = sample.pdf.astype(dtype)
    weight = jnp.ones((), dtype)
    if mis:
        if technique_pdf is None:
            brdf_pdf = material_pdf(scene, at.material, at.wo, wi)
        else:
            brdf_pdf = technique_pdf(wi)
        densities = jnp.stack([pdf, brdf_pdf.astype(dtype)])
        weight = mis_weights(densities, jnp.asarray(counts, dtype), heuristic)[0]
    seen = visible(scene, at.position, sample.point.astype(dtype), at.normal)
    value = f * sample.radiance.astype(dtype) * cosine * safe_divide(weight, pdf)
    return jnp.where(seen & (pdf > 0.0) & ~at.is_delta, value, 0.0)


def emission_weight(
    scene: Scene,
    at: Vertex,
    hit: Hit,
    brdf_pdf: Float[Array, ""],
    *,
    counts: tuple[float, float] = (1.0, 1.0),
    heuristic: str = "power",
) -> Float[Array, ""]:
    """MIS weight of the emission a BRDF-sampled ray from `at` finds at `hit`, shape `()`.

    `mis_weights([p_l, p_b], counts, heuristic)[1]` with p_l the density with which the light
    sampler would have chosen the hit point; 1 when the hit is not on an emitter (nothing else
    samples it: the environment, a miss) or the material is a Dirac one.
    """
    return emission_weight_from(
        scene, at.position, at.is_delta, hit, brdf_pdf, counts=counts, heuristic=heuristic
    )


def emission_weight_from(
    scene: Scene,
    position: Float[Array, "3"],
    is_delta: Bool[Array, ""],
    hit: Hit,
    brdf_pdf: Float[Array, ""],
    *,
    counts: tuple[float, float] = (1.0, 1.0),
    heuristic: str = "power",
) -> Float[Array, ""]:
    """`emission_weight` from the sampling vertex's `position` `(3,)` and `is_delta` `()`
    alone (all it depends on), for integrators that keep only those between steps."""
    dtype = position.dtype
    emitter = scene.emitter_of[jnp.maximum(hit.primitive, 0)]
    on_light = hit.valid & (emitter >= 0)
    light_pdf = light_sampler(scene).pdf(position, jnp.maximum(emitter, 0), hit.position)
    light_pdf = jnp.where(on_light, light_pdf.astype(dtype), 0.0)
    densities = jnp.stack([light_pdf, jnp.asarray(brdf_pdf, dtype)])
    weight = mis_weights(densities, jnp.asarray(counts, dtype), heuristic)[1]
    return jnp.where(is_delta | ~on_light, jnp.ones((), dtype), weight)
