"""The `Estimate` pytree: a Monte Carlo mean with its error, and the merge rule for batches."""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


class Estimate(eqx.Module):
    """A Monte Carlo estimate of an integral with its statistical error.

    The estimate is the mean of `count` independent, identically distributed contributions
    (primary estimates f(X)/p(X), or whole replicate means for randomised QMC). Fields have the
    integrand's output shape `*channels` (scalar for a scalar integrand, `(3,)` for RGB, ...).

    Attributes:
        mean: the estimate of the integral, shape `(*channels)`.
        standard_deviation: sample standard deviation (ddof=1) of one contribution, `(*channels)`.
            It is stored instead of the variance because a float32 variance overflows for
            contributions above ~1e19 and underflows below ~1e-19; the standard deviation does not.
        count: number of independent contributions, a float scalar (never overflows int32).
        num_samples: integrand evaluations behind the estimate (equals `count` for iid sampling,
            `count * points_per_replicate` for randomised QMC), a float scalar.
        num_invalid: contributions that were NaN/inf, or had pdf <= 0 where the integrand is
            non-zero. They enter the mean as 0 and are counted here instead of turning it into NaN.
            A non-zero value means the estimate is biased: look at the integrand or the sampler.
    """

    # Plain `Array`: a stack of estimates (vmap over replicates, pixels) carries extra leading axes.
    mean: Array
    standard_deviation: Array
    count: Array
    num_samples: Array
    num_invalid: Array

    @property
    def variance(self) -> Float[Array, "*channels"]:
        """Sample variance (ddof=1) of one contribution (overflows sooner than the deviation)."""
        return self.standard_deviation**2

    @property
    def standard_error(self) -> Float[Array, "*channels"]:
        """Standard error of `mean`: `standard_deviation / sqrt(count)`."""
        return self.standard_deviation / jnp.sqrt(self._per_channel(self.count))

    def _per_channel(self, value: Array) -> Array:
        """A value of `count`'s (batch) shape, with an axis of length 1 per channel axis.

        In a stack of estimates (vmap) `count` has the batch shape and the mean the batch shape
        followed by the channels: plain broadcasting would align the batch with the channels.
        """
        extra = jnp.ndim(self.mean) - jnp.ndim(value)
        return jnp.reshape(value, jnp.shape(value) + (1,) * max(extra, 0))

    @property
    def relative_error(self) -> Float[Array, "*channels"]:
        """`standard_error / |mean|`; `inf` where only the mean is 0, 0 where both are."""
        error = self.standard_error
        magnitude = jnp.abs(self.mean)
        nonzero = magnitude > 0
        safe = jnp.where(nonzero, magnitude, 1.0)
        return jnp.where(nonzero, error / safe, jnp.where(error > 0, jnp.inf, 0.0))

    def confidence_interval(
        self, level: float = 0.95
    ) -> tuple[Float[Array, "*channels"], Float[Array, "*channels"]]:
        """Two-sided interval `mean ± t * standard_error` at the given confidence level.

        Uses Student's t quantile with `count - 1` degrees of freedom, which matters for randomised
        QMC with few replicates; for large counts it is the normal quantile. With `count < 2`
        the interval is `(-inf, inf)`.
        """
        if not 0.0 < level < 1.0:
            raise ValueError(f"level must lie in (0, 1), got {level}")
        quantile = self._per_channel(student_t_quantile(0.5 + 0.5 * level, self.count - 1.0))
        # Fewer than two contributions say nothing about the error: the interval is unbounded
        # (rather than inf * 0 = NaN).
        half_width = jnp.where(
            self._per_channel(self.count) > 1,
            quantile * self.standard_error,
            jnp.full_like(self.mean, jnp.inf),
        )
        return self.mean - half_width, self.mean + half_width

    def require_valid(self) -> "Estimate":
        """This estimate, if it has no invalid contributions; else a `ValueError` with the count.

        `num_invalid > 0` means NaN/inf contributions or a pdf <= 0 where the integrand is not 0
        entered the mean as 0, so the mean is biased. Works on batched estimates (`vmap`: the
        count over all of them, and how many are affected). On a traced estimate (inside
        `jit`, `vmap`, `grad`) the count is not known when Python runs: the check becomes an
        `equinox.error_if`, raised as a `RuntimeError` when the program runs (without the count;
        call it outside `jit` for the count). Usage: `est = jaxmc.integrate(...).require_valid()`.
        """
        return _require_valid(self, "Estimate.require_valid()")

    def __format__(self, spec: str) -> str:
        return _format(self, spec)

    def __str__(self) -> str:
        return _format(self, "")


_INVALID_CAUSES = (
    "NaN/inf contributions, or a pdf <= 0 where the integrand is not 0; they entered the mean "
    "as 0, so it is biased"
)
_INVALID_FIXES = (
    "Fix the integrand (guard divisions, logs and square roots with jnp.where) or the sampler "
    "(its pdf must be > 0 wherever the integrand is not 0)"
)


def _require_valid(estimate: Estimate, caller: str) -> Estimate:
    """`Estimate.require_valid`, with `caller` naming the check in the messages."""
    import numpy as np

    invalid = estimate.num_invalid
    if isinstance(invalid, jax.core.Tracer):
        # No count exists while tracing: check when the program runs, on one scalar per estimate.
        return eqx.error_if(
            estimate,
            invalid > 0,
            f"{caller}: some contributions are invalid ({_INVALID_CAUSES}). "
            f"{_INVALID_FIXES}. Outside jit, the same check reports the count.",
        )
    invalid = np.asarray(invalid)
    total = float(invalid.sum())
    if total == 0:
        return estimate
    if invalid.ndim:
        affected = int(np.count_nonzero(invalid))
        where = f" in {affected} of the {invalid.size} estimates of this batch {invalid.shape}"
    else:
        where = f" among {float(np.asarray(estimate.num_samples).sum()):.0f} samples"
    raise ValueError(
        f"{caller}: {total:.0f} invalid contributions{where} ({_INVALID_CAUSES}). "
        f"{_INVALID_FIXES}; or look at num_invalid instead of checking."
    )


# At most this many estimates of a batch are printed (then "...").
_SHOWN = 4


def _mean_spec(mean: float, error: float, dtype) -> str:
    """A format for `mean` with the digits its `error` supports: down to the error's second
    significant digit (the error is printed with two), at least 2 and at most the dtype's."""
    import math

    import numpy as np

    if not (math.isfinite(mean) and math.isfinite(error)) or error <= 0 or mean == 0:
        return ".6g"
    last = math.floor(math.log10(error)) - 1  # decimal place of the error's second digit
    digits = math.floor(math.log10(abs(mean))) - last + 1
    most = 17 if np.dtype(dtype).itemsize >= 8 else 9
    return f"#.{min(max(digits, 2), most)}g"


def _format_pair(mean: float, error: float, spec: str, dtype) -> str:
    # A bare "g" (or nothing) asks for the digits the error supports; an explicit precision is
    # the caller's choice.
    automatic = spec in ("", "g")
    text = format(mean, _mean_spec(mean, error, dtype) if automatic else spec)
    if automatic:
        # "#" keeps trailing zeros (1.0000000) but would also leave "12346." and "1.e-05".
        text = text.replace(".e", "e").rstrip(".") if "." in text else text
    return f"{text} ± {_format_error(error)}"


def _format_error(error: float) -> str:
    """Two significant digits, trailing zero kept (0.0090, not 0.009); 0 as "0"."""
    if error == 0 or not (error == error and abs(error) != float("inf")):
        return format(error, ".2g")
    return format(error, "#.2g").replace(".e", "e").rstrip(".")


def _format_channels(mean, error, spec: str, dtype) -> str:
    if mean.ndim == 0:
        return _format_pair(float(mean), float(error), spec, dtype)
    pairs = ", ".join(
        _format_pair(float(m), float(e), spec, dtype) for m, e in zip(mean.ravel(), error.ravel())
    )
    return f"[{pairs}]"


def _format(estimate: Estimate, spec: str) -> str:
    import numpy as np

    if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(estimate)):
        mean = estimate.mean
        return f"Estimate(traced: mean {mean.dtype}{list(mean.shape)})"
    mean = np.asarray(estimate.mean)
    error = np.asarray(estimate.standard_error)
    count = np.asarray(estimate.count)
    invalid = np.asarray(estimate.num_invalid)
    total_invalid = float(invalid.sum())
    if count.ndim == 0:
        suffix = f", {total_invalid:.0f} invalid contributions" if total_invalid else ""
        body = _format_channels(mean, error, spec, mean.dtype)
        return f"{body} (n={float(count):.0f}{suffix})"
    # A batch (vmap over parameters, pixels, ...): count has the batch shape, the mean the batch
    # shape followed by the channels.
    batch = count.shape
    flat_mean = mean.reshape((count.size,) + mean.shape[count.ndim :])
    flat_error = error.reshape(flat_mean.shape)
    shown = [
        _format_channels(flat_mean[i], flat_error[i], spec, mean.dtype)
        for i in range(min(count.size, _SHOWN))
    ]
    if count.size > _SHOWN:
        shown.append("...")
    low, high = float(count.min()), float(count.max())
    n = f"n={low:.0f}" if low == high else f"n={low:.0f}..{high:.0f}"
    suffix = f", {total_invalid:.0f} invalid contributions in all" if total_invalid else ""
    return f"Estimate batch of shape {batch}: {', '.join(shown)} ({n} each{suffix})"


def student_t_quantile(
    probability: ArrayLike, degrees_of_freedom: ArrayLike
) -> Float[Array, "*batch"]:
    """Quantile of Student's t distribution, by bisection on its CDF (jax has no `t.ppf`).

    Args:
        probability: in (0.5, 1), scalar.
        degrees_of_freedom: > 0 (float; non-integers allowed), a scalar or an array (one
            quantile each). Non-positive gives `inf`.
    """
    probability = jnp.asarray(probability)
    dof = jnp.asarray(degrees_of_freedom, probability.dtype)
    safe_dof = jnp.where(dof > 0, dof, 1.0)
    tail = 1.0 - probability

    def upper_tail(t):
        # P(T > t) for t >= 0 through the regularised incomplete beta function.
        return 0.5 * jax.scipy.special.betainc(0.5 * safe_dof, 0.5, safe_dof / (safe_dof + t * t))

    # Bisection on log(t): the quantile spans 1e-3 ... 1e6 over the dof we meet.
    def body(_, bounds):
        low, high = bounds
        middle = 0.5 * (low + high)
        too_small = upper_tail(jnp.exp(middle)) > tail
        return jnp.where(too_small, middle, low), jnp.where(too_small, high, middle)

    # Bounds of the shape of the degrees of freedom (a batch of estimates has one per estimate).
    shape = jnp.broadcast_shapes(jnp.shape(dof), jnp.shape(probability))
    low, high = jax.lax.fori_loop(
        0,
        80,
        body,
        (jnp.full(shape, -12.0, probability.dtype), jnp.full(shape, 16.0, probability.dtype)),
    )
    return jnp.where(dof > 0, jnp.exp(0.5 * (low + high)), jnp.inf)


def _power_of_two_scale(magnitude: Array) -> Array:
    """A power of two near `magnitude` (1 where it is 0 or not finite): 2^e with
    magnitude = m 2^e, m in [0.5, 1), as `ldexp(1, frexp(magnitude)[1])`.

    Scaling by a power of two is exact, so a constant integrand keeps its exact mean, while the
    scaled values stay O(1) and their squares neither overflow nor underflow. Computed on the
    exponent bits (a few integer ops: `frexp`/`ldexp` expand to ~100 operations each, which
    XLA compiles at every use).
    """
    magnitude = jnp.asarray(magnitude)
    dtype = magnitude.dtype
    info = jnp.finfo(dtype)
    integer = jnp.int32 if info.bits == 32 else jnp.int64
    mantissa_bits = info.nmant
    bias = info.maxexp - 1
    usable = (magnitude > 0) & jnp.isfinite(magnitude)
    biased = jax.lax.shift_right_logical(
        jax.lax.bitcast_convert_type(jnp.abs(magnitude), integer), integer(mantissa_bits)
    )
    # frexp's exponent is floor(log2) + 1 = biased - bias + 1 (subnormals: below the clip).
    # Keep the scale and its reciprocal normal numbers: near the float maximum 2**exponent would
    # overflow to inf (and scaled values become 0 * inf = NaN), and CPUs flush subnormals to 0.
    # Scaled magnitudes then stay below 4.
    exponent = jnp.clip(biased - (bias - 1), info.minexp + 1, info.maxexp - 2)
    power = jax.lax.bitcast_convert_type(
        jax.lax.shift_left(exponent + bias, integer(mantissa_bits)).astype(integer), dtype
    )
    return jnp.where(usable, power, jnp.ones((), dtype))


def row_statistics(
    values: Array, rows: Array, shift: Array, inverse_scale: Array
) -> tuple[Array, Array, Array, Array, Array]:
    """One fused pass over the rows (axis -2) of `values` (..., n, C).

    With `clean` the values where finite and 0 elsewhere, and d = (clean - shift) * inverse_scale
    on the rows marked in `rows` (n,), returns (sum d, sum d^2, min clean, max clean), each of
    shape (..., C), and the number of marked rows holding a non-finite value, (...,).

    They are one variadic `lax.reduce`, which XLA:CPU emits as one loop and compiles in
    milliseconds; separate reductions each go through XLA's tree-reduction rewrite and cost
    ~0.1 s of compilation apiece (about 20x in all), at the same accuracy and run time.
    Differentiable in `values`, `shift` and `inverse_scale` (min and max have zero tangents:
    callers use them for scales and for detecting constants, not as values to differentiate).
    """
    return _row_statistics(values, shift, inverse_scale, rows)


def _deviations(values, shift, inverse_scale, rows):
    marked = rows.reshape((1,) * (values.ndim - 2) + (rows.shape[0], 1))
    finite = jnp.isfinite(values)
    clean = jnp.where(finite, values, jnp.zeros((), values.dtype))
    deviations = jnp.where(
        marked, (clean - shift[..., None, :]) * inverse_scale[..., None, :], 0.0
    ).astype(values.dtype)
    return marked, finite, clean, deviations


@jax.custom_jvp
def _row_statistics(values, shift, inverse_scale, rows):
    dtype = values.dtype
    marked, finite, clean, deviations = _deviations(values, shift, inverse_scale, rows)
    zero = jnp.zeros((), dtype)
    inf = jnp.asarray(jnp.inf, dtype)
    bad = jnp.any(~finite, axis=-1, keepdims=True) & marked
    operands = (
        deviations,
        deviations * deviations,
        jnp.where(marked, clean, inf),
        jnp.where(marked, clean, -inf),
        jnp.broadcast_to(bad, values.shape).astype(dtype),
    )

    def merge(a, b):
        return (
            a[0] + b[0],
            a[1] + b[1],
            jnp.minimum(a[2], b[2]),
            jnp.maximum(a[3], b[3]),
            a[4] + b[4],
        )

    out = jax.lax.reduce(operands, (zero, zero, inf, -inf, zero), merge, (values.ndim - 2,))
    return out[:4] + (out[4][..., 0],)


@_row_statistics.defjvp
def _row_statistics_jvp(primals, tangents):
    values, shift, inverse_scale, rows = primals
    d_values, d_shift, d_inverse_scale, _ = tangents
    out = _row_statistics(values, shift, inverse_scale, rows)
    marked, finite, clean, deviations = _deviations(values, shift, inverse_scale, rows)
    # Plain (transposable) sums: only traced when differentiating.
    d_deviations = jnp.where(
        marked,
        (jnp.where(finite, d_values, 0.0) - d_shift[..., None, :]) * inverse_scale[..., None, :]
        + (clean - shift[..., None, :]) * d_inverse_scale[..., None, :],
        0.0,
    ).astype(values.dtype)
    axis = values.ndim - 2
    d_out = (
        jnp.sum(d_deviations, axis=axis),
        jnp.sum(2.0 * deviations * d_deviations, axis=axis),
    ) + tuple(jnp.zeros_like(x) for x in out[2:])
    return out, d_out


_BLOCK = 256
# Contributions are merged at a quarter of their value, so that differences of two float32
# numbers near the maximum (3e38 and -3e38) cannot overflow; exact except below ~5e-38.
_QUARTER = 0.25


def _chan_merge(a, b):
    """Chan et al.'s merge of (count, mean, root mean square deviation, invalid).

    The spread is kept as the RMS deviation about the mean (not the sum of squares, which
    overflows float32 for a few thousand contributions of 1e37), merged relative to its largest
    term. A single contribution enters as (1 or 0 where masked, value / 4, 0, 0); a non-finite
    mean on either side is such a contribution, which enters as 0 and counts as invalid.
    """

    def clean(state):
        bad = ~jnp.isfinite(state[1])
        return (
            state[0],
            jnp.where(bad, 0.0, state[1]),
            state[2],
            state[3] + jnp.where(bad, state[0], 0.0),
        )

    a, b = clean(a), clean(b)
    count = a[0] + b[0]
    safe_count = jnp.maximum(count, 1.0)
    weight_a, weight_b = a[0] / safe_count, b[0] / safe_count
    delta = b[1] - a[1]
    mean = a[1] + delta * weight_b
    # rms^2 = wa rms_a^2 + wb rms_b^2 + wa wb delta^2, relative to the largest term.
    largest = jnp.maximum(jnp.maximum(a[2], b[2]), jnp.abs(delta))
    safe = jnp.where(largest > 0, largest, 1.0)
    rms = largest * jnp.sqrt(
        weight_a * (a[2] / safe) ** 2
        + weight_b * (b[2] / safe) ** 2
        + weight_a * weight_b * (delta / safe) ** 2
    )
    return count, mean, rms, a[3] + b[3]


@jax.custom_jvp
def _chan_statistics(flat: Array, mask: Array) -> tuple[Array, Array, Array, Array]:
    """(count, mean (C,), standard deviation (C,), invalid rows) of the rows of `flat` (n, C)
    marked in `mask`, in one `lax.reduce` of Chan merges (differentiable through its JVP).

    `flat` is the reduction's only operand computed from the values: XLA:CPU's reduction
    emitter inlines the computation of every operand separately, so each extra operand derived
    from `values` would compile the whole integrand once more into the same loop.
    """
    dtype = flat.dtype
    marked = mask[:, None]
    shape = flat.shape
    quarter = jnp.asarray(_QUARTER, dtype)
    zero = jnp.zeros((), dtype)
    states = (
        jnp.broadcast_to(marked, shape).astype(dtype),
        flat * quarter,
        jnp.zeros(shape, dtype),
        jnp.zeros(shape, dtype),
    )
    # A tree of merges, _BLOCK at a time: a sequential float32 merge of 2^20 rows loses ~1e-5
    # of the mean and ~1e-2 of the deviation, blocks of 256 keep both near 1e-7. Only the
    # first level reads `values`; the others merge the small per-block states. Padding rows
    # are empty states (count 0).
    while states[0].shape[0] > _BLOCK:
        rows = states[0].shape[0]
        blocks = -(-rows // _BLOCK)
        states = tuple(
            jnp.pad(state, ((0, blocks * _BLOCK - rows), (0, 0))).reshape(
                blocks, _BLOCK, state.shape[1]
            )
            for state in states
        )
        states = jax.lax.reduce(states, (zero,) * 4, _chan_merge, (1,))
    count, mean, rms, invalid = jax.lax.reduce(states, (zero,) * 4, _chan_merge, (0,))
    if shape[1] == 1:
        invalid = invalid[0]
    else:
        # A row is invalid once, whichever channels are not finite.
        invalid = jnp.sum(jnp.any(~jnp.isfinite(flat), axis=1) & mask).astype(dtype)
    count = count[0]
    # ddof = 1: rms * sqrt(n / (n - 1)).
    deviation = rms * jnp.sqrt(count / jnp.maximum(count - 1.0, 1.0)) / quarter
    deviation = jnp.where(count > 1, deviation, 0.0)
    return count, mean / quarter, deviation, invalid


@_chan_statistics.defjvp
def _chan_statistics_jvp(primals, tangents):
    flat, mask = primals
    d_flat, _ = tangents
    count, mean, deviation, invalid = _chan_statistics(flat, mask)
    usable = jnp.isfinite(flat) & mask[:, None]
    d_values = jnp.where(usable, d_flat, 0.0)
    clean = jnp.where(usable, flat, 0.0)
    # Plain (transposable) sums, traced only when differentiating. Invalid rows enter as the
    # constant 0; d std = sum((v - mean) dv) / ((n - 1) std).
    d_mean = jnp.sum(d_values, axis=0) / jnp.maximum(count, 1.0)
    centred = jnp.where(mask[:, None], clean - mean[None], 0.0)
    safe = jnp.where(deviation > 0, deviation, 1.0)
    d_deviation = jnp.where(
        (deviation > 0) & (count > 1),
        jnp.sum(centred * d_values, axis=0) / (jnp.maximum(count - 1.0, 1.0) * safe),
        0.0,
    )
    zero = jnp.zeros_like(count)
    return (count, mean, deviation, invalid), (zero, d_mean, d_deviation, jnp.zeros_like(invalid))


@jax.jit
def from_contributions(
    # Plain `Array`: the checks below give clearer messages than a type-check error would.
    values: Array,
    mask: Array | None = None,
    *,
    samples_per_contribution: ArrayLike = 1.0,
) -> Estimate:
    """Estimate from a batch of iid contributions along axis 0 (the secondary estimator).

    Non-finite contributions enter as 0 and are counted in `num_invalid`. One pass of Chan,
    Golub and LeVeque's pairwise update (a `lax.reduce` whose elements are (count, mean, RMS
    deviation)): no sum can overflow or cancel, contributions of 1e30 or 1e-30
    are fine in float32, and a constant batch has exactly its value as mean and 0 as
    deviation. One pass also matters for compilation: XLA fuses the computation of `values`
    into the reduction, and a second pass would compile that computation a second time.

    Args:
        values: contributions, shape `(num, *channels)`, floating point.
        mask: optional `(num,)` booleans; False rows are left out entirely (padding of the last
            chunk of a stream), they are neither counted nor invalid.
        samples_per_contribution: integrand evaluations per contribution (for `num_samples`).
    """
    values = jnp.asarray(values)
    if not jnp.issubdtype(values.dtype, jnp.floating):
        raise ValueError(f"contributions must be floating point, got {values.dtype}")
    if values.ndim == 0 or values.shape[0] == 0:
        raise ValueError(f"need at least one contribution along axis 0, got shape {values.shape}")
    dtype = values.dtype
    num = values.shape[0]
    channels = values.shape[1:]
    if mask is None:
        mask = jnp.ones((num,), bool)
    elif mask.shape != (num,) or mask.dtype != jnp.bool_:
        raise ValueError(f"mask must be booleans of shape ({num},), got {mask.dtype}{mask.shape}")
    count, mean, deviation, invalid = _chan_statistics(values.reshape(num, -1), mask)
    samples = jnp.asarray(samples_per_contribution, dtype) * count
    return Estimate(
        mean=mean.reshape(channels),
        standard_deviation=deviation.reshape(channels),
        count=count,
        num_samples=samples,
        num_invalid=invalid,
    )


def combine(first: Estimate, second: Estimate) -> Estimate:
    """Merge two estimates of one integral from independent batches (Chan et al.'s pairwise update).

    Equals `from_contributions` of the concatenated batches up to rounding. Either side may be
    empty (`count == 0`). Both must have the same shapes (channels, and any leading batch axes)
    and dtypes field by field, else a `ValueError` at trace time: broadcasting a scalar estimate
    against an RGB one would silently merge different integrals. Safe in float32 at extreme
    magnitudes because the sums of squares are formed relative to a common scale.
    """
    # Checked outside `jit`, so the messages name the arguments, not tracers.
    _check_compatible(first, second)
    return _combine(first, second)


@jax.jit
def _combine(first: Estimate, second: Estimate) -> Estimate:
    total = first.count + second.count
    safe_total = jnp.where(total > 0, total, 1.0)
    delta = second.mean - first.mean
    mean = first.mean + delta * (second.count / safe_total)
    safe_scale = _power_of_two_scale(
        jnp.maximum(
            jnp.maximum(first.standard_deviation, second.standard_deviation), jnp.abs(delta)
        )
    )
    first_part = (first.standard_deviation / safe_scale) ** 2 * jnp.maximum(first.count - 1.0, 0.0)
    second_part = (second.standard_deviation / safe_scale) ** 2 * jnp.maximum(
        second.count - 1.0, 0.0
    )
    cross = (delta / safe_scale) ** 2 * (first.count * (second.count / safe_total))
    scaled = jnp.sqrt((first_part + second_part + cross) / jnp.maximum(total - 1.0, 1.0))
    return Estimate(
        mean=mean,
        standard_deviation=jnp.where(total > 1, scaled * safe_scale, 0.0),
        count=total,
        num_samples=first.num_samples + second.num_samples,
        num_invalid=first.num_invalid + second.num_invalid,
    )


def _check_compatible(first, second) -> None:
    for name, estimate in (("first", first), ("second", second)):
        if not isinstance(estimate, Estimate):
            raise TypeError(
                f"combine merges two Estimates; {name} has type {type(estimate).__name__}"
            )
    for field in ("mean", "standard_deviation", "count", "num_samples", "num_invalid"):
        a, b = getattr(first, field), getattr(second, field)
        if jnp.shape(a) != jnp.shape(b) or jnp.result_type(a) != jnp.result_type(b):
            raise ValueError(
                f"combine needs estimates of the same shape and dtype; {field} is "
                f"{jnp.result_type(a)}{list(jnp.shape(a))} and {jnp.result_type(b)}"
                f"{list(jnp.shape(b))} (different channels, or a float32/float64 mix)"
            )
        if not jnp.issubdtype(jnp.result_type(a), jnp.floating):
            raise ValueError(
                f"combine needs floating-point estimates; {field} is {jnp.result_type(a)}"
            )


def empty_estimate(shape: tuple[int, ...], dtype) -> Estimate:
    """An estimate of zero contributions (the identity of `combine`), channels of `shape`."""
    zeros = jnp.zeros(shape, dtype)
    zero = jnp.zeros((), dtype)
    return Estimate(zeros, zeros, zero, zero, zero)


def from_replicates(replicates: Estimate) -> Estimate:
    """Randomised-QMC estimate from a stack of per-replicate estimates (leading axis R).

    The mean of the R independent replicate means, with the error from their spread: `count`
    is R, `num_samples` and `num_invalid` add up over every replicate. Within one replicate the
    points may be correlated (Sobol, lattice, ...); only the replicates must be independent.
    """
    result = from_contributions(replicates.mean)
    return Estimate(
        result.mean,
        result.standard_deviation,
        result.count,
        jnp.sum(replicates.num_samples),
        jnp.sum(replicates.num_invalid) + result.num_invalid,
    )
