"""What an estimator may return, and its conversion to host numbers (outside the timed region)."""

from __future__ import annotations

import contextlib
import dataclasses
import numbers
from typing import Any

import jax
import numpy as np

from .._estimators._estimate import Estimate

# Two-sided 95% normal quantile, for results that report a standard error but no count.
NORMAL_QUANTILE_95 = 1.959964


@dataclasses.dataclass(frozen=True)
class Outcome:
    """The result of one estimator run, for estimators that do not return an `Estimate`.

    Registered as a JAX pytree (its fields are leaves), so a jitted estimator may return it.

    Attributes:
        mean: the estimate, a float or an array of shape `(*channels)` (the reference's shape).
        standard_error: its reported standard error (same shape), or None if not reported;
            the 95% interval is `mean ± 1.959964 * standard_error`.
        num_samples: integrand evaluations behind the estimate; None means "the budget".
    """

    mean: Any
    standard_error: Any = None
    num_samples: Any = None


jax.tree_util.register_dataclass(
    Outcome, data_fields=["mean", "standard_error", "num_samples"], meta_fields=[]
)


@dataclasses.dataclass(frozen=True)
class Run:
    """One replicate's result on the host, float64, shapes `(*channels)`."""

    mean: np.ndarray
    standard_error: np.ndarray | None
    lower: np.ndarray | None
    upper: np.ndarray | None
    num_samples: float
    num_invalid: int


@jax.jit
def _estimate_interval(estimate: Estimate):
    # Jitted so that Student's t bisection compiles once per shape, not once per replicate.
    return estimate.confidence_interval(0.95)


def _host(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise TypeError(f"the result's {name} is not numeric: {value!r}") from error
    if array.shape != shape:
        raise ValueError(
            f"the result's {name} has shape {array.shape}, but the reference has shape {shape}"
        )
    return array


def _count(value: Any, budget: Any) -> float:
    if value is None:
        if not isinstance(budget, numbers.Real) or isinstance(budget, bool):
            raise TypeError(
                f"the result does not report num_samples and the budget {budget!r} is not a "
                "number; return an Outcome (or Estimate) with num_samples"
            )
        return float(budget)
    count = np.asarray(value, dtype=np.float64)
    if count.shape != ():
        raise ValueError(f"num_samples must be a scalar, got shape {count.shape}")
    return float(count)


def to_run(result: Any, budget: Any, shape: tuple[int, ...]) -> Run:
    """Convert an estimator's result to a `Run` (host float64 numbers).

    Accepts an `Estimate` (its own Student-t 95% interval), an `Outcome` or a
    `(mean, standard_error)` tuple (normal 95% interval), or a bare mean (no interval).
    """
    if isinstance(result, Estimate):
        # An estimate made under `jax.enable_x64` keeps float64 for its interval, even when the
        # report itself runs with x64 off.
        wide = any(np.asarray(leaf).dtype == np.float64 for leaf in jax.tree.leaves(result))
        with jax.enable_x64(True) if wide else contextlib.nullcontext():
            lower, upper = _estimate_interval(result)
        return Run(
            mean=_host(result.mean, "mean", shape),
            standard_error=_host(result.standard_error, "standard_error", shape),
            lower=_host(lower, "interval", shape),
            upper=_host(upper, "interval", shape),
            num_samples=_count(result.num_samples, budget),
            num_invalid=int(np.asarray(result.num_invalid, dtype=np.float64)),
        )
    if isinstance(result, Outcome):
        mean, error, num_samples = result.mean, result.standard_error, result.num_samples
    elif isinstance(result, tuple):
        if len(result) != 2:
            raise TypeError(
                f"a tuple result must be (mean, standard_error), got {len(result)} elements"
            )
        (mean, error), num_samples = result, None
    else:
        mean, error, num_samples = result, None, None
    mean = _host(mean, "mean", shape)
    if error is None:
        return Run(mean, None, None, None, _count(num_samples, budget), 0)
    error = _host(error, "standard_error", shape)
    half_width = NORMAL_QUANTILE_95 * error
    lower, upper = np.asarray(mean - half_width), np.asarray(mean + half_width)
    return Run(mean, error, lower, upper, _count(num_samples, budget), 0)
