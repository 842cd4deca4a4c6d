"""The Genz-suite study behind `examples/genz_report.py` and `python -m jaxmc report genz`."""

from __future__ import annotations

import dataclasses
import math
import pathlib
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .. import distributions
from .. import points as point_sets
from .._testing import integrands
from ._convergence_report import ConvergenceReport
from ._study import convergence, integrate_estimator

# Which estimators a Genz study can run, in table order.
GENZ_METHODS = ("mc", "sobol", "lattice", "halton", "importance")
"""The estimators of the Genz study, by name (the default `methods`)."""
_LABELS = {
    "mc": "MC (iid)",
    "sobol": "RQMC Sobol'-Owen",
    "lattice": "RQMC lattice",
    "halton": "RQMC Halton",
    "importance": "IS + RQMC Sobol'",
}
# Families that are products of one-dimensional factors, for which a separable tabulated
# density (one `PiecewiseConstant1D` per coordinate) is a good importance density.
SEPARABLE_FAMILIES = ("product_peak", "gaussian", "continuous")
"""The Genz families whose integrands are products of 1-D factors, the only ones the
`"importance"` method (a product of per-axis importance densities) applies to."""
IMPORTANCE_BINS = 64


def _factor(family: str, c: float, w: float, t: np.ndarray) -> np.ndarray:
    """The one-dimensional factor of a separable Genz family at t (float64, host)."""
    if family == "product_peak":
        return c**2 / (1.0 + (c * (t - w)) ** 2)
    if family == "gaussian":
        return np.exp(-((c * (t - w)) ** 2))
    if family == "continuous":
        return np.exp(-c * np.abs(t - w))
    raise ValueError(f"{family} is not a product of one-dimensional factors")


def separable_importance_density(
    integrand: integrands.GenzIntegrand, bins: int = IMPORTANCE_BINS, dtype=None
) -> distributions.Product:
    """A product of per-coordinate histograms of a separable Genz integrand's factors.

    Coordinate i gets a `PiecewiseConstant1D` on [0, 1] whose bin heights are the mean of the
    factor g_i over each of `bins` equal bins (by 16-point Gauss-Legendre per bin), so the density
    is exactly proportional to g_i's bin averages and f/p varies only inside bins. Lebesgue
    measure on [0, 1]^d; `dimension` = d.
    """
    if integrand.family not in SEPARABLE_FAMILIES:
        raise ValueError(
            f"importance sampling by factors applies to {SEPARABLE_FAMILIES}, "
            f"not {integrand.family!r}"
        )
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    nodes, weights = np.polynomial.legendre.leggauss(16)
    edges = np.arange(bins) / bins
    t = edges[:, None] + (nodes[None, :] + 1.0) / (2.0 * bins)
    components = []
    for c, w in zip(np.asarray(integrand.c), np.asarray(integrand.w), strict=True):
        heights = (_factor(integrand.family, float(c), float(w), t) * weights).sum(axis=1) / 2.0
        components.append(distributions.PiecewiseConstant1D(jnp.asarray(heights, dtype)))
    return distributions.Product(components)


def genz_estimators(
    integrand: integrands.GenzIntegrand,
    methods: Sequence[str] = GENZ_METHODS,
    *,
    num_replicates: int = 8,
    x64: bool = True,
) -> dict:
    """Named `jaxmc.report` estimators for one Genz integrand (those of `methods` that apply).

    "mc" is `jaxmc.integrate` with iid points; "sobol", "lattice", "halton" are randomised QMC
    with `num_replicates` randomisations inside each run (its error bar comes from them);
    "importance" is importance sampling from `separable_importance_density` driven by Owen-
    scrambled Sobol' points, only for `SEPARABLE_FAMILIES`. With `x64` each call runs under
    `jax.enable_x64(True)` in float64 (so error floors are not float32's).
    """
    unknown = [m for m in methods if m not in GENZ_METHODS]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; choose from {GENZ_METHODS}")
    d = integrand.dimension
    f = lambda x: integrand(x)  # noqa: E731
    chosen = {}
    with jax.enable_x64(x64):
        for method in methods:
            if method == "mc":
                inner = integrate_estimator(f, dimension=d)
            elif method == "importance":
                if integrand.family not in SEPARABLE_FAMILIES:
                    continue
                inner = integrate_estimator(
                    f,
                    distribution=separable_importance_density(integrand),
                    points=point_sets.sobol,
                    num_replicates=num_replicates,
                )
            else:
                inner = integrate_estimator(
                    f,
                    dimension=d,
                    points=getattr(point_sets, method),
                    num_replicates=num_replicates,
                )
            chosen[_LABELS[method]] = _in_precision(inner, x64)
    return chosen


def _in_precision(estimator, x64: bool):
    def run(key, budget):
        with jax.enable_x64(x64):
            return estimator(key, budget)

    return run


@dataclasses.dataclass(frozen=True)
class GenzStudy:
    """Convergence reports of one Genz suite: `reports[name]` per integrand (family[#instance])."""

    dimension: int
    reports: dict[str, ConvergenceReport]

    def summary(self, targets: Sequence[float] = (1e-3, 1e-5)) -> list[dict]:
        """Per integrand and estimator: fitted slope of RMSE vs samples, the relative RMSE at the
        largest budget, wall time to each relative-RMSE target (None: not reached) and the
        coverage of the reported 95% intervals at the largest budget."""
        rows = []
        for name, study in self.reports.items():
            times = {target: study.time_to_error(target) for target in targets}
            for estimator in study.estimators:
                records = study.for_estimator(estimator)
                if not records:
                    continue
                last = records[-1]
                rows.append(
                    {
                        "integrand": name,
                        "estimator": estimator,
                        "slope": fitted_slope(records),
                        "samples": last.num_samples,
                        "relative_rmse": last.relative_rmse,
                        "coverage": last.coverage,
                        **{f"seconds_to_{t:.0e}": times[t][estimator] for t in targets},
                    }
                )
        return rows

    def table(self, targets: Sequence[float] = (1e-3, 1e-5)) -> str:
        """The summary as a Markdown table."""
        header = ["integrand", "estimator", "slope", "samples", "rel. RMSE", "95% coverage"]
        header += [f"time to {t:.0e}" for t in targets]
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for row in self.summary(targets):
            cells = [
                row["integrand"],
                row["estimator"],
                "—" if row["slope"] is None else f"{row['slope']:.2f}",
                f"{row['samples']:.3g}",
                f"{row['relative_rmse']:.2e}",
                "—" if row["coverage"] is None else f"{row['coverage']:.2f}",
            ]
            cells += [_seconds(row[f"seconds_to_{t:.0e}"]) for t in targets]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def plot(self, path=None, *, relative: bool = True):
        """One panel per integrand: relative RMSE against wall time, every estimator."""
        from matplotlib.figure import Figure

        names = list(self.reports)
        columns = min(3, len(names))
        rows = math.ceil(len(names) / columns)
        figure = Figure(figsize=(4.2 * columns, 3.4 * rows), layout="constrained")
        axes = np.atleast_1d(figure.subplots(rows, columns, squeeze=False)).ravel()
        everyone = list(
            dict.fromkeys(e for study in self.reports.values() for e in study.estimators)
        )
        colours = {e: f"C{i % 10}" for i, e in enumerate(everyone)}
        for ax, name in zip(axes, names, strict=False):
            study = self.reports[name]
            for estimator in study.estimators:
                records = study.for_estimator(estimator)
                if records:
                    errors = [r.relative_rmse if relative else r.rmse for r in records]
                    ax.loglog(
                        [r.seconds for r in records],
                        np.maximum(errors, 1e-17),
                        marker="o",
                        markersize=3,
                        color=colours[estimator],
                        label=estimator,
                    )
            ax.set_title(name)
            ax.set_xlabel("wall time per run [s]")
            ax.set_ylabel("relative RMSE" if relative else "RMSE")
            ax.grid(True, which="major", alpha=0.3)
        for ax in axes[len(names) :]:
            ax.set_visible(False)
        # One legend for the figure, with every estimator (some panels lack some, e.g. IS).
        labelled = {}
        for ax in axes[: len(names)]:
            for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
                labelled.setdefault(label, handle)
        figure.legend(
            list(labelled.values()), list(labelled), loc="outside lower center", ncols=5, fontsize=8
        )
        figure.suptitle(f"Genz suite, d = {self.dimension}: error against run time")
        if path is not None:
            figure.savefig(path, dpi=120)
        return figure

    def save(self, directory) -> list[pathlib.Path]:
        """Writes summary.md, one JSON/CSV/PNG per integrand and overview.png; returns paths."""
        directory = pathlib.Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        written = []
        summary = directory / "summary.md"
        summary.write_text(
            f"# Genz suite, d = {self.dimension}\n\n{self.table()}\n\n"
            + "\n\n".join(
                f"## {name}\n\n{study.table('markdown')}" for name, study in self.reports.items()
            )
            + "\n"
        )
        written.append(summary)
        for name, study in self.reports.items():
            stem = name.replace("#", "_")
            for suffix, writer in (
                (".json", study.to_json),
                (".csv", study.to_csv),
                (".png", study.plot),
            ):
                path = directory / f"{stem}{suffix}"
                writer(path)
                written.append(path)
        overview = directory / "overview.png"
        self.plot(overview)
        written.append(overview)
        return written


def fitted_slope(records) -> float | None:
    """Least-squares slope of log RMSE against log samples (None with fewer than 2 points)."""
    usable = [(r.num_samples, r.rmse) for r in records if r.rmse > 0 and r.num_samples > 0]
    if len(usable) < 2:
        return None
    x = np.log([n for n, _ in usable])
    y = np.log([e for _, e in usable])
    return float(np.polyfit(x, y, 1)[0])


def _seconds(value) -> str:
    if value is None:
        return "—"
    return f"{value * 1e3:.3g} ms" if value < 1 else f"{value:.3g} s"


def genz_study(
    dimension: int = 5,
    *,
    key,
    families: Sequence[str] = integrands.GENZ_FAMILIES,
    methods: Sequence[str] = GENZ_METHODS,
    num_instances: int = 1,
    budgets: Sequence[int] = (2**10, 2**13, 2**16, 2**19),
    replicates: int = 8,
    num_replicates: int = 8,
    max_seconds: float | None = 2.0,
    difficulty: Mapping[str, float] | None = None,
    x64: bool = True,
    progress: bool = True,
) -> GenzStudy:
    """Error against samples and run time for jaxmc's estimators on the Genz suite.

    Draws `num_instances` integrands per family by Cuba's protocol (`genz_suite`), and runs
    `convergence` for each with the estimators of `genz_estimators` over `budgets` (integrand
    evaluations per run), `replicates` independent runs per budget, stopping an estimator once
    one run takes more than `max_seconds`. Integrals are over [0, 1)^d, Lebesgue measure.

    Returns:
        A `GenzStudy` (`summary`, `table`, `plot`, `save`).
    """
    suite_key, run_key = jax.random.split(key)
    suite = integrands.genz_suite(
        dimension,
        key=suite_key,
        num_instances=num_instances,
        families=families,
        difficulty=difficulty,
    )
    reports = {}
    for index, integrand in enumerate(suite):
        name = integrand.family
        if num_instances > 1:
            name += f"#{index % num_instances}"
        reports[name] = convergence(
            genz_estimators(integrand, methods, num_replicates=num_replicates, x64=x64),
            integrand.integral,
            budgets,
            key=jax.random.fold_in(run_key, index),
            replicates=replicates,
            max_seconds=max_seconds,
            progress=progress,
            title=f"{name}, d = {dimension}",
            metadata={
                "family": integrand.family,
                "dimension": dimension,
                "c": np.asarray(integrand.c).tolist(),
                "w": np.asarray(integrand.w).tolist(),
            },
        )
    return GenzStudy(dimension, reports)
