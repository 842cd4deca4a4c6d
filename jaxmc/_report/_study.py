"""`convergence`: run named estimators over budgets and replicates, timing every run."""

from __future__ import annotations

import json
import math
import numbers
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import jax
import numpy as np

from ._convergence_report import ConvergenceReport
from ._records import Record, summarize
from ._results import to_run
from ._timing import WARM_UP_INDEX, replicate_keys, timed_call


def integrate_estimator(integrand: Any, **integrate_kwargs: Any) -> Callable[[Any, int], Any]:
    """An estimator `(key, budget) -> Estimate` running `jaxmc.integrate` under `jax.jit`.

    `budget` is `integrate`'s `num_samples`. One compiled program per budget is cached in the
    returned function, so only the first call per budget compiles (the warm-up call of
    `convergence`); `key` is traced.

    Args:
        integrand: what `jaxmc.integrate` integrates (a function of u with `dimension=`, a
            `Contribution`, or an integrand with `distribution=`).
        **integrate_kwargs: passed to `jaxmc.integrate` (`dimension`, `points`, `distribution`,
            `num_replicates`, ...), everything except `num_samples` and `key`.
    """
    from .._integrate import integrate

    for name in ("num_samples", "key"):
        if name in integrate_kwargs:
            raise TypeError(f"{name} is supplied by the estimator call, not integrate_kwargs")
    programs: dict[Any, Callable] = {}

    def estimator(key, budget):
        program = programs.get(budget)
        if program is None:

            def run(key):
                return integrate(integrand, budget, key=key, **integrate_kwargs)

            program = programs[budget] = jax.jit(run)
        return program(key)

    estimator.programs = programs
    return estimator


def _check_budget(name: str, budget: Any) -> Any:
    if isinstance(budget, bool) or not isinstance(budget, (numbers.Real, str)):
        raise TypeError(
            f"budgets of {name!r} must be ints, floats or strings (JSON-safe), got {budget!r}"
        )
    if isinstance(budget, numbers.Integral):
        return int(budget)
    if isinstance(budget, numbers.Real):
        return float(budget)
    return budget


def _budget_lists(
    names: Sequence[str], budgets: Any, start_budget: int, max_budget: int
) -> dict[str, Sequence | None]:
    if budgets is None:
        for label, value in (("start_budget", start_budget), ("max_budget", max_budget)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{label} must be a positive int, got {value!r}")
        if start_budget > max_budget:
            raise ValueError(f"start_budget={start_budget} exceeds max_budget={max_budget}")
        return dict.fromkeys(names)
    if isinstance(budgets, Mapping):
        missing = [name for name in names if name not in budgets]
        extra = [name for name in budgets if name not in names]
        if missing or extra:
            raise ValueError(
                f"budgets mapping must name every estimator exactly: missing {missing}, "
                f"unknown {extra}"
            )
        per_name = {name: budgets[name] for name in names}
    else:
        per_name = dict.fromkeys(names, budgets)
    lists = {}
    for name, values in per_name.items():
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
            raise TypeError(f"budgets of {name!r} must be a sequence, got {values!r}")
        if not values:
            raise ValueError(f"budgets of {name!r} is empty")
        lists[name] = [_check_budget(name, value) for value in values]
    return lists


def _doubling(start_budget: int, max_budget: int) -> Iterator[int]:
    budget = start_budget
    while budget <= max_budget:
        yield budget
        budget *= 2


# Loose annotations on the checked arguments: the checks below say what is wrong and how to fix
# it; a runtime type-check error would not.
# A budget whose run time, extrapolated from the previous budget, exceeds this many times
# `max_seconds` is not run at all (see `convergence`).
PREDICTION_MARGIN = 1.5


def _predicted_seconds(previous: Record, budget: Any) -> float:
    """Run time of `budget` extrapolated linearly from the previous record (0: no prediction).

    Only for numeric budgets larger than the previous one: run time grows at most linearly with
    a sample count once fixed costs are paid, so this rarely overestimates. Other budgets (a
    tolerance, a string) are never skipped by prediction.
    """
    numeric = (
        isinstance(budget, numbers.Real)
        and isinstance(previous.budget, numbers.Real)
        and not isinstance(budget, bool)
        and not isinstance(previous.budget, bool)
    )
    if not numeric or previous.budget <= 0 or budget <= previous.budget:
        return 0.0
    return previous.seconds * float(budget) / float(previous.budget)


def convergence(
    estimators: Any,  # Mapping[str, Callable[[key, budget], result]]
    reference: Any,
    budgets: Any = None,  # Sequence | Mapping[str, Sequence] | None
    *,
    key: Any,
    replicates: Any = 16,  # int
    max_seconds: Any = None,  # float | None
    start_budget: Any = 1024,  # int
    max_budget: Any = 2**30,  # int
    progress: bool = True,
    title: str | None = None,
    metadata: Mapping | None = None,
) -> ConvergenceReport:
    """Error against sample count and against wall time of named estimators of one integral.

    For each estimator (in insertion order) and each budget: one warm-up call with a key no
    replicate uses (its time, compilation included, is `first_call_seconds`), then `replicates`
    timed calls `estimator(jax.random.fold_in(key, r), budget)`; the clock runs around the call
    and `jax.block_until_ready` of its result only. The results are compared with `reference`
    (see `Record` for every statistic). The same replicate keys are used for every estimator
    and budget (common random numbers).

    Args:
        estimators: name -> `estimator(key, budget)` returning an `Estimate`, an `Outcome`, a
            `(mean, standard_error)` tuple or a bare mean, shaped like `reference`.
        reference: the exact integral, a finite float or an array of shape `(*channels)`.
        budgets: budgets for every estimator (a sequence), per estimator (a mapping naming
            every estimator), or None: powers of two from `start_budget` up to `max_budget`,
            until a run exceeds `max_seconds` (required then).
        key: a typed `jax.random.key(seed)`.
        replicates: independent runs per budget (>= 2); each is also one timing sample.
        max_seconds: cap on one run. If the first timed run of a budget takes longer, that
            budget is dropped (after its warm-up and that one run) and the estimator's sweep
            ends, so every recorded budget was measured within about the cap; a budget whose
            first run fits but whose median exceeds the cap is kept and ends the sweep. A
            numeric budget whose time, extrapolated linearly from the previous budget's median,
            exceeds 1.5 x the cap is not run at all.
        start_budget: first budget when `budgets` is None.
        max_budget: largest budget when `budgets` is None.
        progress: show a tqdm progress bar on stderr.
        title: stored in the report, shown in tables and plots.
        metadata: JSON-safe extras stored in the report.

    Returns:
        A `ConvergenceReport`.
    """
    from .._points._common import check_key

    if not isinstance(estimators, Mapping):
        raise TypeError(f"estimators must be a mapping name -> estimator, got {estimators!r}")
    if not estimators:
        raise ValueError("estimators is empty: give at least one name -> estimator")
    for name, estimator in estimators.items():
        if not isinstance(name, str):
            raise TypeError(f"estimator names must be strings, got {name!r}")
        if not callable(estimator):
            raise TypeError(f"estimator {name!r} is not callable: {estimator!r}")
    names = list(estimators)
    try:
        reference_array = np.asarray(reference, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise TypeError(f"reference must be a number or an array, got {reference!r}") from error
    if reference_array.size == 0 or not np.all(np.isfinite(reference_array)):
        raise ValueError(f"reference must be finite and non-empty, got {reference!r}")
    if not isinstance(replicates, int) or isinstance(replicates, bool) or replicates < 2:
        raise ValueError(f"replicates must be an int >= 2 (for a variance), got {replicates!r}")
    if replicates >= WARM_UP_INDEX:
        raise ValueError(f"replicates must be below {WARM_UP_INDEX}, got {replicates}")
    if max_seconds is not None and not (
        isinstance(max_seconds, numbers.Real) and math.isfinite(max_seconds) and max_seconds > 0
    ):
        raise ValueError(f"max_seconds must be a finite positive number, got {max_seconds!r}")
    if budgets is None and max_seconds is None:
        raise ValueError("budgets=None sweeps until max_seconds: give budgets or max_seconds")
    lists = _budget_lists(names, budgets, start_budget, max_budget)
    try:
        metadata = json.loads(json.dumps(dict(metadata or {})))
    except (TypeError, ValueError) as error:
        raise TypeError(f"metadata must be JSON-serialisable: {error}") from error
    key = check_key(key)

    from tqdm import tqdm

    keys, warm_up_key = replicate_keys(key, replicates)
    shape = reference_array.shape
    total = None
    if budgets is not None:
        total = sum(len(values) for values in lists.values()) * (replicates + 1)
    records = []
    with tqdm(
        total=total, file=sys.stderr, disable=not progress, unit="run", dynamic_ncols=True
    ) as bar:
        for name in names:
            estimator = estimators[name]
            sweep = lists[name]
            planned = sweep if sweep is not None else _doubling(start_budget, max_budget)
            done = 0
            previous = None
            for budget in planned:
                if (
                    max_seconds is not None
                    and previous is not None
                    and _predicted_seconds(previous, budget) > PREDICTION_MARGIN * max_seconds
                ):
                    break
                bar.set_postfix_str(f"{name} @ {budget}", refresh=False)
                result, first_call = timed_call(estimator, warm_up_key, budget)
                # Converted (and so checked) but not used: it is the compile run.
                to_run(result, budget, shape)
                bar.update(1)
                runs, seconds = [], []
                over_time = False
                for replicate_key in keys:
                    result, duration = timed_call(estimator, replicate_key, budget)
                    seconds.append(duration)
                    runs.append(to_run(result, budget, shape))
                    bar.update(1)
                    if max_seconds is not None and len(seconds) == 1 and duration > max_seconds:
                        # One run past the cap: the budget is dropped and the sweep ends,
                        # rather than paying for every replicate of a run that is too long.
                        over_time = True
                        break
                done += 1
                if over_time:
                    break
                record = summarize(name, budget, runs, seconds, first_call, reference_array)
                records.append(record)
                previous = record
                if max_seconds is not None and record.seconds > max_seconds:
                    break
            if sweep is not None and done < len(sweep):
                # The rest of this sweep is skipped: keep the bar's total honest.
                bar.total -= (len(sweep) - done) * (replicates + 1)
                bar.refresh()
    reference_value = float(reference_array) if shape == () else reference_array.tolist()
    return ConvergenceReport(
        records=tuple(records),
        reference=reference_value,
        replicates=replicates,
        title=title,
        metadata=metadata,
    )


__all__ = ["convergence", "integrate_estimator"]
