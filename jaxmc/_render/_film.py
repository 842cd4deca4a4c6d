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

import functools
import inspect
import time
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
from jaxtyping import Array

from .._sharding import _even_map, _pad_rows, map_pixels, resolve_mesh
from ..estimators import Estimate
from ._scene import Scene

SAMPLE_BLOCK = 4
"""Samples per pixel per step of a pass's loop over its run-time sample count."""
SHARED_PASS = 64
"""Passes of up to this many samples per pixel share one compiled program."""
REGENERATION = True
"""Whether integrands with a `Wavefront` run with path regeneration (False: per pixel, as the
others; for ablations: the two give the same image up to rounding)."""
REGENERATION_MIN_SAMPLES = 8
"""Passes of fewer samples per pixel run per pixel even with a `Wavefront`: the regenerating
loop's fixed per-pass costs (point slots sized for 64 spp, table copies per segment) outweigh
its gain there (Cornell box 128², interleaved: 4 spp 0.42 s regenerating vs 0.22 s per pixel,
8 spp 0.36 vs 0.41 s). Such passes compile their own program."""


@runtime_checkable
class PixelIntegrand(Protocol):
    """What `render_passes` needs from an integrator (a frozen dataclass: static and hashable).

    An integrator may also offer `wavefront(scene) -> Wavefront | None`: the same integrand as
    a state machine of steps, which the film then runs with path regeneration (below).
    """

    def dimension(self, scene: Scene) -> int: ...

    def build(self, scene: Scene) -> Callable[[Array, Array], Array]: ...


class Wavefront(Protocol):
    """A pixel integrand whose camera sample is a sequence of steps (a path's vertices).

    `begin(pixel, u_film)` is the state of a new sample (`u_film = u[:film_dimension]`);
    `step(state, u_step)` advances it by one step, the s-th step (from 0) reading
    `u[film_dimension + s * step_dimension :][:step_dimension]`, and returns `(state, alive)`;
    when `alive` is False the sample is done and `value(state)` `(3,)` is its contribution,
    equal to `build(scene)(pixel, u)`. At most `max_steps` steps are taken. All functions act
    on one sample (the film vmaps them); states are pytrees of arrays.
    """

    film_dimension: int
    step_dimension: int
    max_steps: int

    def begin(self, pixel: Array, u_film: Array) -> object: ...

    def step(self, state: object, u_step: Array) -> tuple[object, Array]: ...

    def value(self, state: object) -> Array: ...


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
    scene: Any,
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
    first_sample: int = 0,
) -> Estimate:
    """The image of `scene`'s camera under `integrand`, one `Estimate` per pixel.

    `scene` is a `Scene`, or any pytree with a `camera` that `integrand` knows (the guided
    integrator's `GuidedScene`: a scene with its guide, traced, so a new guide reuses the pass).

    Per pixel (key `fold_in(key, pixel index)`), `points(key_pixel, n, dimension)` drives the
    whole camera sample; passes of `samples_per_pass` samples per pixel (default: all, at most
    64) are merged with `jaxmc.combine`. A point set with a `start` argument (`independent`,
    `sobol`, `halton`) continues its per-pixel sequence from pass to pass and is evaluated in
    blocks of `SAMPLE_BLOCK` samples under a loop with a run-time trip count, so every pass of
    up to 64 samples shares one compiled program; others (stratified designs) get a fresh key
    per pass and one program per pass size. `on_pass(index, seconds)` is called after each pass
    with its wall time (`block_until_ready`; the first includes compilation). `first_sample`
    offsets every pixel's stream (a point set with `start`): the guided renderer's training
    passes take the samples before it.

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
    options += (REGENERATION and samples_per_pass >= REGENERATION_MIN_SAMPLES,)
    mesh = resolve_mesh(mesh)
    count = jnp.asarray(samples_per_pass, jnp.uint32)
    total = None
    steps = range(passes)
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(steps, desc=f"{name} {samples_per_pixel} spp", unit="pass")
    for index in steps:
        if continues:
            pass_key, start = key, first_sample + index * samples_per_pass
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


def pixel_grid(camera) -> tuple[Array, Array]:
    """`(indices uint32 (P,), pixels int32 (P, 2))` of every pixel, row-major as
    `pixel_coordinates`, from an iota rather than a (P, 2) constant embedded in the program."""
    indices = jnp.arange(camera.num_pixels, dtype=jnp.uint32)
    pixels = jnp.stack(
        [(indices % camera.width).astype(jnp.int32), (indices // camera.width).astype(jnp.int32)],
        axis=1,
    )
    return indices, pixels


def _render_pass_impl(
    scene, key, start, count, integrand, points, continues, block, num_blocks, chunk_pixels,
    dtype, regeneration, mesh,
):  # fmt: skip
    """One pass: `count` (run-time) samples per pixel from index `start` of each pixel's stream.

    For a point set with `start`, up to `num_blocks` blocks of `block` samples per pixel are
    generated (blocks from `count` on are skipped, the surplus of the last is masked out), so
    the program does not depend on `count <= num_blocks * block`; otherwise `count == block`
    samples are drawn at once. An integrand with a `Wavefront` runs with path regeneration
    (`_regenerating_rows`); others per pixel (`_per_pixel_chunk`).
    """
    camera = scene.camera
    indices, pixels = pixel_grid(camera)
    options = (integrand, points, continues, block, num_blocks, dtype)
    wavefront = getattr(integrand, "wavefront", None)
    if regeneration and wavefront is not None and wavefront(scene) is not None:

        def device_rows(inputs):
            return _wavefront_rows(options, chunk_pixels, scene, key, start, count, *inputs)

        # One call per device over all of its pixels (one queue of samples).
        estimates = map_pixels(
            device_rows, (pixels, indices), mesh, camera.num_pixels, batched=True
        )
    else:

        def chunk(inputs):
            return _per_pixel_chunk(options, scene, key, start, count, *inputs)

        estimates = map_pixels(chunk, (pixels, indices), mesh, chunk_pixels, batched=True)
    shape = (camera.height, camera.width)
    return jax.tree.map(lambda leaf: leaf.reshape(shape + (leaf.shape[1:] or (1,))), estimates)


def _block_points(options, pixel_key, dimension: int, first) -> Array:
    """One pixel's block of `block` points `(block, dimension)`: from index `first` of its
    stream for a point set with `start`, else a fresh design for `pixel_key`."""
    _, points, continues, block, _, dtype = options
    if continues:
        return points(pixel_key, block, dimension, start=first, dtype=dtype)
    return points(pixel_key, block, dimension, dtype=dtype)


def _per_pixel_chunk(options, scene, key, start, count, pixels, indices) -> Estimate:
    """The estimates of the pixels `pixels` `(P, 2)` (stream indices `indices` `(P,)`), each
    pixel's samples in blocks of `block` through `integrand.build(scene)`."""
    from ..estimators import combine, from_contributions

    integrand, points, continues, block, num_blocks, dtype = options
    dimension = integrand.dimension(scene)
    f = integrand.build(scene)

    def block_estimate(pixel, pixel_key, first, mask=None):
        u = _block_points(options, pixel_key, dimension, first)
        values = jax.vmap(lambda row: f(pixel, row))(u)
        return from_contributions(values, mask)

    def pixel_estimate(pixel, index):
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

    return jax.vmap(pixel_estimate)(pixels, indices)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _wavefront_rows(options, chunk_pixels, scene, key, start, count, pixels, indices):
    """The estimates of the pixels `pixels` `(R, 2)` (stream indices `(R,)`), computed with
    path regeneration (`_regenerating_rows`) and differentiated through `_per_pixel_chunk` in
    chunks of `chunk_pixels` (a `while_loop` has no reverse mode; both give the same values)."""
    return _regenerating_rows(options, chunk_pixels, scene, key, start, count, pixels, indices)


@_wavefront_rows.defjvp
def _wavefront_rows_jvp(options, chunk_pixels, primals, tangents):
    def per_pixel(scene, key, start, count, pixels, indices):
        def chunk(inputs):
            return _per_pixel_chunk(options, scene, key, start, count, *inputs)

        return _even_map(chunk, (pixels, indices), chunk_pixels, batched=True)

    return jax.jvp(per_pixel, primals, tangents)


def _regenerating_rows(options, chunk_pixels, scene, key, start, count, pixels, indices):
    """`_per_pixel_chunk` of all rows by path regeneration over one queue of samples.

    The rows are split into segments of at most `chunk_pixels` pixels; segment `k` holds
    `size * count` samples (its `r`-th is sample `r // size` of its pixel `r % size`, so the
    lanes start on every pixel at once), the queue is the segments in order. `size *
    SAMPLE_BLOCK` lanes step their samples through the integrand's `Wavefront`, one step per
    iteration of a `while_loop`; a lane whose sample ended writes its value and takes the next
    sample of the queue (ranked by a prefix sum over the free lanes), so lanes stay busy
    however unequal the samples' lengths (Russian roulette, escaped rays), where running every
    sample `max_steps` steps would mask finished lanes. Two segments are held at a time (their
    points and values, in two slots): when every sample of the older one is done, its
    estimates are written out and the segment after the newer one is loaded into its slot, so
    memory is bounded and lanes run on across segment ends (only the queue's end idles lanes).
    """
    from ..estimators import combine, from_contributions

    integrand, points, continues, block, num_blocks, dtype = options
    wave = integrand.wavefront(scene)
    dimension = integrand.dimension(scene)
    film, width = wave.film_dimension, wave.step_dimension
    num_rows = pixels.shape[0]
    segments = -(-num_rows // chunk_pixels)
    size = -(-num_rows // segments)
    pixels, indices = _pad_rows((pixels, indices), num_rows, segments * size)
    per_pixel = num_blocks * block
    slot_rows = size * per_pixel  # row (slot * size + pixel) * per_pixel + sample
    lanes = size * min(SAMPLE_BLOCK, per_pixel)
    count = count.astype(jnp.int32)
    segment_samples = size * count
    total = segments * segment_samples
    columns = max(dimension, film + width)  # max_depth 1: steps read no uniforms

    def load(tables, slot, segment):
        # Writes the segment's points into slot `slot` in place, only the blocks of samples
        # below `count` (the rest of the slot is never read). Past the last segment it
        # rewrites the last one (unused) rather than branch: a `cond` copied the tables.
        first = jnp.minimum(segment, segments - 1) * size
        keys = jax.vmap(lambda index: jax.random.fold_in(key, index))(
            jax.lax.dynamic_slice_in_dim(indices, first, size)
        )

        def write(b, tables):
            first = start + jnp.uint32(block) * b.astype(jnp.uint32)
            u = jax.vmap(lambda k: _block_points(options, k, dimension, first))(keys)
            tables = tables.reshape(2 * size, per_pixel, columns)
            corner = (jnp.int32(slot) * size, b * block, jnp.int32(0))
            tables = jax.lax.dynamic_update_slice(tables, u, corner)
            return tables.reshape(2 * slot_rows, columns)

        return jax.lax.fori_loop(jnp.int32(0), -(-count // block), write, tables)

    def locate(ids):
        # Non-negative ints: truncating division (`lax.div`) needs no floor correction.
        segment = jax.lax.div(ids, segment_samples)
        rest = ids - segment * segment_samples
        sample, pixel = jax.lax.div(rest, jnp.int32(size)), jax.lax.rem(rest, jnp.int32(size))
        return segment, ((segment % 2) * size + pixel) * per_pixel + sample, pixel

    def begin(tables, ids):
        # The new samples' states and table rows (kept per lane: no division per step).
        segment, row, pixel = locate(ids)
        return jax.vmap(wave.begin)(pixels[segment * size + pixel], tables[row, :film]), row

    def uniforms(tables, rows, steps):
        def one(row, offset):
            return jax.lax.dynamic_slice(tables, (row, offset.astype(row.dtype)), (1, width))[0]

        return jax.vmap(one)(rows, film + steps * width)

    def select(take, new, old):
        return jax.tree.map(
            lambda a, b: jnp.where(take.reshape(take.shape + (1,) * (a.ndim - 1)), a, b), new, old
        )

    offsets = jnp.arange(block)

    def estimates(values, slot):
        # Merged block by block over the blocks below `count` only, so that a pass of few
        # samples does not pay for the slot's full capacity.
        values = values.reshape(2 * size, per_pixel, 3)

        def merge(b, total):
            corner = (jnp.int32(slot) * size, b * block, jnp.int32(0))
            chunk = jax.lax.dynamic_slice(values, corner, (size, block, 3))
            mask = b * block + offsets < count
            new = jax.vmap(from_contributions, in_axes=(0, None))(chunk, mask)
            return jax.vmap(combine)(total, new)

        zero, channels = jnp.zeros(size, dtype), jnp.zeros((size, 3), dtype)
        empty = Estimate(channels, channels, zero, zero, zero)
        return jax.lax.fori_loop(jnp.int32(0), -(-count // block), merge, empty)

    shapes = jax.eval_shape(estimates, jnp.zeros((2 * slot_rows, 3), dtype), 0)
    output = jax.tree.map(lambda s: jnp.zeros((segments * size,) + s.shape[1:], s.dtype), shapes)

    def run_segment(oldest, carry):
        # Step the lanes until every sample of the oldest held segment is done (lanes run on
        # into the newer one meanwhile), then write its estimates and load the one after next.
        # Two nested loops rather than one with a `cond` in its body, which made XLA copy the
        # points at every step.
        state, ids, rows, steps, active, following, tables, values, output = carry
        end = (oldest + 1) * segment_samples
        held = jnp.minimum(total, (oldest + 2) * segment_samples)

        def unfinished(inner):
            _, ids, _, _, active, following, _, _ = inner
            return (following < end) | jnp.any(active & (ids < end))

        def step(inner):
            state, ids, rows, steps, active, following, values, tables = inner
            stepped, alive = jax.vmap(wave.step)(state, uniforms(tables, rows, steps))
            alive = alive & active & (steps + 1 < wave.max_steps)
            # Lanes that did not end write out of bounds, which `drop` discards.
            values = values.at[jnp.where(active & ~alive, rows, 2 * slot_rows)].set(
                jax.vmap(wave.value)(stepped).astype(dtype), mode="drop"
            )
            free = ~alive
            new_ids = following + jnp.cumsum(free, dtype=jnp.int32) - 1
            take = free & (new_ids < held)
            fresh, fresh_rows = begin(tables, jnp.minimum(new_ids, total - 1))
            state = select(take, fresh, stepped)
            ids, rows = jnp.where(take, new_ids, ids), jnp.where(take, fresh_rows, rows)
            steps = jnp.where(take, 0, steps + 1)
            following = jnp.minimum(following + jnp.sum(free, dtype=jnp.int32), held)
            return state, ids, rows, steps, alive | take, following, values, tables

        # The points travel through the inner loop's carry (unchanged) rather than as a
        # captured invariant, which XLA copied twice per segment (92 MB at 4096 pixels).
        inner = (state, ids, rows, steps, active, following, values, tables)
        inner = jax.lax.while_loop(unfinished, step, inner)
        state, ids, rows, steps, active, following, values, tables = inner
        output = jax.tree.map(
            lambda out, new: jax.lax.dynamic_update_slice_in_dim(out, new, oldest * size, 0),
            output, estimates(values, oldest % 2),
        )  # fmt: skip
        # Every value below `count` of the slot is written before it is read: no zeroing.
        tables = load(tables, oldest % 2, oldest + 2)
        return state, ids, rows, steps, active, following, tables, values, output

    tables = load(jnp.zeros((2 * slot_rows, columns), dtype), 0, 0)
    if segments > 1:
        tables = load(tables, 1, 1)
    values = jnp.zeros((2 * slot_rows, 3), dtype)
    ids = jnp.arange(lanes, dtype=jnp.int32)
    state, rows = begin(tables, jnp.minimum(ids, total - 1))
    carry = (state, ids, rows, jnp.zeros(lanes, jnp.int32), ids < total,
             jnp.minimum(lanes, total), tables, values, output)  # fmt: skip
    output = jax.lax.fori_loop(jnp.int32(0), jnp.int32(segments), run_segment, carry)[-1]
    return jax.tree.map(lambda leaf: leaf[:num_rows], output)


_render_pass = jax.jit(_render_pass_impl, static_argnums=tuple(range(4, 13)))
