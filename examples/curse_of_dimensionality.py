"""The curse of dimensionality: tensor-product quadrature against Monte Carlo for s = 1..10.

    python examples/curse_of_dimensionality.py [--out docs/figures] [--fast]

The lecture's claim: a product rule with n nodes per axis uses N = n**s points and, built from
the rectangle rule, converges like O(N**(-1/s)), while Monte Carlo converges like O(N**(-1/2))
in any dimension: "in 1-D quadrature is more accurate than MC, in 2-D comparable, from 3-D on MC
is almost always better". For each dimension s this script measures the relative error, against
the number of integrand evaluations N and against wall time, of

    * the left-endpoint rectangle rule (order r = 1, error O(N**(-1/s))), the lecture's rule;
    * the midpoint rule (r = 2, O(N**(-2/s))) and Gauss–Legendre (spectral in n) products,
      to show how the crossover moves with the order of the rule;
    * plain Monte Carlo (`jaxmc.integrate`, iid points) and randomised QMC (Owen-scrambled Sobol'
      points, 8 independent scrambles per estimate), whose RMSE comes from 16 independent runs.

Integrand: f(u) = prod_i g(u_i) / Z with g(x) = exp(-a^2 (x - c)^2), a = 4, c = 0.35 (Genz's
"Gaussian" test family), normalised so the exact integral over [0, 1)^s is 1. It is analytic, so
every rule shows its textbook order, and deliberately NOT periodic: g(0) != g(1) and
g'(0) != g'(1). By Euler–Maclaurin the rectangle rule's leading error is h (g(1) - g(0)) / 2
and the midpoint rule's h^2 (g'(1) - g'(0)) / 24; on a periodic integrand (e.g. 1 + cos(2 pi x))
both terms vanish and the equispaced rules converge spectrally, and on sin(pi x) (g(0) = g(1) = 0)
the rectangle rule becomes the trapezoid rule, O(h^2): either would fake the comparison. With
the peak off-centre neither term vanishes. The same formulas give the leading-order prediction
printed next to the measurement: relative error ~ s |delta| N**(-1/s) for the rectangle
product (delta = (g(1) - g(0)) / (2 Z)), and the exact MC RMSE sqrt(((1 + sigma^2)**s - 1) / N)
with sigma^2 = Z_2 / Z^2 - 1 the relative variance of one factor.

Timings are medians over the runs of one jitted program per budget (compilation excluded, see
`jaxmc.report`), all in float64 so that the small quadrature errors are not float32 rounding.
Deterministic rules give the same value every run, so they are timed with 2 runs (the least
`report.convergence` accepts) and their "RMSE" is the absolute error. Prints the tables and
writes them (Markdown) and three figures to --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
import time
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402

import jaxmc  # noqa: E402
from jaxmc import points, quadrature, report  # noqa: E402

WIDTH = 4.0  # a: the peak's inverse width
CENTRE = 0.35  # c: off-centre, so g(0) != g(1) and g'(0) != g'(1)
RANDOM = ("Monte Carlo (iid)", "RQMC (Sobol' + Owen)")
RULES = {
    "rectangle": quadrature.rectangle_rule,
    "midpoint": quadrature.midpoint_rule,
    "Gauss–Legendre": quadrature.gauss_legendre_rule,
}
METHODS = ("rectangle", "midpoint", "Gauss–Legendre", *RANDOM)
STYLES = {
    "rectangle": ("tab:red", "s"),
    "midpoint": ("tab:orange", "D"),
    "Gauss–Legendre": ("tab:purple", "^"),
    RANDOM[0]: ("tab:blue", "o"),
    RANDOM[1]: ("tab:green", "v"),
}
RQMC_SCRAMBLES = 8  # independent Owen scrambles inside one RQMC estimate (its error bar)
FIT_FLOOR = 1e-12  # errors below this are float64 rounding, left out of the slope fits
MAX_GAUSS_LEGENDRE_NODES = 16  # per axis: beyond this the 1-D error is already rounding


@dataclasses.dataclass(frozen=True)
class Settings:
    dimensions: tuple[int, ...]
    random_budgets: tuple[int, ...]  # N for MC and RQMC (powers of two)
    max_points: int  # largest N of a product rule
    num_rule_budgets: int  # at most this many n per rule and dimension
    replicates: int  # independent MC / RQMC runs per budget
    equal_time: float  # seconds at which the methods are compared
    equal_samples: int  # N at which the methods are compared in the summary figure


FULL = Settings(
    dimensions=tuple(range(1, 11)),
    random_budgets=tuple(2**m for m in range(6, 19, 4)),
    max_points=2**20,
    num_rule_budgets=5,
    replicates=16,
    equal_time=1e-3,
    equal_samples=2**14,
)
FAST = Settings(
    dimensions=(1, 5),
    random_budgets=tuple(2**m for m in range(5, 15, 3)),
    max_points=2**15,
    num_rule_budgets=3,
    replicates=16,
    equal_time=1e-4,
    equal_samples=2**10,
)


# ------------------------------------------------------------------------------- integrand


def factor_integrals() -> dict[str, float]:
    """Z = int g, Z_2 = int g^2 over [0, 1] and the leading error constants (float64)."""
    a, c = WIDTH, CENTRE
    z = math.sqrt(math.pi) / (2 * a) * (math.erf(a * (1 - c)) + math.erf(a * c))
    b = math.sqrt(2.0) * a
    z2 = math.sqrt(math.pi) / (2 * b) * (math.erf(b * (1 - c)) + math.erf(b * c))

    def g(x):
        return math.exp(-((a * (x - c)) ** 2))

    def dg(x):
        return -2 * a * a * (x - c) * g(x)

    return {
        "integral": z,
        "relative_variance": z2 / z**2 - 1.0,
        "rectangle_constant": (g(1.0) - g(0.0)) / (2 * z),
        "midpoint_constant": (dg(1.0) - dg(0.0)) / (24 * z),
    }


def make_integrand(dimension: int) -> Callable:
    """f(u) = prod_i g(u_i) / Z on [0, 1)^dimension (Lebesgue measure), integral exactly 1.

    Maps a point of shape `(dimension,)` to a scalar.
    """
    del dimension  # the product runs over whatever length u has
    normaliser = factor_integrals()["integral"]

    def integrand(u):
        return jnp.prod(jnp.exp(-((WIDTH * (u - CENTRE)) ** 2)) / normaliser)

    return integrand


def predictions(dimension: int) -> dict[str, float | None]:
    """Leading-order constants: rectangle error ~ C_r N^(-1/s), MC RMSE = C_mc N^(-1/2)."""
    constants = factor_integrals()
    rectangle = dimension * abs(constants["rectangle_constant"])
    monte_carlo = math.sqrt((1.0 + constants["relative_variance"]) ** dimension - 1.0)
    exponent = 0.5 - 1.0 / dimension
    crossover = None if exponent == 0 else (monte_carlo / rectangle) ** (1.0 / exponent)
    return {
        "rectangle_constant": rectangle,
        "monte_carlo_constant": monte_carlo,
        "crossover_samples": crossover,
    }


def monte_carlo_rmse(dimension: int, num_samples: int) -> float:
    """Exact RMSE (= standard deviation) of the plain MC mean of `num_samples` iid points."""
    variance = (1.0 + factor_integrals()["relative_variance"]) ** dimension - 1.0
    return math.sqrt(variance / num_samples)


# ------------------------------------------------------------------------------ estimators


def rule_estimator(integrand: Callable, rule, dimension: int) -> Callable:
    """An estimator `(key, budget) -> mean` for the product of `rule` with N = budget = n**s.

    Deterministic: the key is ignored. One jitted program per budget, as in
    `report.integrate_estimator`.
    """
    programs: dict[int, Callable] = {}

    def estimator(key, budget):
        del key
        program = programs.get(budget)
        if program is None:
            per_axis = quadrature.points_per_axis_for_budget(budget, dimension)
            if per_axis**dimension != budget:
                raise ValueError(f"budget {budget} is not an exact power n**{dimension}")
            program = programs[budget] = jax.jit(
                lambda: quadrature.integrate_tensor(integrand, rule, per_axis, dimension)
            )
        return program()

    return estimator


def rule_budgets(name: str, dimension: int, settings: Settings) -> list[int]:
    """N = n**s for up to `num_rule_budgets` per-axis counts n >= 2, spread geometrically."""
    largest = quadrature.points_per_axis_for_budget(settings.max_points, dimension)
    count = settings.num_rule_budgets
    if name == "Gauss–Legendre":
        # Spectral: a few sizes reach the rounding floor; more would only add compile time.
        largest, count = min(largest, MAX_GAUSS_LEGENDRE_NODES), max(count - 1, 2)
    counts = np.unique(np.round(np.geomspace(2, largest, count)).astype(int))
    return [int(n) ** dimension for n in counts]


# -------------------------------------------------------------------------------- analysis


def curve(study: report.ConvergenceReport, name: str):
    records = study.for_estimator(name)
    return (
        np.array([r.num_samples for r in records]),
        np.array([r.seconds for r in records]),
        np.array([r.relative_rmse for r in records]),
    )


def fitted_line(x, errors) -> tuple[float, float] | None:
    """Least-squares (slope, intercept) of log(error) against log(x), above the rounding floor."""
    keep = errors > FIT_FLOOR
    if keep.sum() < 2 or len(np.unique(x[keep])) < 2:
        return None
    slope, intercept = np.polyfit(np.log(x[keep]), np.log(errors[keep]), 1)
    return float(slope), float(intercept)


def crossing(x_rule, e_rule, x_mc, e_mc) -> dict:
    """Where MC's error curve crosses the rule's, by log-log interpolation on their common range.

    Returns `{"range": (lo, hi), "mc_below_at_end": bool, "at": x or None}` where `at` is the
    last x at which the sign of log(e_mc / e_rule) changes (None: the same sign throughout).
    """
    lo, hi = max(x_rule.min(), x_mc.min()), min(x_rule.max(), x_mc.max())
    if not lo < hi:
        return {"range": None, "mc_below_at_end": None, "at": None}
    order_rule, order_mc = np.argsort(x_rule), np.argsort(x_mc)
    grid = np.log(np.unique(np.concatenate([x_rule, x_mc, [lo, hi]])))
    grid = grid[(grid >= math.log(lo)) & (grid <= math.log(hi))]

    def log_error(x, e, order):
        return np.interp(grid, np.log(x[order]), np.log(np.maximum(e[order], 1e-300)))

    difference = log_error(x_mc, e_mc, order_mc) - log_error(x_rule, e_rule, order_rule)
    at = None
    for index in range(len(grid) - 1):
        d0, d1 = difference[index], difference[index + 1]
        if d0 == 0 or (d0 < 0) != (d1 < 0):
            fraction = d0 / (d0 - d1) if d0 != d1 else 0.0
            at = float(np.exp(grid[index] + fraction * (grid[index + 1] - grid[index])))
    return {"range": (float(lo), float(hi)), "mc_below_at_end": bool(difference[-1] < 0), "at": at}


def describe_crossing(result: dict, unit: str) -> str:
    if result["range"] is None:
        return "no overlap"
    lo, hi = result["range"]
    winner = "MC" if result["mc_below_at_end"] else "rect"
    if result["at"] is None:
        return f"{winner} better on all of [{lo:.3g}, {hi:.3g}] {unit}"
    return f"{winner} better above {result['at']:.3g} {unit}"


def analyse(dimension: int, random_study, rule_study, settings: Settings) -> dict:
    curves = {name: curve(random_study, name) for name in RANDOM}
    curves.update({name: curve(rule_study, name) for name in RULES})
    slopes = {}
    for name, (samples, _, errors) in curves.items():
        line = fitted_line(samples, errors)
        slopes[name] = None if line is None else line[0]
    rect, mc = curves["rectangle"], curves[RANDOM[0]]
    by_samples = crossing(rect[0], rect[2], mc[0], mc[2])
    by_time = crossing(rect[1], rect[2], mc[1], mc[2])
    rect_line, mc_line = fitted_line(rect[0], rect[2]), fitted_line(mc[0], mc[2])
    fitted_crossover = None
    if rect_line and mc_line and abs(rect_line[0] - mc_line[0]) > 0.05:
        fitted_crossover = math.exp((rect_line[1] - mc_line[1]) / (mc_line[0] - rect_line[0]))
    at_time = {**random_study.error_at_time(settings.equal_time)}
    at_time.update(rule_study.error_at_time(settings.equal_time))
    # A curve that ends below the comparison point (a rule already at rounding level with less
    # time or fewer points) is credited with its last, smallest error: an upper bound ("≤").
    finished_early = {"time": [], "samples": []}
    for name, (samples, seconds, errors) in curves.items():
        last = int(np.argmax(samples))
        if at_time[name] is None and settings.equal_time > seconds.max():
            at_time[name] = float(errors[last])
            finished_early["time"].append(name)
    at_samples = {}
    for name, (samples, _, errors) in curves.items():
        log_n = math.log(settings.equal_samples)
        order = np.argsort(samples)
        if log_n > np.log(samples.max()):
            at_samples[name] = float(errors[order[-1]])
            finished_early["samples"].append(name)
        elif log_n < np.log(samples.min()):
            at_samples[name] = None
        else:
            log_errors = np.log(errors[order])
            at_samples[name] = float(np.exp(np.interp(log_n, np.log(samples[order]), log_errors)))
    present = {name: value for name, value in at_time.items() if value is not None}
    return {
        "dimension": dimension,
        "curves": {
            name: {"samples": c[0].tolist(), "seconds": c[1].tolist(), "error": c[2].tolist()}
            for name, c in curves.items()
        },
        "slopes": slopes,
        "crossover_samples": by_samples,
        "crossover_seconds": by_time,
        "fitted_crossover_samples": fitted_crossover,
        "predicted": predictions(dimension),
        "error_at_time": at_time,
        "error_at_samples": at_samples,
        "finished_early": finished_early,
        "best_at_time": min(present, key=present.get) if present else None,
    }


# ----------------------------------------------------------------------------------- output


def _number(value, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}g}"


SHORT = {
    "rectangle": "rect",
    "midpoint": "mid",
    "Gauss–Legendre": "GL",
    RANDOM[0]: "MC",
    RANDOM[1]: "RQMC",
}


def tables(rows: Sequence[dict], settings: Settings) -> str:
    """Two Markdown tables: slopes and crossovers; errors at equal time and equal N."""
    lines = [
        "Fitted log-log slopes of relative error against N (theory: rect -1/s, mid -2/s, "
        "MC -1/2), and where MC's curve crosses the rectangle rule's (measured by log-log "
        "interpolation, from the two fitted lines, and predicted from the leading error terms).",
        "",
        "| s | rect | mid | GL | MC | RQMC | crossover in N (measured) | fitted lines | "
        "predicted | crossover in time (measured) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        slopes = " | ".join(_number(row["slopes"][name], 2) for name in METHODS)
        predicted = row["predicted"]["crossover_samples"]
        if predicted is None:
            ratio = (
                row["predicted"]["rectangle_constant"] / row["predicted"]["monte_carlo_constant"]
            )
            predicted_text = f"parallel (rect/MC = {ratio:.2g})"
        else:
            side = "rect" if row["dimension"] == 1 else "MC"
            predicted_text = f"{side} better above {predicted:.3g}"
        fitted = row["fitted_crossover_samples"]
        lines.append(
            f"| {row['dimension']} | {slopes} | "
            f"{describe_crossing(row['crossover_samples'], 'N')} | "
            f"{'parallel' if fitted is None else f'{fitted:.3g}'} | {predicted_text} | "
            f"{describe_crossing(row['crossover_seconds'], 's')} |"
        )
    milliseconds = settings.equal_time * 1e3
    lines += [
        "",
        f"Relative error at equal run time t = {milliseconds:g} ms (log-log interpolation; "
        "— = outside the measured times; ≤ = the method's largest run took less time, or fewer "
        "points, and reached this error) and at equal N = "
        f"{settings.equal_samples}, and the best method at equal time.",
        "",
        "| s | "
        + " | ".join(f"{SHORT[name]} @ {milliseconds:g} ms" for name in METHODS)
        + " | best @ t | "
        + " | ".join(f"{SHORT[name]} @ N" for name in METHODS)
        + " |",
        "|---" * (2 * len(METHODS) + 2) + "|",
    ]
    for row in rows:
        at_time = " | ".join(
            ("≤" if name in row["finished_early"]["time"] else "")
            + _number(row["error_at_time"][name], 2)
            for name in METHODS
        )
        at_samples = " | ".join(
            ("≤" if name in row["finished_early"]["samples"] else "")
            + _number(row["error_at_samples"][name], 2)
            for name in METHODS
        )
        best = SHORT.get(row["best_at_time"], "—")
        lines.append(f"| {row['dimension']} | {at_time} | {best} | {at_samples} |")
    return "\n".join(lines) + "\n"


def _grid(count: int):
    columns = min(count, 5)
    rows = -(-count // columns)
    figure = Figure(figsize=(3.1 * columns, 2.8 * rows + 0.9), layout="constrained")
    axes = figure.subplots(rows, columns, squeeze=False)
    for axis in axes.flat[count:]:
        axis.set_visible(False)
    return figure, axes


def plot_grid(rows: Sequence[dict], path: pathlib.Path, *, against: str) -> None:
    """One panel per dimension: relative error against N (`against="samples"`) or seconds."""
    figure, axes = _grid(len(rows))
    for axis, row in zip(axes.flat, rows):
        dimension = row["dimension"]
        for name in METHODS:
            data = row["curves"][name]
            # In budget order, so a line on the time axis still runs from small N to large.
            order = np.argsort(data["samples"])
            x, error = np.array(data[against])[order], np.array(data["error"])[order]
            color, marker = STYLES[name]
            axis.loglog(
                x, error, marker=marker, color=color, markersize=3.5, linewidth=1.2, label=name
            )
        if against == "samples":
            smallest = min(min(row["curves"][name]["samples"]) for name in METHODS)
            largest = max(max(row["curves"][name]["samples"]) for name in METHODS)
            n = np.geomspace(smallest, largest, 2)
            anchor = row["predicted"]
            axis.loglog(
                n, anchor["monte_carlo_constant"] * n**-0.5, "--", color="tab:blue",
                linewidth=0.8, label="MC theory √(V/N)",
            )  # fmt: skip
            axis.loglog(
                n, anchor["rectangle_constant"] * n ** (-1.0 / dimension), "--",
                color="tab:red", linewidth=0.8, label="rect leading term ∝ N^(-1/s)",
            )  # fmt: skip
        axis.set_title(f"s = {dimension}", fontsize=10)
        axis.grid(True, which="major", alpha=0.3)
    xlabel = "integrand evaluations N" if against == "samples" else "run time per estimate [s]"
    for axis in axes[-1]:
        axis.set_xlabel(xlabel, fontsize=8)
    for axis in axes[:, 0]:
        axis.set_ylabel("relative error (RMSE)", fontsize=8)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8)
    what = "samples" if against == "samples" else "wall time (median of runs, compile excluded)"
    figure.suptitle(
        f"Tensor-product quadrature vs Monte Carlo: relative error against {what}, "
        f"f = ∏ exp(-{WIDTH:g}²(u_i - {CENTRE:g})²)/Z on [0,1)^s",
        fontsize=10,
    )
    figure.savefig(path, dpi=110)


def plot_summary(rows: Sequence[dict], path: pathlib.Path, settings: Settings) -> None:
    """Relative error at equal N and at equal time, against the dimension."""
    figure = Figure(figsize=(11, 4.2), layout="constrained")
    by_samples, by_time = figure.subplots(1, 2, sharey=True)
    dimensions = [row["dimension"] for row in rows]
    for axis, field in ((by_samples, "error_at_samples"), (by_time, "error_at_time")):
        for name in METHODS:
            values = [row[field][name] for row in rows]
            x = [s for s, v in zip(dimensions, values) if v is not None]
            y = [v for v in values if v is not None]
            color, marker = STYLES[name]
            axis.semilogy(x, y, marker=marker, color=color, label=name)
        axis.set_xlabel("dimension s")
        axis.set_xticks(dimensions)
        axis.grid(True, which="major", alpha=0.3)
    by_samples.set_ylabel("relative error (RMSE)")
    by_samples.set_title(f"at equal cost N = {settings.equal_samples} evaluations", fontsize=10)
    by_time.set_title(
        f"at equal run time {settings.equal_time * 1e3:g} ms (compile excluded)", fontsize=10
    )
    figure.supxlabel(
        "A rule whose largest run used fewer points (or less time) is shown at its final error.",
        fontsize=8,
    )
    by_samples.legend(fontsize=8)
    figure.suptitle("The curse of dimensionality: error of each method against the dimension")
    figure.savefig(path, dpi=110)


# ------------------------------------------------------------------------------------- main


def run(settings: Settings, out: pathlib.Path, *, seed: int = 2026, progress: bool = True):
    """Measure every dimension in `settings`; write tables and figures under `out`."""
    out.mkdir(parents=True, exist_ok=True)
    key = jax.random.key(seed)
    rows = []
    with jax.enable_x64(True):
        for dimension in settings.dimensions:
            integrand = make_integrand(dimension)
            random_estimators = {
                RANDOM[0]: report.integrate_estimator(integrand, dimension=dimension),
                RANDOM[1]: report.integrate_estimator(
                    integrand,
                    dimension=dimension,
                    points=points.sobol,
                    num_replicates=RQMC_SCRAMBLES,
                ),
            }
            title = f"s = {dimension}"
            random_study = report.convergence(
                random_estimators,
                1.0,
                list(settings.random_budgets),
                key=jax.random.fold_in(key, dimension),
                replicates=settings.replicates,
                progress=progress,
                title=f"{title}: Monte Carlo and RQMC",
                metadata={"dimension": dimension},
            )
            rule_study = report.convergence(
                {name: rule_estimator(integrand, rule, dimension) for name, rule in RULES.items()},
                1.0,
                {name: rule_budgets(name, dimension, settings) for name in RULES},
                key=jax.random.fold_in(key, 1000 + dimension),
                replicates=2,  # the contract's minimum: each run is only a timing sample
                progress=progress,
                title=f"{title}: tensor-product rules (deterministic)",
                metadata={"dimension": dimension},
            )
            rows.append(analyse(dimension, random_study, rule_study, settings))
            raw_markdown = [random_study.table("markdown"), rule_study.table("markdown")]
            rows[-1]["raw_markdown"] = raw_markdown
    text = tables(rows, settings)
    table_path = out / "curse_of_dimensionality_table.md"
    details = "\n".join(
        f"### s = {row['dimension']}\n\n" + "\n\n".join(row["raw_markdown"]) + "\n" for row in rows
    )
    table_path.write_text(text + "\n## Raw records\n\n" + details)
    figures = {
        "samples": out / "curse_of_dimensionality.png",
        "seconds": out / "curse_of_dimensionality_time.png",
        "summary": out / "curse_of_dimensionality_summary.png",
    }
    plot_grid(rows, figures["samples"], against="samples")
    plot_grid(rows, figures["seconds"], against="seconds")
    plot_summary(rows, figures["summary"], settings)
    return {"rows": rows, "tables": text, "table_path": table_path, "figures": figures}


def main(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="docs/figures", help="folder for figures and tables")
    parser.add_argument("--fast", action="store_true", help="tiny budgets (CI smoke run, < 20 s)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    args = parser.parse_args(argv)
    settings = FAST if args.fast else FULL
    start = time.perf_counter()
    results = run(settings, pathlib.Path(args.out), progress=not args.no_progress)
    print(results["tables"])
    for path in (results["table_path"], *results["figures"].values()):
        print(f"saved {path}")
    print(f"total {time.perf_counter() - start:.1f} s (compilation included)")
    return results


if __name__ == "__main__":
    # A second run loads the compiled programs from disk (JAXMC_COMPILATION_CACHE=0: off).
    jaxmc.enable_compilation_cache()
    main()
