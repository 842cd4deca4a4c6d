"""The film loop every image integrator runs on: camera sample -> pixel integrand -> `Estimate`.

An integrator is a `PixelIntegrand`: a static, hashable description with `dimension(scene)` (the
primary-sample-space dimension of one camera sample, film coordinates included) and
`build(scene)` returning `f(pixel, u) -> (3,)`, whose mean over uniform `u` in
[0,1)^dimension is the pixel's value (Lebesgue measure on the unit cube; `u[:2]` places the
film point in the pixel). `render_passes` renders the scene's camera with it: in passes,
merged with `jaxmc.combine`, pixels `chunk_pixels` at a time (`lax.map`) so memory stays
bounded, over a device `mesh`, with progress and `on_pass`. `render_direct` and `render_path`
are such integrands handed to this loop.
"""

import inspect
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import jax
import jax.numpy as jnp
from jaxtyping import Array

from .._sharding import map_pixels, resolve_mesh
from ..estimators import Estimate
from ._scene import Scene

SAMPLE_BLOCK = 4
"""Samples per pixel per step of a pass's loop over its run-time sample count."""
SHARED_PASS = 64
"""Passes of up to this many samples per pixel share one compiled program."""


@runtime_checkable
class PixelIntegrand(Protocol):
    """What `render_passes` needs from an integrator (a frozen dataclass: static and hashable)."""

    def dimension(self, scene: Scene) -> int: ...

    def build(self, scene: Scene) -> Callable[[Array, Array], Array]: ...


def padded_stratified(key, num_points: int, dimension: int, *, dtype=None) -> Array:
    """PBRT's padded stratified design: jittered m × m strata per pair of coordinates.

    Coordinates (0, 1), (2, 3), ... are each a `jaxmc.points.stratified` 2-D design (one point
    per cell of an m × m grid, `num_points = m²`), an odd last coordinate a 1-D stratified
    design, and each group's rows are permuted independently so that strata of different
    groups pair at random. Every row is uniform on [0,1)^dimension (Lebesgue measure).
    Returns `(num_points, dimension)`.
    """
    from .. import points as points_module

    root = round(num_points**0.5)
    if root * root != num_points:
        raise ValueError(f"stratified points need num_points = m², got {num_points}.")
    columns = []
    for group, first in enumerate(range(0, dimension, 2)):
        width = min(2, dimension - first)
        group_key = jax.random.fold_in(key, group)
        rows = points_module.stratified(
            jax.random.fold_in(group_key, 0), num_points, width, dtype=dtype
        )
        columns.append(jax.random.permutation(jax.random.fold_in(group_key, 1), rows))
    return jnp.concatenate(columns, axis=1)


def resolve_points(points: Callable | None) -> tuple[Callable, bool]:
    """(point function, whether passes continue its sequence with `start`).

    None is `jaxmc.points.independent`; `jaxmc.points.stratified` becomes `padded_stratified`
    (a full-dimensional grid would need m**dimension points).
    """
    from .. import points as points_module

    if points is None:
        return points_module.independent, True
    if points is points_module.stratified or points is padded_stratified:
        return padded_stratified, False
    try:
        continues = "start" in inspect.signature(points).parameters
    except (TypeError, ValueError):
        continues = False
    return points, continues


def check_film_options(samples_per_pixel, samples_per_pass, chunk_pixels) -> int:
    """Validates the film loop's options; returns the effective `samples_per_pass`."""
    if not isinstance(samples_per_pixel, int) or samples_per_pixel < 1:
        raise ValueError(f"samples_per_pixel must be a positive int, got {samples_per_pixel!r}.")
    if samples_per_pass is None:
        samples_per_pass = min(samples_per_pixel, SHARED_PASS)
    if not isinstance(samples_per_pass, int) or samples_per_pass < 1:
        raise ValueError(f"samples_per_pass must be a positive int, got {samples_per_pass!r}.")
    if samples_per_pixel % samples_per_pass:
        raise ValueError(
            f"samples_per_pixel ({samples_per_pixel}) must be a multiple of samples_per_pass "
            f"({samples_per_pass})."
        )
    if not isinstance(chunk_pixels, int) or chunk_pixels < 1:
        raise ValueError(f"chunk_pixels must be a positive int, got {chunk_pixels!r}.")
    return samples_per_pass


def render_passes(
    scene: Scene,
    integrand: PixelIntegrand,
    samples_per_pixel: int,
    *,
    key,
    points: Callable | None = None,
    samples_per_pass: int | None = None,
    chunk_pixels: int = 1024,
    progress: bool = False,
    on_pass: Callable[[int, float], None] | None = None,
    mesh=None,
    name: str = "render",
) -> Estimate:
    """The image of `scene`'s camera under `integrand`, one `Estimate` per pixel.

    Per pixel (key `fold_in(key, pixel index)`), `points(key_pixel, n, dimension)` drives the
    whole camera sample; passes of `samples_per_pass` samples per pixel (default: all, at most
    64) are merged with `jaxmc.combine`. A point set with a `start` argument (`independent`,
    `sobol`, `halton`) continues its per-pixel sequence from pass to pass and is evaluated in
    blocks of `SAMPLE_BLOCK` samples under a loop with a run-time trip count, so every pass of
    up to 64 samples shares one compiled program; others (stratified designs) get a fresh key
    per pass and one program per pass size. `on_pass(index, seconds)` is called after each pass
    with its wall time (`block_until_ready`; the first includes compilation).

    Returns an `Estimate` with `mean`, `standard_deviation` `(height, width, 3)` and `count`,
    `num_samples`, `num_invalid` `(height, width, 1)` (so `standard_error` broadcasts).
    """
    from ..estimators import combine

    if scene.camera is None:
        raise ValueError(f"{name} needs a scene with a camera.")
    samples_per_pass = check_film_options(samples_per_pixel, samples_per_pass, chunk_pixels)
    points, continues = resolve_points(points)
    passes = samples_per_pixel // samples_per_pass
    dtype = scene.camera.to_world.dtype
    block = SAMPLE_BLOCK if continues else samples_per_pass
    num_blocks = -(-max(samples_per_pass, SHARED_PASS) // block) if continues else 1
    options = (integrand, points, continues, block, num_blocks, chunk_pixels, dtype)
    mesh = resolve_mesh(mesh)
    count = jnp.asarray(samples_per_pass, jnp.uint32)
    total = None
    steps = range(passes)
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(steps, desc=f"{name} {samples_per_pixel} spp", unit="pass")
    for index in steps:
        if continues:
            pass_key, start = key, index * samples_per_pass
        else:
            pass_key, start = jax.random.fold_in(key, index), 0
        began = time.perf_counter()
        estimate = _render_pass(
            scene, pass_key, jnp.asarray(start, jnp.uint32), count, *options, mesh
        )
        if on_pass is not None:
            jax.block_until_ready(estimate)
            on_pass(index, time.perf_counter() - began)
        total = estimate if total is None else combine(total, estimate)
    return total


def _render_pass_impl(
    scene, key, start, count, integrand, points, continues, block, num_blocks, chunk_pixels,
    dtype, mesh,
):  # fmt: skip
    """One pass: `count` (run-time) samples per pixel from index `start` of each pixel's stream.

    For a point set with `start`, up to `num_blocks` steps of `block` samples per pixel are
    evaluated (steps from `count` on are skipped, the last step's surplus rows are masked out)
    and merged with `combine`, so the program does not depend on `count <= num_blocks * block`;
    otherwise `count == block` samples are drawn at once.
    """
    from ..estimators import combine, from_contributions

    camera = scene.camera
    dimension = integrand.dimension(scene)
    f = integrand.build(scene)
    # Pixel coordinates from an iota (row-major, as `pixel_coordinates`) rather than a
    # (num_pixels, 2) constant embedded in the program.
    indices = jnp.arange(camera.num_pixels, dtype=jnp.uint32)
    pixels = jnp.stack(
        [(indices % camera.width).astype(jnp.int32), (indices // camera.width).astype(jnp.int32)],
        axis=1,
    )

    def block_estimate(pixel, pixel_key, first, mask=None):
        if continues:
            u = points(pixel_key, block, dimension, start=first, dtype=dtype)
        else:
            u = points(pixel_key, block, dimension, dtype=dtype)
        values = jax.vmap(lambda row: f(pixel, row))(u)
        return from_contributions(values, mask)

    def pixel_estimate(inputs):
        pixel, index = inputs
        pixel_key = jax.random.fold_in(key, index)
        if not continues:
            return block_estimate(pixel, pixel_key, start)
        offsets = jnp.arange(block, dtype=jnp.uint32)

        def step(total, done):
            def run(total):
                mask = done + offsets < count
                return combine(total, block_estimate(pixel, pixel_key, start + done, mask))

            # Steps past `count` are skipped (`cond` on an unbatched predicate); a `scan` of
            # static length rather than a `while_loop`, so that the pass stays differentiable.
            return jax.lax.cond(done < count, run, lambda total: total, total), None

        zero, channels = jnp.zeros((), dtype), jnp.zeros(3, dtype)
        empty = Estimate(channels, channels, zero, zero, zero)
        firsts = jnp.arange(num_blocks, dtype=jnp.uint32) * jnp.uint32(block)
        return jax.lax.scan(step, empty, firsts)[0]

    estimates = map_pixels(pixel_estimate, (pixels, indices), mesh, chunk_pixels)
    shape = (camera.height, camera.width)
    return jax.tree.map(lambda leaf: leaf.reshape(shape + (leaf.shape[1:] or (1,))), estimates)


_render_pass = jax.jit(_render_pass_impl, static_argnums=tuple(range(4, 12)))
