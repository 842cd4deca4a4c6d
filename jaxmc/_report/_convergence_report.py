"""`ConvergenceReport`: the records of a study, with tables, files, plots and look-ups."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence

from . import _interpolate, _output
from ._records import Record


@dataclasses.dataclass(frozen=True)
class ConvergenceReport:
    """The result of `convergence`: one `Record` per (estimator, budget), in sweep order.

    Attributes:
        records: the records, estimators in insertion order, budgets in sweep order.
        reference: the exact value, a float or a nested list of shape `(*channels)`.
        replicates: runs per budget that were requested.
        title: optional title of tables and plots.
        metadata: JSON-safe extras (e.g. integrand family, dimension, device).
    """

    records: tuple[Record, ...]
    reference: float | list
    replicates: int
    title: str | None = None
    metadata: dict = dataclasses.field(default_factory=dict)

    @property
    def estimators(self) -> tuple[str, ...]:
        """The estimator names, in insertion order."""
        return tuple(dict.fromkeys(record.estimator for record in self.records))

    def for_estimator(self, name: str) -> tuple[Record, ...]:
        """The records of one estimator, in the budget order of its sweep."""
        records = tuple(record for record in self.records if record.estimator == name)
        if not records:
            raise KeyError(f"no estimator {name!r} in this report; have {list(self.estimators)}")
        return records

    def table(self, format: str = "text", columns: Sequence[str] | None = None) -> str:
        """The records as a table.

        Args:
            format: `"text"` (aligned columns) or `"markdown"` (GitHub-flavoured).
            columns: `Record` field names to show; default: estimator, budget, num_samples,
                seconds, compile_seconds, rmse, relative_rmse, bias, bias_standard_error,
                mean_standard_error, coverage, efficiency, num_invalid, num_nonfinite.

        Floats have 3 significant digits, times carry units (s, ms, µs, ns), a missing value
        (no error bars) is "—".
        """
        return _output.table(self.records, format, columns)

    def __str__(self) -> str:
        return self.table("text")

    def to_csv(self, path: str | os.PathLike) -> None:
        """Write one row per record; the header row is the `Record` field names."""
        _output.write_csv(self.records, path)

    def to_json(self, path: str | os.PathLike) -> None:
        """Write records, reference, replicates, title and metadata; `from_json` reads it back."""
        _output.write_json(self, path)

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> ConvergenceReport:
        """Read a report written by `to_json` (equal to the one written)."""
        document = _output.read_json(path)
        return cls(
            records=tuple(Record(**record) for record in document["records"]),
            reference=document["reference"],
            replicates=document["replicates"],
            title=document["title"],
            metadata=document["metadata"],
        )

    def plot(self, path=None, *, relative: bool = True, slopes: Sequence[float] = (-0.5, -1.0)):
        """Log-log plots of the error against samples (left) and median wall time (right).

        One line with markers per estimator, dashed grey reference lines ∝ N^slope (and
        t^slope) anchored near the curves' first points. Built on `matplotlib.figure.Figure`
        (no pyplot state), so it is safe headless and in threads.

        Args:
            path: if given, save a PNG there (dpi 120).
            relative: plot `relative_rmse` (default) or `rmse`.
            slopes: exponents of the reference lines; `()` for none.

        Returns:
            The `matplotlib.figure.Figure`.
        """
        from . import _plot

        slopes = tuple(slopes)
        if not all(isinstance(s, (int, float)) and math.isfinite(s) for s in slopes):
            raise ValueError(f"slopes must be finite numbers, got {slopes!r}")
        return _plot.plot(self, path, relative=relative, slopes=slopes)

    def _curve(self, name: str, relative: bool) -> tuple[list[float], list[float]]:
        records = self.for_estimator(name)
        times = [record.seconds for record in records]
        errors = [record.relative_rmse if relative else record.rmse for record in records]
        return times, errors

    def time_to_error(self, target: float, *, relative: bool = True) -> dict[str, float | None]:
        """Median wall time each estimator needs to reach an error of `target`.

        Walks each estimator's records in budget order: at the first one whose error is at
        or below `target` it interpolates log(time) linearly in log(error) between that record
        and the previous one. Returns the first budget's time if the first record is already
        at or below target, and None if no record reaches it.

        Args:
            target: error to reach, > 0 (relative RMSE, or RMSE with `relative=False`).
        """
        if not (isinstance(target, (int, float)) and math.isfinite(target) and target > 0):
            raise ValueError(f"target must be a finite positive error, got {target!r}")
        return {
            name: _interpolate.time_to_error(*self._curve(name, relative), target)
            for name in self.estimators
        }

    def error_at_time(self, seconds: float, *, relative: bool = True) -> dict[str, float | None]:
        """Each estimator's error at a median run time of `seconds`.

        Log-log linear interpolation between the records ordered by time; at a measured time
        the error of that record; None when `seconds` lies outside the estimator's measured
        times (no extrapolation).
        """
        if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > 0):
            raise ValueError(f"seconds must be a finite positive time, got {seconds!r}")
        return {
            name: _interpolate.error_at_time(*self._curve(name, relative), seconds)
            for name in self.estimators
        }
