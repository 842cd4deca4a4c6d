"""Direct illumination with a general BRDF: light sampling, BRDF sampling and their MIS.

One shading point in, one `(3,)` estimate out; `render_direct` batches it over a camera image.
"""

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int

from .. import warp
from ..estimators import Estimate
from ._camera import camera_ray
from ._film import render_passes
from ._geometry import offset_origin
from ._nee import LIGHT_DIMENSION, emission_weight, light_sample, vertex
from ._scene import Scene, closest_hit, emitted_radiance, material_sample

STRATEGIES = ("light", "brdf", "mis")
"""Direct-illumination strategies: light sampling, BRDF sampling, and their MIS combination."""


def _check_options(scene: Scene, strategy: str, heuristic: str, light_samples: int) -> None:
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}.")
    if heuristic not in ("balance", "power"):
        raise ValueError(f"heuristic must be 'balance' or 'power', got {heuristic!r}.")
    if not isinstance(light_samples, int) or isinstance(light_samples, bool) or light_samples < 1:
        raise ValueError(f"light_samples must be a positive int, got {light_samples!r}.")
    emitters = scene.emitters
    has_lights = emitters is not None and emitters.num_emitters > 0
    if strategy in ("light", "mis") and not has_lights:
        raise ValueError(f"strategy {strategy!r} needs a scene with area emitters.")
    if strategy == "light" and emitters is not None and emitters.environment is not None:
        raise ValueError(
            "strategy 'light' cannot see the environment (light sampling does not sample it); "
            "use 'brdf' or 'mis'."
        )


def direct_dimension(scene: Scene, *, strategy: str = "mis", light_samples: int = 1) -> int:
    """Uniforms one `direct_illumination` call reads (static int).

    `"light"`: `3 * light_samples`; `"brdf"`: `scene.material_dimension`; `"mis"`: both, light
    blocks first.
    """
    _check_options(scene, strategy, "balance", light_samples)
    light = LIGHT_DIMENSION * light_samples if strategy in ("light", "mis") else 0
    brdf = scene.material_dimension if strategy in ("brdf", "mis") else 0
    return light + brdf


def _stratify_light_uniforms(u: Array, light_samples: int) -> Array:
    """Block j of k reads u[1] in the jittered stratum [j/k, (j+1)/k) (k x 1 x 1 strata)."""
    blocks = u.reshape(light_samples, LIGHT_DIMENSION)
    strata = jnp.arange(light_samples, dtype=u.dtype)
    first = (strata + blocks[:, 1]) / light_samples
    # Rounding in the top stratum can reach 1.0; the warps expect [0, 1).
    first = jnp.minimum(first, jnp.asarray(1.0, u.dtype) - jnp.finfo(u.dtype).epsneg)
    return blocks.at[:, 1].set(first)


def direct_illumination(
    scene: Scene,
    position: Float[ArrayLike, "3"],
    normal: Float[ArrayLike, "3"],
    wo_world: Float[ArrayLike, "3"],
    material_index: Int[ArrayLike, ""],
    u: Float[ArrayLike, " dimension"],
    *,
    strategy: str = "mis",
    heuristic: str = "balance",
    light_samples: int = 1,
) -> Float[Array, "3"]:
    """One primary estimate of the reflected direct radiance at a surface point, shape `(3,)`.

    L_r(x, wo) = ∫_{H²(n)} f(wo, wi) L_e(x ← wi) V cos θ_i dω_i (solid-angle measure), where
    L_e is the one-sided emission of the scene's area emitters (plus the environment for
    `"brdf"`/`"mis"`) and V visibility. The expectation over uniform `u` is L_r.

    Strategies (u layout: `light_samples` blocks of 3 light uniforms, then
    `scene.material_dimension` BRDF uniforms; total `direct_dimension(...)`):

    * `"light"`: k = `light_samples` points from `sample_emitter` (per-unit-solid-angle pdf
      p_l); in block j, `u[1]` is moved into the stratum [j/k, (j+1)/k) so the k samples
      stratify the light's first surface coordinate; estimate (1/k) Σ_j f L V cos / p_l.
    * `"brdf"`: wi from `material_sample` (pdf p_b); the ray's first hit adds its emission
      (front side of an emitter, or the environment on a miss): f cos / p_b · L_e.
    * `"mis"`: both, combined with Veach's multi-sample MIS with counts (k, 1) and the
      `heuristic` (`jaxmc.estimators.mis_weights`): w_l = (k p_l)^β / ((k p_l)^β + p_b^β),
      w_b = p_b^β / ((k p_l)^β + p_b^β), β = 1 (balance) or 2 (power). A Dirac BRDF sample
      gets w_b = 1 and the light samples of a Dirac material contribute 0 (light sampling can
      never produce a Dirac direction). The environment is never light-sampled: w_b = 1 there.

    With `"light"` a Dirac material (`Mirror`) gives 0: light sampling cannot reach a Dirac
    lobe, so that strategy is biased there (use `"brdf"` or `"mis"`).

    Args:
        scene: the `Scene`.
        position: the shading point `(3,)` on a surface.
        normal: unit normal `(3,)` on the side of the viewer (e.g. `Hit.normal`); the shading
            frame is `warp.coordinate_system(normal)`.
        wo_world: unit direction toward the viewer `(3,)`, world frame.
        material_index: the point's material index, int `()`.
        u: uniforms in [0, 1), shape `(direct_dimension(scene, strategy=..., ...),)`.
        strategy: `"light"`, `"brdf"` or `"mis"` (static).
        heuristic: `"balance"` or `"power"` (static; used by `"mis"` only).
        light_samples: light samples k per call (static int ≥ 1).
    """
    dimension = direct_dimension(scene, strategy=strategy, light_samples=light_samples)
    _check_options(scene, strategy, heuristic, light_samples)
    position = jnp.asarray(position)
    if not jnp.issubdtype(position.dtype, jnp.floating):
        position = position.astype(jnp.zeros(()).dtype)
    dtype = position.dtype
    normal = jnp.asarray(normal, dtype)
    wo_world = jnp.asarray(wo_world, dtype)
    u = jnp.asarray(u, dtype)
    for name, value in (("position", position), ("normal", normal), ("wo_world", wo_world)):
        if value.shape != (3,):
            raise ValueError(f"{name} must have shape (3,), got {value.shape}.")
    if u.shape != (dimension,):
        raise ValueError(f"u must have shape ({dimension},), got {u.shape}.")
    at = vertex(scene, position, normal, wo_world, material_index)
    mis = strategy == "mis"
    counts = (float(light_samples), 1.0)
    total = jnp.zeros(3, dtype)

    if strategy in ("light", "mis"):
        light_u = _stratify_light_uniforms(u[: LIGHT_DIMENSION * light_samples], light_samples)

        def light_contribution(block: Array) -> Array:
            # (1/k) sum_j w_l f L cos / p_l: the mean over the blocks supplies the 1/k.
            return light_sample(scene, at, block, mis=mis, counts=counts, heuristic=heuristic)

        total = total + jnp.mean(jax.vmap(light_contribution)(light_u), axis=0)

    if strategy in ("brdf", "mis"):
        brdf_u = u[dimension - scene.material_dimension :]
        sample = material_sample(scene, at.material, at.wo, brdf_u)
        wi_world = warp.to_world(at.frame, sample.wi.astype(dtype))
        hit = closest_hit(scene, offset_origin(position, normal, wi_world), wi_world)
        value = sample.weight.astype(dtype) * emitted_radiance(scene, hit, wi_world).astype(dtype)
        if mis:
            value = value * emission_weight(
                scene, at, hit, sample.pdf, counts=counts, heuristic=heuristic
            )
        total = total + jnp.where(sample.pdf > 0.0, value, 0.0)
    return total


@dataclasses.dataclass(frozen=True)
class DirectIntegrand:
    """`render_direct`'s pixel integrand (a `_film.PixelIntegrand`).

    Primary sample space of one camera sample: the film point (2), then the surface
    coordinates (u[1], u[2]) of each of the k light blocks (2 each), then the k emitter choices
    (u[0] of each block), then the BRDF uniforms; `direct_illumination` gets them in its own
    layout. Ordered so that a design that stratifies pairs of coordinates
    (`padded_stratified`) stratifies the film and every light's surface.
    """

    strategy: str
    heuristic: str
    light_samples: int

    def dimension(self, scene: Scene) -> int:
        return 2 + direct_dimension(scene, strategy=self.strategy, light_samples=self.light_samples)

    def build(self, scene: Scene) -> Callable[[Array, Array], Array]:
        camera = scene.camera
        blocks = self.light_samples if self.strategy in ("light", "mis") else 0

        def integrand(pixel, u):
            origin, direction = camera_ray(camera, pixel, u[:2])
            surface = u[2 : 2 + 2 * blocks].reshape(blocks, 2)
            choice = u[2 + 2 * blocks : 2 + 3 * blocks].reshape(blocks, 1)
            light_u = jnp.concatenate([choice, surface], axis=1).reshape(-1)
            direct_u = jnp.concatenate([light_u, u[2 + 3 * blocks :]])
            hit = closest_hit(scene, origin, direction)
            seen = emitted_radiance(scene, hit, direction).astype(u.dtype)
            material = scene.material_of[jnp.maximum(hit.primitive, 0)]
            # A miss has no surface: shade a harmless stand-in so no NaN enters even the
            # discarded branch (gradients through `where` would see it).
            position = jnp.where(hit.valid, hit.position, jnp.zeros_like(hit.position))
            normal = jnp.where(hit.valid, hit.normal, -direction)
            reflected = direct_illumination(
                scene, position, normal, -direction, material, direct_u,
                strategy=self.strategy, heuristic=self.heuristic,
                light_samples=self.light_samples,
            )  # fmt: skip
            return seen + jnp.where(hit.valid, reflected, 0.0)

        return integrand


def render_direct(
    scene: Scene,
    samples_per_pixel: int,
    *,
    key,
    strategy: str = "mis",
    heuristic: str = "balance",
    light_samples: int = 1,
    points: Callable | None = None,
    samples_per_pass: int | None = None,
    chunk_pixels: int = 4096,
    progress: bool = False,
    on_pass: Callable[[int, float], None] | None = None,
    mesh=None,
) -> Estimate:
    """Direct-lighting image of the scene's camera, as one `Estimate` per pixel.

    Each pixel sample traces a primary ray through a box-filtered film point, takes the
    emission it sees directly (emitter front or environment) and adds `direct_illumination` at
    its first hit. The per-pixel integral is over the pixel area (normalised) × the direct
    uniforms (Lebesgue measure on the unit cube, `2 + direct_dimension(...)` coordinates laid
    out as in `DirectIntegrand`: film, each light's surface coordinates, the emitter choices,
    the BRDF's); the estimate is the mean of `samples_per_pixel` contributions, its error from
    their spread.

    The film loop is `render_path`'s: per pixel, `points(key_pixel, n, dimension)` drives the
    whole sample, in passes of `samples_per_pass` merged with `jaxmc.combine`.
    `jaxmc.points.stratified` is taken as `padded_stratified` (jittered m × m strata for the
    film and for each light's surface, `samples_per_pass = m²`). For stratified or QMC points
    the reported standard error treats the samples as iid, which over-estimates the true
    error of the mean (conservative).

    Args:
        scene: the `Scene` with a camera.
        samples_per_pixel: contributions per pixel (static int ≥ 2 for an error estimate).
        key: a typed key.
        strategy: as in `direct_illumination`.
        heuristic: as in `direct_illumination`.
        light_samples: as in `direct_illumination`.
        points: point-set function `(key, num_points, dimension, ...)`; default
            `jaxmc.points.independent`.
        samples_per_pass: samples per pixel per compiled pass (default: all, at most 64).
        chunk_pixels: pixels evaluated together (bounds memory: about
            `chunk_pixels * min(samples_per_pass, 4)` rays are alive at once).
        progress: show a tqdm bar over passes.
        on_pass: called as `on_pass(index, seconds)` after each pass, with its wall time.
        mesh: devices to split the pixels over (as in `jaxmc.integrate`: None, `"all"`,
            `"local"`, a sequence of devices or a `jax.sharding.Mesh`). Each device renders a
            contiguous block of pixels; a pixel's samples depend only on `key`, the pass and the
            pixel's index, so the image does not depend on the device count (up to rounding:
            see docs/scale.md). The result is replicated on every device.

    Returns:
        `Estimate` with `mean` and `standard_deviation` of shape `(height, width, 3)` and
        per-pixel `count`, `num_samples`, `num_invalid` of shape `(height, width, 1)` (so
        `standard_error` broadcasts to `(height, width, 3)`).
    """
    if scene.camera is None:
        raise ValueError("render_direct needs a scene with a camera.")
    _check_options(scene, strategy, heuristic, light_samples)
    return render_passes(
        scene, DirectIntegrand(strategy, heuristic, light_samples), samples_per_pixel, key=key,
        points=points, samples_per_pass=samples_per_pass, chunk_pixels=chunk_pixels,
        progress=progress, on_pass=on_pass, mesh=mesh, name="render_direct",
    )  # fmt: skip
