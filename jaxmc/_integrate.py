"""`integrate`: stream any number of samples through a contribution in bounded memory."""

from __future__ import annotations

import functools
import inspect
import warnings
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ._estimators._contribution import (
    Contribution,
    _check_distribution,
    as_contribution,
    importance_sampling,
)
from ._estimators._contribution import checked as checked_contribution
from ._estimators._estimate import (
    Estimate,
    _combine,
    _power_of_two_scale,
    combine,
    empty_estimate,
    from_contributions,
    from_replicates,
)
from ._sharding import all_true, device_map, gather, resolve_mesh

# Scalar contributions per chunk by default (fastest on CPU, benchmarks/bench_integrate.py);
# divided by the number of output channels so the chunk's memory stays about the same.
DEFAULT_CHUNK_SIZE = 2**18
DEFAULT_REPLICATES = 16
PILOT_SIZE = 4096


def _default_float():
    return jnp.zeros(()).dtype


def _base_function(points: Callable) -> Callable:
    while isinstance(points, functools.partial):
        points = points.func
    return points


def _is_independent(points: Callable) -> bool:
    return bool(getattr(_base_function(points), "independent_samples", False))


def _takes_total(points: Callable) -> bool:
    try:
        return "total" in inspect.signature(_base_function(points)).parameters
    except (TypeError, ValueError):
        return False


class _Accumulator(eqx.Module):
    estimate: Estimate
    # Kahan compensation of the running mean: after 1e4+ chunk merges in float32 the plain update
    # drifts by ~sqrt(merges) ulps, more than the 1e-6 a constant integrand must keep.
    compensation: Array


def _merge(accumulator: _Accumulator, chunk: Estimate) -> _Accumulator:
    running = accumulator.estimate
    merged = combine(running, chunk)
    total = running.count + chunk.count
    weight = chunk.count / jnp.where(total > 0, total, 1.0)
    increment = ((chunk.mean - running.mean) + accumulator.compensation) * weight
    step = increment - accumulator.compensation
    mean = running.mean + step
    compensation = (mean - running.mean) - step
    return _Accumulator(eqx.tree_at(lambda e: e.mean, merged, mean), compensation)


def integrate(
    integrand: Callable[[Any], Array] | Contribution,
    num_samples: int,
    *,
    # Not `PRNGKeyArray`: `check_key` says how to make a key; a type-check error would not.
    key: Any,
    dimension: int | None = None,
    distribution: Any = None,
    points: Callable | None = None,
    num_replicates: int | None = None,
    chunk_size: int | None = None,
    atol: float = 0.0,
    rtol: float = 0.0,
    min_samples: int | None = None,
    checks: bool = False,
    mesh: Any = None,
) -> Estimate:
    """Monte Carlo estimate of an integral, streamed in chunks with `lax.scan` (bounded memory).

    Three ways to say what is integrated:

    - `integrand(u)` on the unit cube [0,1)^`dimension` (Lebesgue measure), or a `Contribution`
      from `jaxmc.estimators` (its own dimension; any composition of estimators);
    - `integrand(x)` with `distribution=`: importance sampling f(x)/p(x) over the distribution's
      measure (Lebesgue, area or solid angle).

    Points come from `points` (default `jaxmc.points.independent`; any function
    `(key, num_points, dimension, *, start=...)` of `jaxmc.points`, or a `functools.partial`).
    The chunks of one stream are consecutive index ranges of one randomised sequence, so a
    Sobol sequence keeps its balance across chunks. Non-independent point sets (Sobol, Halton,
    lattice, stratified, Latin hypercube) run `num_replicates` independent randomisations (default
    16) and the error comes from the spread of the replicate means, never from within one set.

    With `atol` or `rtol` the stream stops once the standard error of every channel is at most
    `max(atol, rtol * |mean|)` (checked after each chunk, never before `min_samples`), or when
    `num_samples` is spent; look at `standard_error` to see which happened. Stopping on an
    estimated error is itself a (small) source of bias; set `min_samples` generously.

    The function is traceable: wrap it in `jax.jit` (with the integrand fixed) to reuse the
    compiled program; `key` may be traced. Called eagerly it traces and compiles on every call
    (seconds with a mesh), and so reads whatever globals the integrand uses afresh: there is no
    hidden cache that could return a stale result after such a global changed.

    With `mesh`, every replicate's index range [0, num_samples / num_replicates) is cut into one
    contiguous block per device (`jax.shard_map`); each device streams its block of the *same*
    global sequence (counter-based iid hashes and Sobol'/Halton start indices are functions of
    the index, not of the device), and the per-device estimates are all-gathered and merged
    with `combine` in device order. The result, replicated on every device (and every process
    of a multi-host run), equals the one-device result up to floating-point reassociation; with
    a tolerance the stopping rule reads the merged estimate, so all devices stop together.

    Args:
        integrand: see above; output shape `(*channels)`, floating point.
        num_samples: total contributions (all replicates together); for replicates it must be a
            multiple of `num_replicates`. With a tolerance it is the budget.
        key: randomisation key: a typed `jax.random.key(seed)` of any implementation, or a legacy
            `jax.random.PRNGKey(seed)` (a Python int seed is a `TypeError`).
        dimension: uniforms per sample, when `integrand` is a plain function of u.
        distribution: sampling distribution for importance sampling (has `dimension`,
            `sample_and_pdf`).
        points: point-set function; default iid.
        num_replicates: independent randomisations (RQMC); default 1 for iid points, 16 otherwise.
        chunk_size: contributions evaluated at once (all replicates together), bounds memory;
            default 2^18 divided by the number of output channels (at least 1024).
        atol: absolute stopping tolerance on the standard error (0: none).
        rtol: relative stopping tolerance on the standard error, times |mean| (0: none).
        min_samples: contributions per replicate before the tolerance may stop the stream
            (default: one chunk).
        checks: opt-in run-time checks (`equinox.error_if`, raised as a `RuntimeError`): `u`
            outside [0, 1)^d or not finite (`jaxmc.estimators.checked`) and, with a
            `distribution`, a negative, NaN or infinite pdf. Off by default: the unchecked
            stream counts bad contributions in `num_invalid` instead.
        mesh: devices to split the stream over: None (default: the default device), `"all"`
            (`jax.devices()`: every local device, or every device of every process after
            `jax.distributed.initialize`), `"local"`, a sequence of devices, or a
            `jax.sharding.Mesh` (all its axes together). Needs at least one sample per
            replicate per device.

    Returns:
        An `Estimate`; for replicates, `count` is the number of replicates and `num_samples`
        counts every integrand evaluation.
    """
    from . import points as point_sets  # late: points is a sibling facade
    from ._points._common import check_key

    key = check_key(key)
    mesh = resolve_mesh(mesh)
    if not jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        # A legacy raw key: typed from here on, so `split` works for every implementation. Its
        # words are unchanged, and the point sets hash the same words either way.
        key = jax.random.wrap_key_data(key)
    if distribution is not None:
        if isinstance(integrand, Contribution):
            raise ValueError("pass either a Contribution or an integrand with a distribution")
        _check_distribution(distribution)
        if dimension is not None and dimension != distribution.dimension:
            raise ValueError(
                f"dimension={dimension} disagrees with the distribution's {distribution.dimension}"
            )
        contribution = importance_sampling(integrand, distribution, checks=checks)
    else:
        contribution = as_contribution(integrand, dimension)
    if checks:
        contribution = checked_contribution(contribution)
    if points is not None and not callable(points):
        raise TypeError(
            "points must be a point-set function such as jaxmc.points.sobol (or a "
            f"functools.partial of one), got {type(points).__name__}; to average over given "
            "points use jaxmc.estimators.estimate"
        )
    point_set = point_sets.independent if points is None else points
    independent = _is_independent(point_set)
    replicates = (
        (1 if independent else DEFAULT_REPLICATES) if num_replicates is None else num_replicates
    )
    checked = [("num_samples", num_samples), ("num_replicates", replicates)]
    if chunk_size is not None:
        checked.append(("chunk_size", chunk_size))
    for name, value in checked:
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    if not independent and replicates < 2:
        raise ValueError(
            "error bars for non-independent points come from replicates: num_replicates >= 2"
        )
    if num_samples % replicates:
        raise ValueError(
            f"num_samples={num_samples} must be a multiple of num_replicates={replicates}"
        )
    if not (np.isfinite(atol) and np.isfinite(rtol) and atol >= 0 and rtol >= 0):
        raise ValueError(f"atol and rtol must be finite and non-negative, got {atol}, {rtol}")
    use_tolerance = atol > 0 or rtol > 0
    finite_design = _takes_total(point_set)
    if use_tolerance and finite_design:
        raise ValueError(
            "a finite design (stratified, Latin hypercube) cannot stop early: a prefix of it is "
            "not uniformly distributed; use iid, Sobol, Halton or lattice points with a tolerance"
        )

    per_replicate = num_samples // replicates
    if (
        _base_function(point_set) is point_sets.sobol
        and not use_tolerance
        and per_replicate & (per_replicate - 1)
    ):
        # `points.sobol` warns for its own calls; here it only sees traced chunk starts.
        warnings.warn(
            f"num_samples / num_replicates = {per_replicate} Sobol' points per replicate: the "
            "balance properties of Sobol' points require a power of 2.",
            UserWarning,
            stacklevel=2,
        )
    if per_replicate > 2**32 - 1:
        raise ValueError(f"at most 2^32 - 1 samples per replicate, got {per_replicate}")
    if chunk_size is None:
        output = jax.eval_shape(
            contribution, jax.ShapeDtypeStruct((contribution.dimension,), _default_float())
        )
        channel_count = max(1, int(np.prod(output.shape)))
        chunk_size = max(1024, DEFAULT_CHUNK_SIZE // channel_count)
    devices = 1 if mesh is None else mesh.size
    if per_replicate < devices:
        raise ValueError(
            f"{per_replicate} samples per replicate cannot be split over {devices} devices"
        )
    # Each device streams one contiguous block of every replicate's index range; the few
    # indices past devices * block are evaluated once, after the blocks are merged.
    block = per_replicate // devices
    leftover = per_replicate - devices * block
    per_chunk = min(max(chunk_size // replicates, 1), block)
    # A small robust pilot chunk first gives the fast path its shift and scale.
    pilot = min(PILOT_SIZE, block)
    num_full_chunks = (block - pilot) // per_chunk
    remainder = block - pilot - num_full_chunks * per_chunk
    dimension = contribution.dimension
    options = {"total": per_replicate} if finite_design else {}
    replicate_keys = jax.random.split(key, replicates) if replicates > 1 else key[None]
    evaluations = contribution.evaluations

    def values_at(start, size: int):
        """Contributions of indices [start, start + size), each replicate: (R, size, *channels)."""

        def one_replicate(replicate_key):
            u = point_set(replicate_key, size, dimension, start=start, **options)
            return jax.vmap(contribution)(u)

        if replicates == 1:
            return one_replicate(key)[None]
        return jax.vmap(one_replicate)(replicate_keys)

    def robust_chunk(start, size: int) -> Estimate:
        return jax.vmap(lambda v: from_contributions(v, samples_per_contribution=evaluations))(
            values_at(start, size)
        )

    def fast_chunk(accumulator: _Accumulator, start) -> tuple[Estimate, Array]:
        """One chunk as a single fused pass of shifted, scaled sums (what a hand-written loop does).

        Shifted by the running mean and scaled by a power of two near the running deviation, so
        float32 neither cancels nor overflows; returns the chunk's estimate and whether it was
        trustworthy (finite sums, no invalid contribution).
        """
        running = accumulator.estimate
        shift = running.mean
        scale = _power_of_two_scale(running.standard_deviation)
        inverse_scale = 1.0 / scale  # exact: a power of two (inf past float range -> not ok)
        values = values_at(start, per_chunk)
        expand = lambda a: a[:, None]  # noqa: E731
        deviations = (values - expand(shift)) * expand(inverse_scale)
        if replicates == 1:
            # A full reduction: XLA on CPU fuses it with the integrand better than a (1, n) row
            # reduction (measured 1.6x at 2^20-sample chunks).
            flat = deviations[0]
            first_sum = jnp.sum(flat, axis=0)[None]
            second_sum = jnp.sum(flat * flat, axis=0)[None]
        else:
            first_sum = jnp.sum(deviations, axis=1)
            second_sum = jnp.sum(deviations * deviations, axis=1)
        ok = jnp.all(jnp.isfinite(first_sum)) & jnp.all(jnp.isfinite(second_sum))
        n = jnp.asarray(per_chunk, values.dtype)
        mean = shift + scale * (first_sum / n)
        squares = jnp.maximum(second_sum - first_sum * (first_sum / n), 0.0)
        deviation = scale * jnp.sqrt(squares / jnp.maximum(n - 1.0, 1.0))
        ones = jnp.ones((replicates,), values.dtype)
        chunk = Estimate(mean, deviation, n * ones, n * evaluations * ones, jnp.zeros_like(ones))
        return chunk, ok

    # Shapes and dtype of one contribution, without running it.
    probe = jax.eval_shape(lambda: values_at(jnp.uint32(0), 1))
    channels, dtype = probe.shape[2:], probe.dtype
    if not jnp.issubdtype(dtype, jnp.floating):
        raise ValueError(f"the integrand must return floating-point values, got {dtype}")
    empty = jax.vmap(lambda _: empty_estimate(channels, dtype))(jnp.arange(replicates))
    start_state = _Accumulator(empty, jnp.zeros((replicates,) + channels, dtype))
    minimum = per_chunk if min_samples is None else max(int(min_samples), 1)

    def finalize(per: Estimate) -> Estimate:
        """The answer from per-replicate estimates (leading axis: replicates)."""
        if independent:
            merged = jax.tree.map(lambda leaf: leaf[0], per)
            for r in range(1, replicates):
                merged = combine(merged, jax.tree.map(lambda leaf, r=r: leaf[r], per))
            return merged
        return from_replicates(per)

    def stream(offset, merged_view, everywhere) -> tuple[_Accumulator, Array | bool]:
        """Per-replicate accumulator of indices [offset, offset + block), and whether the block
        ran to its end (False when a tolerance stopped it).

        `merged_view(accumulator)` is the estimate of all devices together (the stopping rule
        looks at it) and `everywhere(flag)` whether a flag holds on every device (the fallback
        to the robust pass is taken by all devices or none); both are trivial on one device.
        """

        def chunk_start(chunk_index):
            # uint32 indices: Sobol streams reach 2^32 points, past int32's range.
            return (
                offset + jnp.uint32(pilot) + chunk_index.astype(jnp.uint32) * jnp.uint32(per_chunk)
            )

        def robust_advance(accumulator, chunk_index):
            return jax.vmap(_merge)(accumulator, robust_chunk(chunk_start(chunk_index), per_chunk))

        def fast_advance(state, chunk_index):
            accumulator, ok = state
            chunk, chunk_ok = fast_chunk(accumulator, chunk_start(chunk_index))
            return jax.vmap(_merge)(accumulator, chunk), ok & chunk_ok

        def tail(accumulator):
            if not remainder:
                return accumulator
            start = offset + jnp.uint32(pilot + num_full_chunks * per_chunk)
            return jax.vmap(_merge)(accumulator, robust_chunk(start, remainder))

        pilot_state = jax.vmap(_merge)(start_state, robust_chunk(offset, pilot))

        # The pilot always takes the robust path (nothing to shift or scale by yet); the chunks
        # take the fast path. If any fast chunk met a NaN, an inf or an overflow, the whole
        # stream is recomputed robustly (counting invalid contributions), so the rare odd case
        # costs a second pass instead of every chunk paying for a branch (a `cond` per chunk
        # cost ~20% here).
        if not use_tolerance and num_full_chunks == 0:
            # The pilot (and a short tail) is the whole stream: no loop, no fast path and no
            # fallback to compile (about half the compile time of a small budget).
            return tail(pilot_state), True
        if not use_tolerance:
            fast_final, ok = jax.lax.fori_loop(
                0, num_full_chunks, lambda i, state: fast_advance(state, i), (pilot_state, True)
            )
            final = jax.lax.cond(
                everywhere(ok),
                lambda: fast_final,
                lambda: jax.lax.fori_loop(
                    0, num_full_chunks, lambda i, a: robust_advance(a, i), pilot_state
                ),
            )
            return tail(final), True

        def reached(accumulator):
            merged = merged_view(accumulator)
            current = finalize(merged)
            limit = jnp.maximum(atol, rtol * jnp.abs(current.mean))
            return jnp.all(current.standard_error <= limit) & (merged.count[0] >= minimum)

        def run_until_tolerance(advance_fn, state):
            def not_done(carry):
                chunk_index, state = carry
                return (chunk_index < num_full_chunks) & ~reached(state[0]) & state[1]

            def body(carry):
                chunk_index, state = carry
                return chunk_index + 1, advance_fn(state, chunk_index)

            return jax.lax.while_loop(not_done, body, (jnp.asarray(0), state))

        chunks_done, (fast_final, ok) = run_until_tolerance(
            fast_advance, (pilot_state, jnp.asarray(True))
        )

        def robust_rerun():
            done, (accumulator, _) = run_until_tolerance(
                lambda state, i: (robust_advance(state[0], i), state[1]),
                (pilot_state, jnp.asarray(True)),
            )
            return done, accumulator

        chunks_done, final = jax.lax.cond(
            everywhere(ok), lambda: (chunks_done, fast_final), robust_rerun
        )
        # The partial last chunk only runs if the full chunks ended without reaching the
        # tolerance.
        stopped = (chunks_done < num_full_chunks) | reached(final)
        return jax.lax.cond(stopped, lambda: final, lambda: tail(final)), ~stopped

    if mesh is None:
        accumulator, _ = stream(jnp.uint32(0), lambda a: a.estimate, lambda flag: flag)
        return finalize(accumulator.estimate)

    def merge_devices(per_device: Estimate) -> Estimate:
        # In device order, so every device (and process) computes the same merged value.
        merged = jax.tree.map(lambda leaf: leaf[0], per_device)
        for d in range(1, devices):
            merged = jax.vmap(_combine)(merged, jax.tree.map(lambda leaf, d=d: leaf[d], per_device))
        return merged

    def on_device(index):
        def merged_view(accumulator):
            return merge_devices(gather(accumulator.estimate, mesh))

        accumulator, completed = stream(
            index * jnp.uint32(block), merged_view, lambda flag: all_true(flag, mesh)
        )
        total = merged_view(accumulator)
        if leftover:
            extra = robust_chunk(jnp.uint32(devices * block), leftover)
            total = jax.lax.cond(completed, lambda: jax.vmap(_combine)(total, extra), lambda: total)
        return total

    return finalize(device_map(on_device, mesh))
