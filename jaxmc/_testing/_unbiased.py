"""Unbiasedness z-tests of an estimator against a known value, and honesty of its error bars."""

import dataclasses
from collections.abc import Callable

import jax
import numpy as np

from .._estimators._estimate import Estimate
from ._result import CheckResult
from ._statistics import f_two_sided, sidak_adjusted, sidak_significance, student_t_two_sided

# 32 replicates detect standard errors reported at half their size with probability ~0.995
# (16: ~0.9) at the default level.
DEFAULT_REPLICATES = 32

# A mean accumulated in a float dtype is known only to its rounding: a few ulps of its
# magnitude per level of a (pairwise) summation of `count` terms. An estimator whose reported
# standard error is below that (zero variance up to rounding, e.g. a Lambertian furnace with
# cosine sampling in float32) is judged against the rounding, not against its error bar.
ROUNDING_ULPS = 2.0


@dataclasses.dataclass(frozen=True, eq=False)
class UnbiasednessResult(CheckResult):
    """Outcome of `unbiasedness` (and `white_furnace`).

    Per-channel arrays have the estimate's channel shape (`()` for a scalar estimator).

    Attributes:
        statistic: z = (mean - truth) / standard_error of the worst channel.
        p_value: family p-value of the whole call: the Šidák-adjusted smallest p-value over
            channels and over the bias and honesty tests. The check passes when it exceeds
            `significance`.
        significance: the per-call level (after the Šidák correction for `num_tests`).
        passed: p_value > significance and no invalid contribution, non-finite mean or
            unusable standard error.
        message: one line: mean, truth, z and p; the honesty F and p; the verdict.
        z: per-channel z statistics.
        bias_p_value: two-sided p-value of the z-test (Student t with `degrees_of_freedom`),
            Šidák-adjusted over channels.
        mean: pooled mean (count-weighted over replicates), per channel.
        standard_error: its standard error from the reported standard errors, per channel.
        truth: the known value, broadcast to the channels.
        degrees_of_freedom: of the t reference, per channel (count - 1 for one estimate,
            Welch-Satterthwaite over replicates).
        num_replicates: independent estimates behind the result (1 for a single `Estimate`).
        honesty_statistic: F = (spread of replicate means) / (reported variance), worst
            channel; about 1 when the standard errors are honest; NaN with one replicate.
        honesty_p_value: two-sided F-test p-value, Šidák-adjusted over channels (NaN with one
            replicate).
        honesty_degrees_of_freedom: (num_replicates - 1, sum of (count_i - 1)).
        num_invalid: invalid contributions reported by the estimates (any makes it fail).
        rounding: the per-channel rounding allowance of the mean (see `unbiasedness`).
    """

    statistic: float
    p_value: float
    significance: float
    passed: bool
    message: str
    z: np.ndarray
    bias_p_value: float
    mean: np.ndarray
    standard_error: np.ndarray
    truth: np.ndarray
    degrees_of_freedom: np.ndarray
    num_replicates: int
    honesty_statistic: float
    honesty_p_value: float
    honesty_degrees_of_freedom: tuple[float, float]
    num_invalid: float
    rounding: np.ndarray


def _run_replicates(estimator: Callable, key, num_replicates: int, jit: bool) -> Estimate:
    keys = jax.random.split(key, num_replicates)
    if jit:
        stacked = jax.jit(lambda all_keys: jax.lax.map(estimator, all_keys))(keys)
    else:
        results = [estimator(keys[index]) for index in range(num_replicates)]
        if not all(isinstance(result, Estimate) for result in results):
            raise ValueError("the estimator must return a jaxmc.estimators.Estimate.")
        stacked = jax.tree_util.tree_map(lambda *leaves: np.stack(leaves), *results)
    if not isinstance(stacked, Estimate):
        raise ValueError("the estimator must return a jaxmc.estimators.Estimate.")
    return stacked


def _as_float64(estimate: Estimate):
    """(mean, standard deviation, count, invalid, eps of the mean's dtype) with a leading
    replicate axis, float64."""
    count = np.asarray(estimate.count, np.float64)
    if count.ndim > 1:
        raise ValueError(
            f"Estimate.count must be a scalar or (num_replicates,), got {count.shape}."
        )
    leading = count.ndim
    accumulated = np.asarray(estimate.mean)
    floating = np.issubdtype(accumulated.dtype, np.floating)
    eps = float(np.finfo(accumulated.dtype if floating else np.float64).eps)
    mean = accumulated.astype(np.float64)
    deviation = np.asarray(estimate.standard_deviation, np.float64)
    if leading == 0:
        mean, deviation, count = mean[None], deviation[None], count[None]
    if mean.shape[:1] != count.shape or deviation.shape != mean.shape:
        raise ValueError(
            f"inconsistent Estimate: mean {mean.shape}, standard deviation {deviation.shape}, "
            f"count {count.shape}."
        )
    invalid = float(np.sum(np.asarray(estimate.num_invalid, np.float64)))
    return mean, deviation, count, invalid, eps


def _format(values, worst: int) -> str:
    flat = np.ravel(values)
    return f"{flat[worst]:.6g}" if flat.size == 1 else f"{flat[worst]:.6g} (channel {worst})"


def _unbiasedness(
    estimator, truth, *, key, num_replicates, significance, num_tests, jit, label
) -> UnbiasednessResult:
    level = sidak_significance(significance, num_tests)
    if isinstance(estimator, Estimate):
        if key is not None or num_replicates is not None:
            raise ValueError("key and num_replicates apply to a callable estimator only.")
        estimate = estimator
    elif callable(estimator):
        num_replicates = DEFAULT_REPLICATES if num_replicates is None else num_replicates
        if not isinstance(num_replicates, int) or num_replicates < 1:
            raise ValueError(f"num_replicates must be a positive int, got {num_replicates}.")
        key = jax.random.key(0) if key is None else key
        estimate = _run_replicates(estimator, key, num_replicates, jit)
    else:
        raise ValueError(f"expected an Estimate or a callable key -> Estimate, got {estimator!r}.")

    means, deviations, counts, num_invalid, eps = _as_float64(estimate)
    replicates = means.shape[0]
    channels = means.shape[1:]
    try:
        truth = np.broadcast_to(np.asarray(truth, np.float64), channels).copy()
    except ValueError as error:
        raise ValueError(
            f"truth of shape {np.shape(truth)} does not match the estimate's channels {channels}."
        ) from error
    num_channels = max(int(np.prod(channels)), 1)
    shape = (replicates,) + (1,) * len(channels)
    n = counts.reshape(shape)

    problems = []
    if num_invalid:
        problems.append(f"{num_invalid:.0f} invalid contributions (NaN/inf or zero pdf)")
    if not (np.all(np.isfinite(means)) and np.all(np.isfinite(deviations))):
        problems.append("non-finite mean or standard deviation")
    if np.any(counts < 2):
        problems.append("an estimate of fewer than 2 contributions has no standard error")

    with np.errstate(divide="ignore", invalid="ignore"):
        weights = n / np.sum(n)
        mean = np.sum(weights * means, axis=0)
        squared_errors = deviations**2 / n
        parts = weights**2 * squared_errors
        variance = np.sum(parts, axis=0)
        standard_error = np.sqrt(variance)
        # Welch-Satterthwaite: the reported variance is a sum of replicates' variances, each
        # estimated with count - 1 degrees of freedom.
        degrees_of_freedom = np.where(
            variance > 0, variance**2 / np.sum(parts**2 / np.maximum(n - 1.0, 1.0), axis=0), np.inf
        )
        difference = mean - truth
        # Rounding of each replicate's mean (and of the truth in that dtype); where the
        # reported error is below it, only a difference beyond the rounding counts.
        rounding = np.max(
            ROUNDING_ULPS
            * eps
            * np.maximum(np.abs(means), np.abs(truth))
            * np.maximum(1.0, np.log2(np.maximum(n, 1.0))),
            axis=0,
        )
        at_rounding = standard_error <= rounding
        difference = np.where(
            at_rounding,
            np.sign(difference) * np.maximum(np.abs(difference) - rounding, 0.0) + 0.0,
            difference,
        )
        z = np.where(
            standard_error > 0,
            difference / standard_error,
            np.where(difference == 0, 0.0, np.sign(difference) * np.inf),
        )
    mean, standard_error = np.asarray(mean), np.asarray(standard_error)
    degrees_of_freedom = np.asarray(degrees_of_freedom)
    z = np.asarray(np.where(np.isfinite(mean), z, np.nan))
    channel_p = np.where(
        np.isnan(z), 0.0, student_t_two_sided(np.nan_to_num(z), degrees_of_freedom)
    )
    worst = int(np.argmin(np.ravel(channel_p)))
    bias_p_value = sidak_adjusted(float(np.min(channel_p)), num_channels)
    parts_text = [
        f"mean {_format(mean, worst)} ± {np.ravel(standard_error)[worst]:.3g} vs truth "
        f"{np.ravel(truth)[worst]:.6g}: z = {np.ravel(z)[worst]:.3g}, p = {bias_p_value:.3g}"
    ]
    if np.any(at_rounding):
        parts_text.append(
            f"{int(np.sum(at_rounding))} channel(s) with errors below the rounding of the mean "
            f"(±{float(np.max(rounding)):.2g}) judged against that rounding"
        )

    honesty_statistic = honesty_p_value = float("nan")
    honesty_dof = (float("nan"), float("nan"))
    components = 1
    if replicates >= 2:
        components = 2
        within_dof = float(np.sum(counts - 1.0))
        honesty_dof = (float(replicates - 1), within_dof)
        with np.errstate(divide="ignore", invalid="ignore"):
            # One-way ANOVA with the replicates as groups: the spread of their means against
            # the reported within-replicate variance. F ~ F(R - 1, sum(n_i - 1)) when the
            # contributions are normal (asymptotically otherwise) and the errors are honest.
            between = np.sum(n * (means - mean) ** 2, axis=0) / (replicates - 1)
            within = np.sum((n - 1.0) * deviations**2, axis=0) / within_dof
            ratio = np.where(within > 0, between / within, np.where(between > 0, np.inf, 1.0))
        channel_honesty = f_two_sided(ratio, *honesty_dof)
        # Error bars at the rounding level cannot be tested by their spread (the replicate
        # means differ by rounding alone): there they pass when the means agree to rounding.
        spread = np.max(np.abs(means - mean), axis=0)
        channel_honesty = np.where(
            at_rounding, np.where(spread <= rounding, 1.0, 0.0), channel_honesty
        )
        worst_honesty = int(np.argmin(np.ravel(channel_honesty)))
        honesty_statistic = float(np.ravel(ratio)[worst_honesty])
        honesty_p_value = sidak_adjusted(float(np.min(channel_honesty)), num_channels)
        parts_text.append(
            f"error bars: F = {_format(ratio, worst_honesty)} on ({replicates - 1}, "
            f"{within_dof:.0f}) dof, p = {honesty_p_value:.3g}"
        )
        smallest = min(bias_p_value, honesty_p_value)
    else:
        smallest = bias_p_value
    p_value = sidak_adjusted(smallest, components)
    # p_value <= level exactly when one component's p-value is at or below this level.
    component_level = sidak_significance(level, components)
    if not bias_p_value > component_level:
        problems.append("the mean is off the truth by more than its error bars allow")
    if replicates >= 2 and not honesty_p_value > component_level:
        problems.append("the reported standard errors do not match the replicates' spread")
    if not p_value > level and not problems:  # rounding between the two Šidák forms
        problems.append("the family p-value is at or below the level")
    passed = not problems
    summary = "; ".join(parts_text) + f"; p = {p_value:.3g} {'>' if p_value > level else '<='} "
    summary += f"{level:.3g} over {replicates} replicate{'s' if replicates > 1 else ''}"
    message = ("passed: " if passed else "FAILED: ") + label + "; ".join([summary, *problems])
    return UnbiasednessResult(
        statistic=float(np.ravel(z)[worst]),
        p_value=float(p_value),
        significance=level,
        passed=passed,
        message=message,
        z=z,
        bias_p_value=float(bias_p_value),
        mean=mean,
        standard_error=standard_error,
        truth=truth,
        degrees_of_freedom=degrees_of_freedom,
        num_replicates=int(replicates),
        honesty_statistic=honesty_statistic,
        honesty_p_value=honesty_p_value,
        honesty_degrees_of_freedom=honesty_dof,
        num_invalid=num_invalid,
        rounding=np.asarray(rounding),
    )


def unbiasedness(
    estimator: Estimate | Callable,
    truth,
    *,
    key=None,
    num_replicates: int | None = None,
    significance: float = 0.01,
    num_tests: int = 1,
    jit: bool = True,
) -> UnbiasednessResult:
    """z-test of an estimator against a known value, using the estimator's own standard error.

    Two forms:

    - `estimator` is an `Estimate`: z = (mean - truth) / standard_error per channel, with a
      Student t reference of count - 1 degrees of freedom (so few RQMC replicates are handled).
      An `Estimate` whose `count` has shape `(R,)` (a stack, e.g. from `jax.vmap`) is read as R
      independent replicates, as below.
    - `estimator` is a callable `key -> Estimate`: it runs on `num_replicates` (default 32)
      independent keys split from `key` (default `jax.random.key(0)`, fixed so the check is
      reproducible), under `jax.jit` + `jax.lax.map` (one compilation, bounded memory; pass
      `jit=False` for a Python loop over a non-traceable estimator). The replicates are pooled
      (count-weighted mean; standard error from their reported errors, Welch-Satterthwaite
      degrees of freedom) for the z-test, and their reported standard errors are checked for
      honesty: the spread of the replicate means against the reported variance is a one-way
      ANOVA F statistic, F(R - 1, sum(count_i - 1)) when the errors are honest; it is tested
      two-sided (over- and under-stated error bars both fail). A standard error reported at
      half its true size gives F ~ 4, caught with probability ~0.995 by 32 replicates.

    Significance: `p_value` is the family p-value of the whole call (Šidák over channels and,
    with replicates, over the bias and honesty tests), so an unbiased estimator with honest
    error bars fails with probability `significance` (asymptotically: the tests assume means
    close to normal, i.e. enough contributions of finite variance). Pass `num_tests` for a
    family of calls (Šidák). Invalid contributions (`Estimate.num_invalid > 0`) fail at once.

    Rounding: a mean accumulated in float32 is known to a few ulps only. Per channel the
    allowance is `2 eps |mean| max(1, log2(count))` (eps of the estimate's dtype, the larger of
    |mean| and |truth|, the largest over replicates). Where the reported standard error is below
    it (a zero-variance estimator up to rounding), the z-test counts only the part of
    |mean - truth| beyond the allowance, and the error bars pass the honesty test when every
    replicate mean lies within the allowance of the pooled mean. Elsewhere the tests are as
    above. A bias larger than the allowance (e.g. 1e-3 relative in float32) still fails.

    Args:
        estimator: an `Estimate` (channels `(*channels)`, or stacked `(R, *channels)` with
            `count` of shape `(R,)`), or a callable `key -> Estimate`.
        truth: the exact value, broadcastable to `(*channels)`.
        key: PRNG key for the replicates (callable form only).
        num_replicates: independent runs of the callable (>= 2 to check the error bars).
        significance: family-wise level of this call (default 0.01).
        num_tests: number of calls sharing `significance` (Šidák correction).
        jit: run the replicates under `jax.jit(jax.lax.map(...))`.

    Returns:
        An `UnbiasednessResult` (truthy when passed; `.check()` raises `AssertionError`).
    """
    return _unbiasedness(
        estimator,
        truth,
        key=key,
        num_replicates=num_replicates,
        significance=significance,
        num_tests=num_tests,
        jit=jit,
        label="",
    )
