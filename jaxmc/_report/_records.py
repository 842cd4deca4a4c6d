"""`Record`: the statistics of one (estimator, budget) cell of a convergence study."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ._results import Run


@dataclasses.dataclass(frozen=True)
class Record:
    """Error and cost of one estimator at one budget, over independent replicates.

    Every field is a JSON-safe Python scalar. For a vector-valued integral (`reference` of
    shape `(*channels)`) `mean`, `bias`, `bias_standard_error`, `mean_standard_error` and
    `variance` are averaged over channels, `rmse` is the root mean square over replicates *and*
    channels, and `coverage` is the fraction of (replicate, channel) pairs covered. Statistics
    are over the `replicates - num_nonfinite` runs whose mean was finite.

    Attributes:
        estimator: the estimator's name.
        budget: the budget passed to the estimator (int sample count, or e.g. a tolerance).
        num_samples: mean integrand evaluations per run (reported by the results, else budget).
        replicates: runs measured (each with its own key, each one timing sample).
        seconds: median wall time of one run, in seconds (after the warm-up call).
        seconds_q25: 25th percentile of the run times.
        seconds_q75: 75th percentile of the run times.
        first_call_seconds: wall time of the warm-up call (includes compilation).
        compile_seconds: `max(first_call_seconds - seconds, 0)`, the one-off cost.
        mean: mean of the replicate estimates.
        bias: `mean - reference`.
        bias_standard_error: standard deviation (ddof=1) of the replicate estimates / sqrt(runs).
        rmse: sqrt of the mean of (estimate - reference)^2.
        relative_rmse: `rmse / RMS(reference)`; inf if the reference is 0.
        mean_standard_error: mean of the standard errors the runs reported, None if none did.
        coverage: fraction of runs whose 95% interval contains the reference (None without
            error bars): Student t with count - 1 dof for an `Estimate`, normal otherwise.
        variance: sample variance (ddof=1) of one run's estimate, over the replicates.
        variance_per_sample: `variance * num_samples` (constant for plain MC).
        efficiency: `1 / (variance * seconds)`; inf if the variance is 0.
        num_invalid: invalid contributions summed over runs (`Estimate.num_invalid`; 0 if
            unknown).
        num_nonfinite: runs whose mean had a NaN or inf (or whose standard error had a NaN);
            they are left out of every statistic, but not of the timings.
    """

    estimator: str
    budget: float | int | str
    num_samples: float
    replicates: int
    seconds: float
    seconds_q25: float
    seconds_q75: float
    first_call_seconds: float
    compile_seconds: float
    mean: float
    bias: float
    bias_standard_error: float
    rmse: float
    relative_rmse: float
    mean_standard_error: float | None
    coverage: float | None
    variance: float
    variance_per_sample: float
    efficiency: float
    num_invalid: int
    num_nonfinite: int = 0


FIELD_NAMES = tuple(field.name for field in dataclasses.fields(Record))


def _is_finite(run: Run) -> bool:
    # An infinite standard error is an honest "unknown" (an unbounded interval); NaN is not.
    error_is_nan = run.standard_error is not None and bool(np.any(np.isnan(run.standard_error)))
    return bool(np.all(np.isfinite(run.mean))) and not error_is_nan


def summarize(
    estimator: str,
    budget: float | int | str,
    runs: Sequence[Run],
    seconds: Sequence[float],
    first_call_seconds: float,
    reference: np.ndarray,
) -> Record:
    """The `Record` of one (estimator, budget) cell from its runs and their wall times."""
    finite = [run for run in runs if _is_finite(run)]
    if len(finite) < 2:
        raise ValueError(
            f"estimator {estimator!r} at budget {budget!r}: only {len(finite)} of {len(runs)} "
            "runs returned a finite mean (with a standard error that is not NaN); need at least 2 "
            "for error statistics"
        )
    means = np.stack([run.mean for run in finite]).reshape(len(finite), -1)
    flat_reference = reference.reshape(-1)
    count = len(finite)
    channel_means = means.mean(axis=1)
    mean = float(channel_means.mean())
    rmse = float(np.sqrt(np.mean((means - flat_reference) ** 2)))
    reference_rms = float(np.sqrt(np.mean(flat_reference**2)))
    variance = float(np.mean(np.var(means, axis=0, ddof=1)))
    reported = [run for run in finite if run.standard_error is not None]
    mean_standard_error = coverage = None
    if reported:
        mean_standard_error = float(np.mean([run.standard_error for run in reported]))
        covered = [
            (run.lower.reshape(-1) <= flat_reference) & (flat_reference <= run.upper.reshape(-1))
            for run in reported
        ]
        coverage = float(np.mean(covered))
    median = float(np.median(seconds))
    num_samples = float(np.mean([run.num_samples for run in runs]))
    return Record(
        estimator=estimator,
        budget=budget,
        num_samples=num_samples,
        replicates=len(runs),
        seconds=median,
        seconds_q25=float(np.percentile(seconds, 25)),
        seconds_q75=float(np.percentile(seconds, 75)),
        first_call_seconds=float(first_call_seconds),
        compile_seconds=max(float(first_call_seconds) - median, 0.0),
        mean=mean,
        bias=mean - float(flat_reference.mean()),
        bias_standard_error=float(np.std(channel_means, ddof=1) / math.sqrt(count)),
        rmse=rmse,
        relative_rmse=rmse / reference_rms if reference_rms > 0 else math.inf,
        mean_standard_error=mean_standard_error,
        coverage=coverage,
        variance=variance,
        variance_per_sample=variance * num_samples,
        efficiency=1.0 / (variance * median) if variance * median > 0 else math.inf,
        num_invalid=int(sum(run.num_invalid for run in runs)),
        num_nonfinite=len(runs) - count,
    )
