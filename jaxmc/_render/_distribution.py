"""Distribution ray tracing (Cook et al. 1984, as in the lecture): a tree of secondary rays.

At every vertex the reflected radiance is split into direct lighting, estimated by
`direct_illumination` (light and BRDF samples combined by MIS, power heuristic), and indirect
lighting, estimated by `branching` secondary rays sampled from the BRDF; each secondary ray's
vertex repeats the split, and the emission found there is not counted again (direct lighting
already holds it). With `max_depth` vertices (Mitsuba's convention, as in `trace_path`), the
camera's vertex is level 1 and the tree has `branching^(k-1)` vertices on level k, so a camera
sample traces `(branching^(max_depth-1) - 1) / (branching - 1)` secondary rays.

Ad hoc termination: besides the depth limit, a secondary ray whose throughput (its weight in the
camera sample: the product of the BRDF weights `f cos / p` along the branch, divided by
`branching` per level) is below `threshold` in every channel is not traced. That drops the light
it and its subtree would have carried, so the
estimate is biased low whenever `threshold > 0` (measured in docs/render_path.md); `threshold =
0` keeps the depth-limited estimate unbiased.

Uniforms are laid out level by level; vertex j of level k reads `direct_dimension` uniforms for
its direct lighting, then `branching * material_dimension` for its secondary rays (none on the
last level), so the whole tree is a pure function of one point of [0,1)^dimension.
"""

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .. import warp
from ._direct import direct_dimension, direct_illumination
from ._geometry import offset_origin
from ._scene import Scene, closest_hit, emitted_radiance, material_sample


def _strategy(scene: Scene) -> str:
    lights = scene.emitters is not None and scene.emitters.num_emitters > 0
    return "mis" if lights else "brdf"


def check_distribution_options(max_depth: int, branching: int, threshold) -> None:
    """Raises ValueError for a bad depth, branching factor or threshold."""
    if not isinstance(max_depth, int) or isinstance(max_depth, bool) or max_depth < 1:
        raise ValueError(f"max_depth must be an int >= 1 (path vertices), got {max_depth!r}.")
    if not isinstance(branching, int) or isinstance(branching, bool) or branching < 1:
        raise ValueError(f"branching must be an int >= 1, got {branching!r}.")
    if isinstance(threshold, jax.Array) and threshold.shape == ():
        return  # traced or concrete array: the caller vouches for threshold >= 0
    if not (isinstance(threshold, (int, float)) and threshold >= 0.0):
        raise ValueError(f"threshold must be a number >= 0, got {threshold!r}.")


def _level_dimensions(scene: Scene, max_depth: int, branching: int) -> list[tuple[int, int]]:
    """(vertices, uniforms per vertex) for levels 1 .. max_depth - 1."""
    direct = direct_dimension(scene, strategy=_strategy(scene))
    levels = []
    for level in range(1, max_depth):
        secondary = branching * scene.material_dimension if level < max_depth - 1 else 0
        levels.append((branching ** (level - 1), direct + secondary))
    return levels


def distribution_dimension(scene: Scene, *, max_depth: int, branching: int) -> int:
    """Uniforms one camera sample's tree reads (film excluded), static int."""
    check_distribution_options(max_depth, branching, 0.0)
    return sum(count * size for count, size in _level_dimensions(scene, max_depth, branching))


def trace_distribution(
    scene: Scene,
    origin: Float[ArrayLike, "3"],
    direction: Float[ArrayLike, "3"],
    u: Float[ArrayLike, " dimension"],
    *,
    max_depth: int = 4,
    branching: int = 4,
    threshold: float | Float[ArrayLike, ""] = 0.0,
) -> Float[Array, "3"]:
    """Radiance `(3,)` arriving at `origin` from `direction`, by distribution ray tracing.

    One primary estimate of the same depth-limited path integral as `trace_path` (solid-angle
    measure per sampled direction; unbiased when `threshold == 0`). See the module docstring.

    Args:
        scene: the `Scene`.
        origin: the camera ray's origin, shape `(3,)`.
        direction: the camera ray's direction, shape `(3,)`.
        u: uniforms in [0, 1), shape `(distribution_dimension(scene, max_depth=...,
            branching=...),)`.
        max_depth: path vertices (static).
        branching: secondary rays per vertex (static).
        threshold: throughput below which a ray is not traced (biased when > 0); a Python
            number, or a scalar array (e.g. traced, so one program serves several thresholds).
    """
    check_distribution_options(max_depth, branching, threshold)
    origin = jnp.asarray(origin)
    dtype = origin.dtype
    direction = jnp.asarray(direction, dtype)
    u = jnp.asarray(u, dtype)
    levels = _level_dimensions(scene, max_depth, branching)
    expected = sum(count * size for count, size in levels)
    if u.shape != (expected,):
        raise ValueError(f"u must have shape ({expected},), got {u.shape}.")
    strategy = _strategy(scene)
    direct_dim = direct_dimension(scene, strategy=strategy)
    material_dim = scene.material_dimension

    hit = closest_hit(scene, origin, direction)
    radiance = emitted_radiance(scene, hit, direction).astype(dtype)
    hits = jax.tree.map(lambda leaf: leaf[None], hit)
    directions = direction[None]
    throughput = jnp.ones((1, 3), dtype)
    alive = hit.valid[None]
    offset = 0
    for level, (count, size) in enumerate(levels, start=1):
        block = u[offset : offset + count * size].reshape(count, size)
        offset += count * size
        material = scene.material_of[jnp.maximum(hits.primitive, 0)]
        position = jnp.where(alive[:, None], hits.position, 0.0)
        normal = jnp.where(alive[:, None], hits.normal, jnp.array([0.0, 0.0, 1.0], dtype))

        def direct(p, n, d, m, uu):
            return direct_illumination(scene, p, n, -d, m, uu, strategy=strategy, heuristic="power")

        lit = jax.vmap(direct)(position, normal, directions, material, block[:, :direct_dim])
        radiance = radiance + jnp.sum(jnp.where(alive[:, None], throughput * lit, 0.0), axis=0)
        if level == len(levels):
            break

        def secondaries(p, n, d, m, uu):
            frame = warp.coordinate_system(n)
            wo = warp.to_local(frame, -d)

            def one(sample_u):
                sample = material_sample(scene, m, wo, sample_u)
                wi = warp.to_world(frame, sample.wi.astype(dtype))
                next_hit = closest_hit(scene, offset_origin(p, n, wi), wi)
                return next_hit, wi, sample.weight.astype(dtype), sample.pdf > 0.0

            return jax.vmap(one)(uu.reshape(branching, material_dim))

        next_hits, wis, weights, sampled = jax.vmap(secondaries)(
            position, normal, directions, material, block[:, direct_dim:]
        )
        throughput = (throughput[:, None, :] * weights / branching).reshape(-1, 3)
        alive = (alive[:, None] & sampled & next_hits.valid).reshape(-1)
        if isinstance(threshold, jax.Array) or threshold > 0.0:
            alive = alive & (jnp.max(throughput, axis=-1) >= jnp.asarray(threshold, dtype))
        hits = jax.tree.map(lambda leaf: leaf.reshape((-1,) + leaf.shape[2:]), next_hits)
        directions = wis.reshape(-1, 3)
    return radiance
