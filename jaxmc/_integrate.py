"""`integrate`: stream any number of samples through a contribution in bounded memory."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import inspect
import warnings
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from ._compile import ProgramCache, hoist_constants, structural_value_key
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
    _require_valid,
    combine,
    empty_estimate,
    from_contributions,
    from_replicates,
    row_statistics,
)
from ._sharding import device_map, gather, resolve_mesh

# Scalar contributions per chunk by default (fastest on CPU, benchmarks/bench_integrate.py);
# divided by the number of output channels so the chunk's memory stays about the same.
DEFAULT_CHUNK_SIZE = 2**18
DEFAULT_REPLICATES = 16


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
    # Integer-like counts (NumPy integers too) are accepted: `operator.index`.
    num_samples: int | np.integer,
    *,
    # Not `PRNGKeyArray`: `check_key` says how to make a key; a type-check error would not.
    key: Any,
    dimension: int | np.integer | None = None,
    distribution: Any = None,
    points: Callable | None = None,
    num_replicates: int | np.integer | None = None,
    chunk_size: int | np.integer | None = None,
    atol: float = 0.0,
    rtol: float = 0.0,
    min_samples: int | None = None,
    checks: bool = False,
    mesh: Any = None,
) -> Estimate:
    """Monte Carlo estimate of an integral, streamed in chunks in one compiled loop.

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
        checks: opt-in checks, off by default (the unchecked stream counts bad contributions
            in `num_invalid`). Before the run, a `ValueError` when a plain integrand reads
            `u[k]` at a static index past `dimension` (JAX would clamp it; found in the
            integrand's jaxpr). While it runs (`equinox.error_if`, a `RuntimeError`): `u`
            outside [0, 1)^d or not finite (`jaxmc.estimators.checked`) and, with a
            `distribution`, a negative, NaN or infinite pdf. After it, `Estimate.require_valid`:
            a `ValueError` with the count when any contribution was invalid (NaN/inf, or a pdf
            <= 0 where the integrand is not 0). Under an outer `jit`/`vmap`/`grad` that count
            is traced, so that last check is an `equinox.error_if` raised as a `RuntimeError`
            when the program runs, without the count. The compiled stream of `checks=True` is
            a separate program; `checks=False` adds nothing.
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
        if dimension is not None and _positive_index("dimension", dimension) != (
            distribution.dimension
        ):
            raise ValueError(
                f"dimension={dimension} disagrees with the distribution's {distribution.dimension}"
            )
        contribution = importance_sampling(integrand, distribution, checks=checks)
    else:
        contribution = as_contribution(
            integrand, None if dimension is None else _positive_index("dimension", dimension)
        )
        if checks:
            with _noting_trace(integrand, contribution, None):
                _check_reads_of_u(contribution)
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
    num_samples = _positive_index("num_samples", num_samples)
    replicates = _positive_index("num_replicates", replicates)
    if chunk_size is not None:
        chunk_size = _positive_index("chunk_size", chunk_size)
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
    # The integrand is traced once, here; the program below evaluates its jaxpr with the
    # constants it captured (and its floating-point literals) as arguments, so that a loop that
    # builds a new closure per parameter value lowers to the same program every time.
    with _noting_trace(integrand, contribution, distribution):
        function, constants, output, structure, forward_structure = hoist_constants(
            contribution, jax.ShapeDtypeStruct((contribution.dimension,), _default_float())
        )
    if not _any_tracer((key, constants)):
        # Nothing of this call can be differentiated, so `custom_jvp` rules do not matter.
        structure = forward_structure
    if not jnp.issubdtype(output.dtype, jnp.floating):
        raise ValueError(f"the integrand must return floating-point values, got {output.dtype}")
    if chunk_size is None:
        channel_count = max(1, int(np.prod(output.shape)))
        chunk_size = max(1024, DEFAULT_CHUNK_SIZE // channel_count)
    devices = 1 if mesh is None else mesh.size
    if per_replicate < devices:
        raise ValueError(
            f"{per_replicate} samples per replicate cannot be split over {devices} devices"
        )
    plan = _Plan(
        replicates=replicates,
        per_replicate=per_replicate,
        devices=devices,
        per_chunk=min(max(chunk_size // replicates, 1), per_replicate // devices),
        dimension=contribution.dimension,
        evaluations=contribution.evaluations,
        channels=tuple(output.shape),
        dtype=output.dtype,
        independent=independent,
        finite_design=finite_design,
        atol=float(atol),
        rtol=float(rtol),
        min_samples=None if min_samples is None else max(int(min_samples), 1),
    )
    # One compiled program per call (not one per loop and branch, as eager `lax` control flow
    # would give); under an outer `jit` it is inlined. A later call whose integrand has the
    # same structure (a new closure over other constants: a parameter sweep) reuses the jitted
    # program: nothing is traced, lowered or compiled again.
    program = _PROGRAMS.get(
        _program_key(plan, point_set, structure, mesh),
        lambda: jax.jit(functools.partial(_program, plan, point_set, function, mesh)),
    )
    with warnings.catch_warnings():
        # Warned above, with the numbers a user chose; the point set would repeat it per chunk.
        warnings.filterwarnings("ignore", message="The balance properties of Sobol")
        result = program(key, constants)
    if checks:
        # After the program, on its count: nothing per sample, and no change to the program.
        result = _require_valid(result, "jaxmc.integrate(checks=True)")
    return result


def _positive_index(name: str, value) -> int:
    """A positive integer-like value (`operator.index`: NumPy integers too) as a Python int."""
    from ._points._common import as_index

    try:
        index = as_index(name, value)
    except ValueError:
        raise ValueError(f"{name} must be a positive int, got {value!r}") from None
    if index < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return index


@contextlib.contextmanager
def _noting_trace(integrand, contribution: Contribution, distribution):
    """Adds `_trace_note` to an exception raised while the integrand is traced."""
    try:
        yield
    except Exception as error:
        # JAX's message ("Too many indices", "dot_general requires contracting dimensions")
        # names neither the integrand nor what integrate gives it.
        error.add_note(_trace_note(integrand, contribution, distribution))
        raise


def _trace_note(integrand, contribution: Contribution, distribution) -> str:
    """What `integrate` calls the integrand with and what it expects back (for a failed trace)."""
    d = contribution.dimension
    returns = (
        "It must return a floating-point scalar, or an array of one fixed shape (the channels), "
        "for that one point."
    )
    if distribution is not None:
        return (
            "jaxmc.integrate traced the integrand at one sample x of "
            f"{type(distribution).__name__} (x, pdf = sample_and_pdf(u) for one u of shape "
            f"({d},)); it is vmapped over the "
            f"samples for you, so it must not index a batch (x[:, 0]). {returns}"
        )
    what = "the Contribution" if isinstance(integrand, Contribution) else "the integrand"
    return (
        f"jaxmc.integrate traced {what} at one point u, a float array of shape ({d},) "
        f"(dimension={d}); it is vmapped over the points for you, so it must not index a batch "
        f"(u[:, 0] -> use u[0]). {returns}"
    )


# Index arithmetic of at most this many elements is evaluated while scanning a jaxpr.
_SMALL_VALUE = 64
_FOLDED = frozenset(
    "add sub mul neg lt le gt ge eq ne select_n convert_element_type broadcast_in_dim reshape "
    "squeeze concatenate clamp max min rem div and or not abs sign expand_dims iota".split()
)
# Calls whose sub-jaxpr runs exactly once on the call's inputs: known values pass into them.
_CALLS = frozenset("pjit jit closed_call core_call remat checkpoint custom_jvp_call".split())
# Ops whose output is u itself, seen again.
_ALIASES = frozenset("convert_element_type copy copy_p optimization_barrier".split())


def _check_reads_of_u(contribution: Contribution) -> None:
    """`ValueError` when `contribution` reads its `u` at a static index outside [0, dimension).

    JAX clamps such an index (`u[5]` of a `(2,)` array is `u[1]`), so the estimate would be of
    another integral. Found from the jaxpr (one trace, no evaluation of the integrand): the
    start of every `dynamic_slice` and the indices of every `gather` of `u` whose values follow
    from constants. Reads through a computed alias of `u`, loops or data-dependent indices are
    not seen; slices such as `u[:5]` are cut to the array by NumPy semantics and not seen either.
    """
    dimension = contribution.dimension
    closed = jax.make_jaxpr(contribution)(jax.ShapeDtypeStruct((dimension,), _default_float()))
    known = {
        var: value
        for var, value in zip(closed.jaxpr.constvars, closed.consts)
        if not isinstance(value, jax.core.Tracer) and np.size(value) <= _SMALL_VALUE
    }
    reads: list[int] = []
    # Evaluated as constants even under an outer `jit`, whose trace would otherwise take them.
    with jax.ensure_compile_time_eval():
        _scan_reads(closed.jaxpr, known, {closed.jaxpr.invars[0]}, dimension, reads)
    if not reads:
        return
    wanted = sorted(set(reads))
    needed = max(index + 1 if index >= 0 else -index for index in wanted)
    shown = ", ".join(f"u[{index}]" for index in wanted[:5])
    raise ValueError(
        f"jaxmc.integrate(checks=True): the integrand reads {shown}, but dimension={dimension} "
        f"gives it u of shape ({dimension},) (JAX clamps out-of-range indices, so it would "
        f"silently read another coordinate): it should have been dimension={needed}"
    )


def _scan_reads(jaxpr, known: dict, aliases: set, dimension: int, reads: list) -> None:
    """Append to `reads` the out-of-range indices of `u` (any var in `aliases`) in `jaxpr`."""
    from jax.extend import core as jax_core

    def value(var):
        if isinstance(var, jax_core.Literal):
            return np.asarray(var.val)
        return known.get(var)

    def out_of_range(starts, size: int) -> None:
        # Indices arrive wrapped once (jnp adds `dimension` to a negative one).
        for start in np.asarray(starts).reshape(-1).tolist():
            if start < 0:
                reads.append(int(start) - dimension)
            elif start + size > dimension:
                reads.append(int(start) + size - 1)

    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        operand = eqn.invars[0] if eqn.invars else None
        is_u = (
            operand is not None
            and not isinstance(operand, jax_core.Literal)
            and (operand in aliases)
        )
        if is_u and name == "dynamic_slice" and len(eqn.invars) >= 2:
            start = value(eqn.invars[1])
            if start is not None:
                out_of_range(start, eqn.params["slice_sizes"][0])
        elif is_u and name == "gather":
            indices = value(eqn.invars[1])
            numbers = eqn.params["dimension_numbers"]
            if indices is not None and tuple(numbers.start_index_map) == (0,):
                out_of_range(indices, eqn.params["slice_sizes"][0])
        if is_u and name in _ALIASES and eqn.outvars[0].aval.shape == (dimension,):
            aliases.add(eqn.outvars[0])
        subs = [
            p for p in eqn.params.values() if isinstance(p, (jax_core.ClosedJaxpr, jax_core.Jaxpr))
        ]
        for sub in subs:
            inner = sub.jaxpr if isinstance(sub, jax_core.ClosedJaxpr) else sub
            if len(inner.invars) != len(eqn.invars):
                continue
            inner_known, inner_aliases = {}, set()
            for outer, var in zip(eqn.invars, inner.invars):
                if not isinstance(outer, jax_core.Literal) and outer in aliases:
                    inner_aliases.add(var)
                # Only a call runs its body once on these inputs (a loop's carry changes).
                if name in _CALLS and value(outer) is not None:
                    inner_known[var] = value(outer)
            if isinstance(sub, jax_core.ClosedJaxpr):
                for var, constant in zip(inner.constvars, sub.consts):
                    if not isinstance(constant, jax.core.Tracer):
                        inner_known[var] = np.asarray(constant)
            if inner_aliases or name in _CALLS:
                _scan_reads(inner, inner_known, inner_aliases, dimension, reads)
            if name in _CALLS:
                # Known results of the call (an index computed in a nested `jit`) flow out.
                for outer, var in zip(eqn.outvars, inner.outvars):
                    if isinstance(var, jax_core.Literal):
                        known[outer] = np.asarray(var.val)
                    elif var in inner_known:
                        known[outer] = inner_known[var]
        if (
            name in _FOLDED
            and not subs
            and all(value(v) is not None for v in eqn.invars)
            and all(np.prod(v.aval.shape) <= _SMALL_VALUE for v in eqn.outvars)
        ):
            outputs = eqn.primitive.bind(*(value(v) for v in eqn.invars), **eqn.params)
            outputs = outputs if eqn.primitive.multiple_results else [outputs]
            for var, output in zip(eqn.outvars, outputs):
                known[var] = np.asarray(output)


# Jitted `integrate` programs by structure: see `jaxmc._compile.ProgramCache`.
_PROGRAMS = ProgramCache()


def _any_tracer(tree) -> bool:
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(tree))


def _program_key(plan, point_set, structure, mesh):
    """The cache key of an `integrate` program, or None (not reused) when a part is unkeyable."""
    if structure is None:
        return None
    points_key = structural_value_key(point_set)
    if points_key is None:
        return None
    return (plan, points_key, structure, mesh)


@dataclasses.dataclass(frozen=True)
class _Plan:
    """The static shape of one `integrate` call (everything the compiled program depends on)."""

    replicates: int
    per_replicate: int
    devices: int
    per_chunk: int
    dimension: int
    evaluations: int
    channels: tuple[int, ...]
    dtype: Any
    independent: bool
    finite_design: bool
    atol: float
    rtol: float
    min_samples: int | None

    @property
    def use_tolerance(self) -> bool:
        return self.atol > 0 or self.rtol > 0


# A chunk whose mean lies more than this many of its deviations from the shift loses about
# log2(ratio^2) bits of its variance to cancellation; it is redone robustly.
_SHIFT_RATIO = 32.0


def _chunk_estimate(
    values: Array, rows: Array, count: ArrayLike, running: Estimate, evaluations: int
) -> Estimate:
    """Estimate of each replicate's chunk `values` (R, n, *channels).

    `rows` (n,) marks the rows that belong to the stream (False rows are padding: neither
    counted nor invalid) and `count` is their number (known from the indices; a sum over the
    rows would be one more reduction to compile). Non-finite values enter as 0 and are counted
    in `num_invalid`.

    The fast path is one fused pass (`row_statistics`) of the sums of (v - shift) / scale and
    its square, with the shift and the power-of-two scale taken from the running estimate
    (what a hand-written loop does). When they cannot be trusted — the first chunk, an
    overflow, or a chunk mean so far from the shift that the variance would cancel — the chunk
    is redone by the robust passes of `from_contributions` (a branch that runs rarely).
    """
    dtype = values.dtype
    replicates, num = values.shape[:2]
    channels = values.shape[2:]
    flat = values.reshape(replicates, num, -1)
    n = jnp.asarray(count, dtype)
    safe_n = jnp.maximum(n, 1.0)
    shift = running.mean.reshape(replicates, -1)
    scale = jax.lax.stop_gradient(
        _power_of_two_scale(running.standard_deviation.reshape(replicates, -1))
    )
    first, second, low, high, invalid = row_statistics(flat, rows, shift, 1.0 / scale)
    mean = shift + scale * (first / safe_n)
    squares = jnp.maximum(second - first * (first / safe_n), 0.0)
    deviation = scale * jnp.sqrt(squares / jnp.maximum(n - 1.0, 1.0))
    finite = jnp.isfinite(first) & jnp.isfinite(second) & jnp.isfinite(deviation)
    # Cancellation: the sums are exact enough when the shift lies within a few deviations of
    # the chunk's mean; a constant chunk equal to the shift has zero deviations, also exact.
    close = (jnp.abs(mean - shift) <= _SHIFT_RATIO * deviation) | ((low == high) & (low == shift))
    trusted = (running.count[0] > 0) & jnp.all(finite & close)
    ones = jnp.ones((replicates,), dtype)

    def fast():
        return Estimate(
            jnp.where(n > 0, mean, 0.0).reshape((replicates,) + channels),
            jnp.where(n > 1, deviation, 0.0).reshape((replicates,) + channels),
            n * ones,
            n * evaluations * ones,
            invalid,
        )

    def robust():
        return jax.vmap(
            lambda v: from_contributions(v, rows, samples_per_contribution=evaluations)
        )(values)

    return jax.lax.cond(trusted, fast, robust)


def _program(plan: _Plan, point_set, function, mesh, key, constants) -> Estimate:
    """The whole stream of one `integrate` call, as one traceable function of (key, constants)."""
    replicates, per_chunk = plan.replicates, plan.per_chunk
    contribution = lambda u: function(constants, u)  # noqa: E731
    options = {"total": plan.per_replicate} if plan.finite_design else {}
    replicate_keys = jax.random.split(key, replicates) if replicates > 1 else key[None]

    def values_at(start) -> Array:
        """Contributions of indices [start, start + per_chunk), each replicate: (R, n, *ch)."""

        def one_replicate(replicate_key):
            u = point_set(replicate_key, per_chunk, plan.dimension, start=start, **options)
            return jax.vmap(contribution)(u)

        if replicates == 1:
            return one_replicate(key)[None]
        return jax.vmap(one_replicate)(replicate_keys)

    empty = jax.vmap(lambda _: empty_estimate(plan.channels, plan.dtype))(jnp.arange(replicates))
    start_state = _Accumulator(empty, jnp.zeros((replicates,) + plan.channels, plan.dtype))

    def finalize(per: Estimate) -> Estimate:
        """The answer from per-replicate estimates (leading axis: replicates)."""
        if plan.independent:
            merged = jax.tree.map(lambda leaf: leaf[0], per)
            for r in range(1, replicates):
                merged = combine(merged, jax.tree.map(lambda leaf, r=r: leaf[r], per))
            return merged
        return from_replicates(per)

    def stream(begin, end, num_chunks: int, merged_view) -> _Accumulator:
        """Per-replicate accumulator of the indices [begin, end) in chunks of `per_chunk`.

        Chunk i covers [begin + i * per_chunk, ...); the last one is moved back to end where
        the range ends, and its rows that the previous chunk covered are masked, so every
        point the program evaluates is a point of the stream (a finite design has no others).
        `merged_view(accumulator)` is the estimate of all devices together, which the stopping
        rule reads. `begin` and `end` may be traced (a device's block).
        """
        offsets = jnp.arange(per_chunk, dtype=jnp.uint32)

        def advance(accumulator, chunk_index):
            nominal = begin + chunk_index.astype(jnp.uint32) * jnp.uint32(per_chunk)
            start = jnp.minimum(nominal, end - jnp.uint32(per_chunk))
            rows = (start + offsets >= nominal) & (start + offsets < end)
            # start <= nominal, and start + per_chunk <= end: no uint32 wrap-around.
            count = jnp.where(nominal < end, start + jnp.uint32(per_chunk) - nominal, 0)
            chunk = _chunk_estimate(
                values_at(start), rows, count, accumulator.estimate, plan.evaluations
            )
            return jax.vmap(_merge)(accumulator, chunk)

        if num_chunks == 1 and isinstance(begin, int):
            # One chunk at a static start: no loop, and a static start lets point sets
            # specialise (Sobol' visits only the bits its indices use).
            values = values_at(begin)
            rows = jnp.ones((per_chunk,), bool)
            chunk = _chunk_estimate(values, rows, per_chunk, start_state.estimate, plan.evaluations)
            return jax.vmap(_merge)(start_state, chunk)
        begin, end = jnp.uint32(begin), jnp.uint32(end)
        if not plan.use_tolerance:
            return jax.lax.fori_loop(
                0, num_chunks, lambda i, a: advance(a, jnp.asarray(i)), start_state
            )
        minimum = per_chunk if plan.min_samples is None else plan.min_samples

        def reached(accumulator):
            merged = merged_view(accumulator)
            current = finalize(merged)
            limit = jnp.maximum(plan.atol, plan.rtol * jnp.abs(current.mean))
            return jnp.all(current.standard_error <= limit) & (merged.count[0] >= minimum)

        def not_done(carry):
            chunk_index, accumulator = carry
            return (chunk_index < num_chunks) & ~reached(accumulator)

        def body(carry):
            chunk_index, accumulator = carry
            return chunk_index + 1, advance(accumulator, chunk_index)

        return jax.lax.while_loop(not_done, body, (jnp.asarray(0), start_state))[1]

    chunks = lambda size: -(-size // per_chunk)  # noqa: E731
    if mesh is None:
        accumulator = stream(
            0, plan.per_replicate, chunks(plan.per_replicate), lambda a: a.estimate
        )
        return finalize(accumulator.estimate)

    devices = plan.devices
    block = plan.per_replicate // devices
    # The last device also takes the indices past devices * block (fewer than `devices`).
    last = plan.per_replicate - (devices - 1) * block

    def merge_devices(per_device: Estimate) -> Estimate:
        # In device order, so every device (and process) computes the same merged value.
        merged = jax.tree.map(lambda leaf: leaf[0], per_device)
        for d in range(1, devices):
            merged = jax.vmap(_combine)(merged, jax.tree.map(lambda leaf, d=d: leaf[d], per_device))
        return merged

    def on_device(index):
        def merged_view(accumulator):
            return merge_devices(gather(accumulator.estimate, mesh))

        begin = index * jnp.uint32(block)
        end = jnp.where(index == devices - 1, jnp.uint32(plan.per_replicate), begin + block)
        accumulator = stream(begin, end, chunks(last), merged_view)
        return merged_view(accumulator)

    return finalize(device_map(on_device, mesh))
