"""Time to a given error on the Genz suite: jaxmc against SciPy, vegas, qmcpy, numpy and by hand.

For every case (family, dimension, random instance by Cuba's difficulty protocol) each method's
error–time curve is measured with `jaxmc.report.convergence` (the same harness, timer and
statistics for every method, one process, one run): budgets grow by factors of 2 (4 for the
methods that compile or adapt anew per budget) until one run would exceed `--max-seconds`, each
budget is run `--replicates` times (jaxmc and hand; `--coarse-replicates` for the peers that are
orders of magnitude away) with independent randomisations after one warm-up call (compile time
kept apart), and the error is the RMSE against the exact integral relative to |I|. From each
curve: the wall time to relative RMSE 1e-4 and 1e-6 (log-log interpolation; "—" = not reached
within the time cap) and the error reached in 1 s.

Methods (each a function of a key and a budget):
- `jaxmc sobol f32` / `jaxmc sobol f64`: one Owen-scrambled Sobol' set per run (no error bar),
  `jax.jit`, in float32 and in float64 (x64); above 2^16 points streamed in chunks with `start=`
  (bounded memory, one compiled program for every larger budget);
- `jaxmc rqmc2 f64`: `jaxmc.integrate` with 2 Sobol'–Owen replicates (an estimate with an error
  bar from them), float64;
- `jaxmc best`: per case and target the fastest of these three (an oracle choice among jaxmc's
  own estimators, as "best of its estimators");
- `hand`: `scipy.stats.qmc.Sobol(d, scramble=True).random(n)` evaluated with vectorised numpy
  (what a user writes by hand);
- `qmc_quad`: `scipy.integrate.qmc_quad` (8 scrambled Sobol' estimates, its default);
- `qmcpy`: `qmcpy.CubQMCSobolG` (adaptive; its budget is the requested relative tolerance);
- `vegas`: `vegas.Integrator`, batch integrand, 10 adaptation iterations then 10 more whose
  estimate is kept (both counted in the time and the evaluations);
- `numpy mc`: plain Monte Carlo with `numpy.random.default_rng`.

    pip install -e ".[bench]"
    python benchmarks/bench_genz.py                    # d = 5, 10, 20; the issue's 10 s cap
    python benchmarks/bench_genz.py --max-seconds 2 --replicates 8 --coarse-replicates 3

The second line is the run reported in docs/benchmarks.md (about 50 minutes on 2 cores; the
10 s cap costs about five times as long). jaxmc's import puts
`--xla_cpu_experimental_ynn_fusion_type=` in XLA_FLAGS unless `--xla-default` is given (see below).

Writes `table.md`, `results.json` (every record of every curve) and `genz_time_to_error.png`
to `--out` and prints the table, the geometric means and the ratios.
"""

from __future__ import annotations

import os
import sys

# Importing jaxmc disables XLA:CPU's "YNN" library fusions (jaxmc/_xla.py: they miscompile some
# batched programs on current jaxlib); for these integrand-plus-reduction programs that is also
# 1.4-1.7x faster on this 2-core machine (measured in one session, alternating processes).
# `--xla-default` keeps XLA's default, for comparison; it must be decided before jaxmc is
# imported. Peers (numpy, SciPy, vegas, qmcpy) are unaffected.
TUNED_XLA_FLAG = "--xla_cpu_experimental_ynn_fusion_type="
if "--xla-default" in sys.argv:
    os.environ["JAXMC_KEEP_XLA_FLAGS"] = "1"

import argparse
import functools
import json
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxmc import points, report
from jaxmc.testing import integrands

TARGETS = (1e-4, 1e-6)
AT_SECONDS = 1.0
CHUNK = 2**16  # points per chunk in the streamed single-set estimator (stays in cache)


# ---------------------------------------------------------------------------------------------
# The integrands in numpy, for the peers (the same formulas as jaxmc.testing.integrands).


def numpy_genz(family: str, c: np.ndarray, w: np.ndarray):
    """f(x) for x of shape (n, d), float64 numpy, vectorised over points."""
    d = c.shape[0]
    if family == "oscillatory":
        return lambda x: np.cos(2.0 * math.pi * w[0] + x @ c)
    if family == "product_peak":
        return lambda x: np.prod(c**2 / (1.0 + (c * (x - w)) ** 2), axis=1)
    if family == "corner_peak":
        return lambda x: np.exp(-(d + 1.0) * np.log1p(x @ c))
    if family == "gaussian":
        return lambda x: np.exp(-np.sum((c * (x - w)) ** 2, axis=1))
    if family == "continuous":
        return lambda x: np.exp(-np.sum(c * np.abs(x - w), axis=1))
    if family == "discontinuous":
        return lambda x: np.where((x[:, 0] <= w[0]) & (x[:, 1] <= w[1]), np.exp(x @ c), 0.0)
    raise ValueError(family)


# ---------------------------------------------------------------------------------------------
# jaxmc methods.


def jaxmc_single_set(integrand, dimension: int, *, x64: bool):
    """One Owen-scrambled Sobol' set per call; above `CHUNK` points streamed in chunks.

    Budgets up to `CHUNK` compile one program each; every larger budget (a multiple of `CHUNK`)
    shares one program whose chunk count is a traced argument, so a sweep does not pay a
    compilation per budget for its expensive end.
    """
    dtype = jnp.float64 if x64 else jnp.float32

    @functools.cache
    def small(num_points: int):
        return jax.jit(
            lambda key: jnp.mean(
                jax.vmap(integrand)(points.sobol(key, num_points, dimension, dtype=dtype))
            )
        )

    @jax.jit
    def streamed(key, num_chunks):
        def body(index, carry):
            # Kahan-compensated running sum of per-chunk sums, so float32 keeps its digits.
            total, compensation = carry
            start = index.astype(jnp.uint32) * jnp.uint32(CHUNK)
            u = points.sobol(key, CHUNK, dimension, start=start, dtype=dtype)
            value = jnp.sum(jax.vmap(integrand)(u)) - compensation
            new_total = total + value
            return new_total, (new_total - total) - value

        zero = jnp.zeros((), dtype)
        total, _ = jax.lax.fori_loop(0, num_chunks, body, (zero, zero))
        return total / (num_chunks.astype(dtype) * CHUNK)

    def estimator(key, budget):
        budget = int(budget)
        with jax.enable_x64(x64):
            if budget <= CHUNK:
                return small(budget)(key)
            if budget % CHUNK:
                raise ValueError(f"budgets above {CHUNK} must be multiples of it, got {budget}")
            return streamed(key, jnp.asarray(budget // CHUNK, jnp.int32))

    return estimator


def jaxmc_rqmc(integrand, dimension: int, *, replicates: int = 2):
    """`jaxmc.integrate` with Sobol'–Owen replicates, float64: an estimate with an error bar."""
    inner = report.integrate_estimator(
        integrand, dimension=dimension, points=points.sobol, num_replicates=replicates
    )

    def estimator(key, budget):
        with jax.enable_x64(True):
            return inner(key, budget)

    return estimator


# ---------------------------------------------------------------------------------------------
# Peers.


def hand_sobol(function, dimension: int):
    from scipy.stats import qmc

    def estimator(key, budget):
        x = qmc.Sobol(dimension, scramble=True, seed=report.seed_from_key(key)).random(budget)
        return float(np.mean(function(x)))

    return estimator


def scipy_qmc_quad(function, dimension: int, estimates: int = 8):
    from scipy.integrate import qmc_quad
    from scipy.stats import qmc

    def estimator(key, budget):
        engine = qmc.Sobol(dimension, scramble=True, seed=report.seed_from_key(key))
        result = qmc_quad(
            # qmc_quad passes (d, n) arrays, and probes one (d,) point first.
            lambda x: function(x.T) if x.ndim == 2 else function(x[None, :])[0],
            np.zeros(dimension),
            np.ones(dimension),
            n_estimates=estimates,
            n_points=budget // estimates,
            qrng=engine,
        )
        return report.Outcome(result.integral, result.standard_error, budget)

    return estimator


def qmcpy_sobol_g(function, dimension: int):
    import qmcpy

    def estimator(key, tolerance):
        sampler = qmcpy.DigitalNetB2(dimension, seed=report.seed_from_key(key) % 2**32)
        problem = qmcpy.CustomFun(qmcpy.Uniform(sampler), g=function)
        solution, data = qmcpy.CubQMCSobolG(problem, abs_tol=0.0, rel_tol=tolerance).integrate()
        return report.Outcome(float(solution), None, int(data.n_total))

    return estimator


def vegas_integrator(function, dimension: int, iterations: int = 10):
    import vegas

    batch = vegas.lbatchintegrand(function)

    def estimator(key, budget):
        rng = np.random.default_rng(report.seed_from_key(key))
        integrator = vegas.Integrator([[0.0, 1.0]] * dimension, ran_array_generator=rng.random)
        neval = max(budget // (2 * iterations), 100)
        training = integrator(batch, nitn=iterations, neval=neval)
        result = integrator(batch, nitn=iterations, neval=neval)
        evaluations = int(training.sum_neval + result.sum_neval)
        return report.Outcome(result.mean, result.sdev, evaluations)

    return estimator


def numpy_mc(function, dimension: int, chunk: int = 2**20):
    def estimator(key, budget):
        rng = np.random.default_rng(report.seed_from_key(key))
        total = total_squares = 0.0
        done = 0
        while done < budget:
            n = min(chunk, budget - done)
            values = function(rng.random((n, dimension)))
            total += float(np.sum(values))
            total_squares += float(np.sum(values * values))
            done += n
        mean = total / budget
        variance = max(total_squares / budget - mean * mean, 0.0) * budget / (budget - 1)
        return report.Outcome(mean, math.sqrt(variance / budget), budget)

    return estimator


# ---------------------------------------------------------------------------------------------


def powers_of_two(low: int, high: int, step: int = 2) -> list[int]:
    """2^low, 2^(low + step), ... up to 2^high: factors of 4 by default (log-log interpolation
    between neighbours is accurate, and a sweep costs half the runs of doubling)."""
    return [2**m for m in range(low, high + 1, step)]


def methods_for(integrand: integrands.GenzIntegrand, peers: set[str]):
    d = integrand.dimension
    c, w = np.asarray(integrand.c, np.float64), np.asarray(integrand.w, np.float64)
    function = numpy_genz(integrand.family, c, w)
    f = lambda u: integrand(u)  # noqa: E731  (a closure: each instance is its own program)
    sample_budgets = powers_of_two(10, 34, step=1)
    methods = {
        "jaxmc sobol f32": (jaxmc_single_set(f, d, x64=False), sample_budgets),
        "jaxmc sobol f64": (jaxmc_single_set(f, d, x64=True), sample_budgets),
        "jaxmc rqmc2 f64": (jaxmc_rqmc(f, d), powers_of_two(11, 35)),
        "hand": (hand_sobol(function, d), sample_budgets),
        "qmc_quad": (scipy_qmc_quad(function, d), powers_of_two(13, 35)),
        "qmcpy": (qmcpy_sobol_g(function, d), [10.0**-k for k in np.arange(1.0, 9.01, 0.5)]),
        "vegas": (vegas_integrator(function, d), powers_of_two(12, 34)),
        "numpy mc": (numpy_mc(function, d), sample_budgets),
    }
    return {name: value for name, value in methods.items() if name in peers or "jaxmc" in name}


JAXMC = ("jaxmc sobol f32", "jaxmc sobol f64", "jaxmc rqmc2 f64")


# Methods whose curves decide the comparison get many randomisations per budget (RMSE from
# few RQMC runs is noisy: its relative error is about 1/sqrt(2 R) or worse for heavy tails); the
# peers that are orders of magnitude off only need their curve's level.
PRECISE = JAXMC + ("hand",)


def run_case(integrand, *, key, replicates, coarse_replicates, max_seconds, peers, progress):
    """One case's error-time curves of every method, as one report (records of both groups)."""
    methods = methods_for(integrand, peers)
    metadata = {
        "family": integrand.family,
        "dimension": integrand.dimension,
        "c": np.asarray(integrand.c).tolist(),
        "w": np.asarray(integrand.w).tolist(),
    }
    title = f"{integrand.family}, d = {integrand.dimension}"
    records = []
    for group, count in (
        ([n for n in methods if n in PRECISE], replicates),
        ([n for n in methods if n not in PRECISE], coarse_replicates),
    ):
        if not group:
            continue
        study = report.convergence(
            {name: methods[name][0] for name in group},
            integrand.integral,
            {name: methods[name][1] for name in group},
            key=key,
            replicates=count,
            max_seconds=max_seconds,
            progress=progress,
            title=title,
            metadata=metadata,
        )
        records.extend(study.records)
    return report.ConvergenceReport(
        records=tuple(records),
        reference=integrand.integral,
        replicates=replicates,
        title=title,
        metadata={**study.metadata, "coarse_replicates": coarse_replicates},
    )


def geometric_mean(values):
    values = [v for v in values if v is not None]
    return math.exp(sum(math.log(v) for v in values) / len(values)) if values else None


def format_seconds(seconds):
    if seconds is None:
        return "—"
    if seconds < 1e-3:
        return f"{seconds * 1e6:.0f} µs"
    if seconds < 1.0:
        return f"{seconds * 1e3:.3g} ms"
    return f"{seconds:.3g} s"


def summarise(studies, names, max_seconds):
    """Tables per case, geometric means per method, and the ratios the issue asks for.

    "jaxmc best" is, per case and target, the fastest of the jaxmc methods (an oracle choice
    among jaxmc's own estimators, as for "best of its estimators"). Geometric means of times
    count "not reached within the cap" as the cap (so they are lower bounds for a method that
    did not reach it); the pairwise rows compare jaxmc best with each peer over the cases both
    reached.
    """
    rows = []
    for study in studies:
        row = {"case": study.title}
        for target in TARGETS:
            times = study.time_to_error(target)
            for name in names:
                row[(name, target)] = times.get(name)
            ours = [row[(n, target)] for n in names if n in JAXMC and row[(n, target)]]
            row[("jaxmc best", target)] = min(ours) if ours else None
        errors = study.error_at_time(AT_SECONDS)
        for name in names:
            row[(name, "err")] = errors.get(name)
        ours = [row[(n, "err")] for n in names if n in JAXMC and row[(n, "err")] is not None]
        row[("jaxmc best", "err")] = min(ours) if ours else None
        rows.append(row)
    columns = list(names) + ["jaxmc best"]

    def table(key_of, format_cell, title):
        header = ["case"] + columns
        lines = [title, "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for row in rows:
            cells = [row["case"]] + [format_cell(row[key_of(n)]) for n in columns]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    sections = []
    for target in TARGETS:
        sections.append(
            table(
                lambda n, t=target: (n, t),
                format_seconds,
                f"Wall time to relative RMSE {target:.0e} (— = not reached within "
                f"{max_seconds:g} s per run):",
            )
        )
    sections.append(
        table(
            lambda n: (n, "err"),
            lambda e: "—" if e is None else f"{e:.1e}",
            f"Relative RMSE reached in {AT_SECONDS:g} s:",
        )
    )

    summary = [
        "Geometric means over all cases (not reached = the cap):",
        "",
        "| method | " + " | ".join(f"t({t:.0e}) | reached" for t in TARGETS) + " |",
        "|" + "---|" * (1 + 2 * len(TARGETS)),
    ]
    capped = {}
    for name in columns:
        cells = [name]
        for target in TARGETS:
            values = [row[(name, target)] or max_seconds for row in rows]
            capped[(name, target)] = geometric_mean(values)
            reached = sum(row[(name, target)] is not None for row in rows)
            cells += [format_seconds(capped[(name, target)]), f"{reached}/{len(rows)}"]
        summary.append("| " + " | ".join(cells) + " |")

    peers = [n for n in names if n not in JAXMC]
    pairwise = [
        "",
        "jaxmc best against each peer, over the cases both reached (geometric mean of the "
        "time ratio jaxmc / peer; cases only one of them reached):",
        "",
        "| peer | "
        + " | ".join(f"ratio t({t:.0e}) | both | only jaxmc | only peer" for t in TARGETS)
        + " |",
        "|" + "---|" * (1 + 4 * len(TARGETS)),
    ]
    for peer in peers:
        cells = [peer]
        for target in TARGETS:
            both = [
                row[("jaxmc best", target)] / row[(peer, target)]
                for row in rows
                if row[("jaxmc best", target)] and row[(peer, target)]
            ]
            only_ours = sum(
                bool(row[("jaxmc best", target)]) and not row[(peer, target)] for row in rows
            )
            only_peer = sum(
                not row[("jaxmc best", target)] and bool(row[(peer, target)]) for row in rows
            )
            ratio = geometric_mean(both)
            cells += [
                "—" if ratio is None else f"{ratio:.3f}",
                str(len(both)),
                str(only_ours),
                str(only_peer),
            ]
        pairwise.append("| " + " | ".join(cells) + " |")

    verdict = []
    for target in TARGETS:
        best_peer = min((capped[(n, target)], n) for n in peers) if peers else None
        ours = capped[("jaxmc best", target)]
        if best_peer is not None:
            verdict.append(
                f"geomean time to {target:.0e}: jaxmc best {format_seconds(ours)} vs best peer "
                f"({best_peer[1]}) {format_seconds(best_peer[0])}: ratio "
                f"{ours / best_peer[0]:.3f} (target <= 0.333)"
            )
    if "numpy mc" in names:
        slower = []
        for row in rows:
            for target in TARGETS:
                ours, theirs = row[("jaxmc best", target)], row[("numpy mc", target)]
                if theirs is not None and (ours is None or ours > theirs):
                    slower.append(f"{row['case']} t({target:.0e})")
            ours, theirs = row[("jaxmc best", "err")], row[("numpy mc", "err")]
            if theirs is not None and (ours is None or ours > theirs):
                slower.append(f"{row['case']} err@{AT_SECONDS:g}s")
        verdict.append(
            "never slower than numpy MC: " + ("yes" if not slower else "NO: " + ", ".join(slower))
        )
    text = "\n\n".join(sections) + "\n\n" + "\n".join(summary + pairwise)
    return text, verdict, rows


def plot(studies, names, path):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    dims = sorted({s.metadata["dimension"] for s in studies})
    families = [
        f for f in integrands.GENZ_FAMILIES if any(s.metadata["family"] == f for s in studies)
    ]
    figure = Figure(figsize=(3.2 * len(families), 2.8 * len(dims)), layout="constrained")
    axes = figure.subplots(len(dims), len(families), squeeze=False)
    colors = dict(zip(names, matplotlib.colormaps["tab10"].colors, strict=False))
    for study in studies:
        ax = axes[dims.index(study.metadata["dimension"])][families.index(study.metadata["family"])]
        for name in names:
            records = study.for_estimator(name)
            if not records:
                continue
            ax.loglog(
                [r.seconds for r in records],
                [max(r.relative_rmse, 1e-17) for r in records],
                marker="o" if "jaxmc" in name else ".",
                markersize=3,
                linewidth=1.6 if "jaxmc" in name else 1.0,
                color=colors[name],
                label=name,
            )
        for target in TARGETS:
            ax.axhline(target, color="grey", linestyle=":", linewidth=0.8)
        ax.set_title(study.title, fontsize=9)
        ax.set_xlabel("wall time per run [s]", fontsize=8)
        ax.set_ylabel("relative RMSE", fontsize=8)
        ax.tick_params(labelsize=7)
    handles, labels = axes[0][0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncols=len(names), fontsize=8)
    figure.suptitle("Genz suite (Cuba difficulty): relative RMSE against wall time per run")
    figure.savefig(path, dpi=110)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dims", type=int, nargs="+", default=[5, 10, 20])
    parser.add_argument("--families", nargs="+", default=list(integrands.GENZ_FAMILIES))
    parser.add_argument("--instances", type=int, default=1, help="random instances per family")
    parser.add_argument(
        "--replicates", type=int, default=12, help="randomisations per budget (jaxmc, hand)"
    )
    parser.add_argument(
        "--coarse-replicates",
        type=int,
        default=4,
        help="randomisations per budget for qmc_quad, qmcpy, vegas and numpy mc",
    )
    parser.add_argument("--max-seconds", type=float, default=10.0, help="cap on one run")
    parser.add_argument(
        "--peers",
        nargs="+",
        default=["hand", "qmc_quad", "qmcpy", "vegas", "numpy mc"],
        help="which peers to run (jaxmc always runs)",
    )
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("benchmarks/results/genz"))
    parser.add_argument("--seed", type=int, default=20261214)
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument(
        "--xla-default",
        action="store_true",
        help=f"keep XLA's default instead of XLA_FLAGS={TUNED_XLA_FLAG}",
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    key = jax.random.key(args.seed)
    studies = []
    started = time.perf_counter()
    for dimension in args.dims:
        suite = integrands.genz_suite(
            dimension,
            key=jax.random.fold_in(key, dimension),
            num_instances=args.instances,
            families=args.families,
        )
        for index, integrand in enumerate(suite):
            study = run_case(
                integrand,
                key=jax.random.fold_in(key, 1000 * dimension + index),
                replicates=args.replicates,
                coarse_replicates=args.coarse_replicates,
                max_seconds=args.max_seconds,
                peers=set(args.peers),
                progress=not args.no_progress,
            )
            studies.append(study)
            print(f"[{time.perf_counter() - started:7.1f} s] {study.title}", file=sys.stderr)
    names = list(studies[0].estimators)
    tables, verdict, _ = summarise(studies, names, args.max_seconds)
    text = (
        f"jax {jax.__version__}, XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r},\n"
        f"{len(studies)} cases, {args.replicates} randomisations per "
        f"budget for jaxmc and hand ({args.coarse_replicates} for the other peers), "
        f"time cap {args.max_seconds:g} s per run\n\n{tables}\n\n" + "\n".join(verdict) + "\n"
    )
    print(text)
    (args.out / "table.md").write_text(text)
    (args.out / "results.json").write_text(
        json.dumps([json.loads(study_to_json(s)) for s in studies], indent=1)
    )
    plot(studies, names, args.out / "genz_time_to_error.png")
    print(f"wrote {args.out}/table.md, results.json, genz_time_to_error.png")


def study_to_json(study) -> str:
    import tempfile

    with tempfile.TemporaryDirectory() as directory:
        path = pathlib.Path(directory) / "study.json"
        study.to_json(path)
        return path.read_text()


if __name__ == "__main__":
    main()
