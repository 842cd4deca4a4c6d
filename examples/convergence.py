"""Convergence of Monte Carlo, randomised QMC and tensor quadrature on a smooth 5-D integrand.

    python examples/convergence.py [--out docs/figures/convergence.png] [--fast]

Integrand: prod_j e^{u_j} / (e - 1) on [0,1)^5 (exact integral 1). For each budget N the RMSE
over independent randomisations is measured for iid points, Owen-scrambled Sobol, permuted Halton
and a shifted lattice, and the error of the tensor midpoint rule with floor(N^(1/5)) points per
axis. Prints fitted log-log slopes (theory: -1/2 for MC, about -1 to -3/2 for RQMC on smooth
integrands, -2/s = -0.4 for tensor midpoint in 5-D) and saves error-vs-N and error-vs-time plots.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxmc  # noqa: E402
from jaxmc import estimators, points, quadrature  # noqa: E402

DIMENSION = 5


def integrand(u):
    return jnp.prod(jnp.exp(u) / (math.e - 1.0))


def rmse_and_time(point_set, num_points, num_replicates, key):
    contribution = estimators.as_contribution(integrand, DIMENSION)

    @jax.jit
    def errors(k):
        u = points.replicates(k, point_set, num_replicates, num_points, DIMENSION)
        means = jax.vmap(lambda p: jnp.mean(jax.vmap(contribution)(p)))(u)
        return means - 1.0

    jax.block_until_ready(errors(key))  # compile
    durations = []
    for repeat in range(3):  # the best of three: the first run after compiling is often slow
        start = time.perf_counter()
        values = jax.block_until_ready(errors(jax.random.fold_in(key, 1 + repeat)))
        durations.append(time.perf_counter() - start)
    values = errors(jax.random.fold_in(key, 1))
    seconds = min(durations) / num_replicates
    return float(jnp.sqrt(jnp.mean(values.astype(jnp.float32) ** 2))), seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="docs/figures/convergence.png")
    parser.add_argument("--fast", action="store_true", help="small budgets (CI smoke run)")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)  # so RQMC's tiny errors are not float32 rounding

    exponents = range(6, 13) if args.fast else range(6, 19)
    budgets = [2**m for m in exponents]
    replicates = 16
    key = jax.random.key(7)
    methods = {
        "iid": points.independent,
        "Sobol + Owen": points.sobol,
        "Halton (permuted)": points.halton,
        "lattice (shifted)": points.lattice,
    }
    results: dict[str, tuple[list[int], list[float], list[float]]] = {}
    for name, point_set in methods.items():
        errors, seconds = [], []
        for n in budgets:
            error, duration = rmse_and_time(point_set, n, replicates, key)
            errors.append(error)
            seconds.append(duration)
        results[name] = (budgets, errors, seconds)

    counts, quad_errors, quad_seconds = [], [], []
    for n in budgets:
        per_axis = quadrature.points_per_axis_for_budget(n, DIMENSION)
        run = jax.jit(
            lambda: quadrature.integrate_tensor(
                integrand, quadrature.midpoint_rule, per_axis, DIMENSION
            )
        )
        jax.block_until_ready(run())
        start = time.perf_counter()
        value = float(jax.block_until_ready(run()))
        quad_seconds.append(time.perf_counter() - start)
        counts.append(per_axis**DIMENSION)
        quad_errors.append(abs(value - 1.0))
    results["tensor midpoint"] = (counts, quad_errors, quad_seconds)

    print(f"{'method':20s} {'slope vs N':>10s}   RMSE at N = {budgets[-1]}")
    for name, (ns, errors, _) in results.items():
        unique = sorted(set(zip(ns, errors)))
        slope = np.polyfit(np.log([n for n, _ in unique]), np.log([e for _, e in unique]), 1)[0]
        print(f"{name:20s} {slope:10.2f}   {errors[-1]:.2e}")

    figure, (by_count, by_time) = plt.subplots(1, 2, figsize=(11, 4.5))
    for name, (ns, errors, seconds) in results.items():
        by_count.loglog(ns, errors, "o-", label=name, markersize=3)
        by_time.loglog(seconds, errors, "o-", label=name, markersize=3)
    reference = np.array([budgets[0], budgets[-1]], float)
    start_error = results["iid"][1][0]
    for power, style in ((0.5, "k--"), (1.0, "k:"), (1.5, "k-.")):
        by_count.loglog(
            reference,
            start_error * (reference / reference[0]) ** -power,
            style,
            linewidth=0.8,
            label=f"N^-{power:g}",
        )
    by_count.set(
        xlabel="samples N",
        ylabel="RMSE (16 randomisations)",
        title=f"smooth {DIMENSION}-D integrand: error vs samples",
    )
    by_time.set(
        xlabel="run time per estimate [s] (compile excluded)",
        ylabel="RMSE",
        title="error vs run time",
    )
    for axis in (by_count, by_time):
        axis.grid(True, which="both", alpha=0.3)
    by_count.legend(fontsize=8)
    figure.tight_layout()
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=120)
    print(f"saved {out}")


if __name__ == "__main__":
    # A second run loads the compiled programs from disk (JAXMC_COMPILATION_CACHE=0: off).
    jaxmc.enable_compilation_cache()
    main()
