"""Two-panel log-log plot of error against samples and against wall time."""

from __future__ import annotations

import fractions
import math
import os

import numpy as np

# Markers cycle per estimator so that curves stay distinguishable in greyscale print.
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">")


def _slope_label(slope: float, variable: str) -> str:
    exponent = fractions.Fraction(slope).limit_denominator(8)
    text = (
        str(exponent.numerator)
        if exponent.denominator == 1
        else (f"{exponent.numerator}/{exponent.denominator}")
    )
    return rf"$\propto {variable}^{{{text}}}$"


def _slope_lines(axes, curves, slopes, variable: str) -> None:
    """Dashed grey reference lines y ∝ x^slope, anchored at the curves' first points."""
    starts = [(x[0], y[0]) for x, y in curves if len(x)]
    if not starts:
        return
    x_low = min(x.min() for x, _ in curves if len(x))
    x_high = max(x.max() for x, _ in curves if len(x))
    if not x_high > x_low:
        return
    # Anchor a little above the geometric mean of the curves' first points, at the left edge.
    anchor_x = math.exp(np.mean([math.log(x) for x, _ in starts]))
    anchor_y = 1.3 * math.exp(np.mean([math.log(y) for _, y in starts]))
    xs = np.geomspace(x_low, x_high, 2)
    for index, slope in enumerate(slopes):
        ys = anchor_y * (xs / anchor_x) ** slope
        axes.plot(
            xs,
            ys,
            linestyle="--",
            color=str(min(0.3 + 0.2 * index, 0.7)),
            linewidth=1.0,
            label=_slope_label(slope, variable),
        )


def plot(report, path=None, *, relative: bool = True, slopes=(-0.5, -1.0)):
    """See `ConvergenceReport.plot`."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    figure = Figure(figsize=(11.0, 4.5), layout="constrained")
    sample_axes, time_axes = figure.subplots(1, 2)
    ylabel = "relative RMSE" if relative else "RMSE"
    sample_curves, time_curves = [], []
    for index, name in enumerate(report.estimators):
        records = report.for_estimator(name)
        samples = np.array([record.num_samples for record in records])
        seconds = np.array([record.seconds for record in records])
        errors = np.array([record.relative_rmse if relative else record.rmse for record in records])
        # Log axes cannot show zero or infinite errors.
        shown = (errors > 0) & np.isfinite(errors) & (samples > 0) & (seconds > 0)
        style = {"marker": _MARKERS[index % len(_MARKERS)], "markersize": 4, "label": name}
        sample_axes.plot(samples[shown], errors[shown], **style)
        order = np.argsort(seconds[shown], kind="stable")
        time_axes.plot(seconds[shown][order], errors[shown][order], **style)
        sample_curves.append((samples[shown], errors[shown]))
        time_curves.append((seconds[shown], errors[shown]))
    _slope_lines(sample_axes, sample_curves, slopes, "N")
    _slope_lines(
        time_axes, [(x[np.argsort(x)], y[np.argsort(x)]) for x, y in time_curves], slopes, "t"
    )
    for axes, xlabel in (
        (sample_axes, "samples (integrand evaluations)"),
        (time_axes, "wall time per run [s]"),
    ):
        axes.set_xscale("log")
        axes.set_yscale("log")
        # Spans under two decades get labelled minor ticks, which overlap; majors suffice.
        axes.xaxis.set_minor_formatter(NullFormatter())
        axes.yaxis.set_minor_formatter(NullFormatter())
        axes.set_xlabel(xlabel)
        axes.set_ylabel(ylabel)
        axes.grid(True, which="major", alpha=0.3)
        axes.legend(fontsize=8)
    sample_axes.set_title(f"{ylabel} vs samples")
    time_axes.set_title(f"{ylabel} vs wall time (median of {report.replicates} runs)")
    figure.suptitle(report.title or "Convergence")
    if path is not None:
        figure.savefig(os.fspath(path), dpi=120)
    return figure
