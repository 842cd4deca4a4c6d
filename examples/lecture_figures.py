"""Figures for the theory pages of the documentation (docs/theory/), one per lecture topic.

    python examples/lecture_figures.py [--fast] [--out DIR]     (default DIR: docs/figures)

Writes, computed with jaxmc (fixed seeds, float32):

1. `random_variables.png`: a discrete variable (`distributions.Discrete`) against its pmf, and a
   continuous one sampled by the inverse-CDF transform (`distributions.InverseCDF` on
   p(x) = 6 x (1 - x), whose CDF 3x^2 - 2x^3 has no simple inverse) against its pdf, with the
   map u -> x = F^-1(u) drawn on the CDF; the chi-square test of the samples (`testing.chi2_test`).
2. `estimators.png`: the primary estimator f(U) of the integral of e^x on [0, 1], the
   distribution of the secondary estimator (mean of N) for growing N, and its RMSE over
   independent replicates against N with the exact sigma / sqrt(N).
3. `importance_sampling.png`: a peaked integrand with uniform sampling, a pdf of nearly its
   shape and a mismatched pdf: densities, weights f/p and RMSE against N.
4. `qmc_points.png`: 256 points of iid, stratified, Latin-hypercube, Sobol' (plain and
   Owen-scrambled) and Halton sets in the unit square.
5. `distribution_ray_tracing.png`: the uniforms one camera sample's ray tree reads against the
   depth (`render.distribution_dimension`) next to path tracing's, and the radiance of a white
   furnace by `render.trace_distribution` against the termination threshold: the expected
   value (exact) and, in the full run only, measured points.
6. `russian_roulette.png`: `estimators.russian_roulette` at survival probabilities q (the mean
   stays, the variance grows as E[F^2]/q - I^2), and a white furnace path-traced with the
   lecture's roulette by albedo against the bias of cutting paths at a fixed depth.
7. `stability.png`: the float32 mean of N equal samples summed one at a time against
   `jaxmc.integrate`, and the solid angle of a small sphere computed naively against
   `UniformCone.subtending_sphere`.

The measured numbers go to `lecture_figures.json` in DIR as well (the smoke test reads them).
`--fast` uses small budgets (a smoke run of a few seconds); the committed figures come from a
full run.
"""

from __future__ import annotations

import argparse
import json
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
from jaxmc import distributions, estimators, points, render, testing, warp  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
FIGURES = (
    "random_variables",
    "estimators",
    "importance_sampling",
    "qmc_points",
    "distribution_ray_tracing",
    "russian_roulette",
    "stability",
)


DPI = {"full": 110, "fast": 40}  # the fast run's figures only need to exist


def _save(figure, out: pathlib.Path, name: str, dpi: int) -> pathlib.Path:
    path = out / f"{name}.png"
    if dpi == DPI["full"]:  # the fast run skips the layout pass (a third of a second a figure)
        figure.tight_layout()
    figure.savefig(path, dpi=dpi)
    plt.close(figure)
    return path


def _prefix_rmse(values: np.ndarray, truth: float, budgets) -> np.ndarray:
    """RMSE over replicates (rows) of the mean of the first N contributions, for each N."""
    sums = np.cumsum(values.astype(np.float64), axis=1)
    return np.array([np.sqrt(np.mean((sums[:, n - 1] / n - truth) ** 2)) for n in budgets])


def _compiled(function, *args):
    """`jax.jit(function)` compiled at XLA optimisation level 0 for `args`: these programs run
    for milliseconds, so compiling them is most of the cost (and level 0 compiles faster)."""
    lowered = jax.jit(function).lower(*args)
    return lowered.compile(compiler_options={"xla_backend_optimization_level": 0})


def _run(function, *args):
    return _compiled(function, *args)(*args)


def _unstack(tree):
    """The leading axis of a pytree of arrays (e.g. a vmapped `Estimate`) as a list."""
    size = jax.tree.leaves(tree)[0].shape[0]
    return [jax.tree.map(lambda leaf, i=i: leaf[i], tree) for i in range(size)]


# --- 1. random variables, pdf, CDF and the inverse-CDF transform ---------------------------------


def beta22_pdf(x):
    return 6.0 * x * (1.0 - x)


def beta22_cdf(x):
    return x * x * (3.0 - 2.0 * x)


def random_variables(key, num_samples: int, out: pathlib.Path, dpi: int) -> dict:
    weights = jnp.array([1.0, 3.0, 2.0, 0.5, 1.5])
    discrete = distributions.Discrete(weights)
    continuous = distributions.InverseCDF(beta22_cdf, beta22_pdf, 0.0, 1.0)
    shown_u = jnp.array([[0.1], [0.35], [0.6], [0.9]])

    def draw(key):
        key_discrete, key_continuous = jax.random.split(key)
        u_discrete = points.independent(key_discrete, num_samples, 1)
        u_continuous = points.independent(key_continuous, num_samples, 1)
        return (
            jax.vmap(discrete.sample)(u_discrete),
            jax.vmap(continuous.sample)(u_continuous),
            jax.vmap(continuous.sample)(shown_u),
        )

    indices, samples, shown_x = _run(draw, key)
    frequencies = np.bincount(np.asarray(indices), minlength=weights.size) / num_samples
    pmf = np.asarray(weights / weights.sum())
    chi2 = testing.chi2_test(samples, beta22_pdf, "interval", significance=0.01)

    figure, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    ax = axes[0]
    positions = np.arange(weights.size)
    ax.bar(positions - 0.2, pmf, width=0.4, label="pmf p_i")
    ax.bar(positions + 0.2, frequencies, width=0.4, label=f"frequency of {num_samples} samples")
    ax.set_xlabel("i")
    ax.set_title("discrete: Discrete(weights)")
    ax.legend(fontsize=8)
    ax = axes[1]
    grid = np.linspace(0.0, 1.0, 201)
    ax.hist(np.asarray(samples), bins=40, range=(0, 1), density=True, alpha=0.5, label="samples")
    ax.plot(grid, beta22_pdf(grid), "k", label="p(x) = 6x(1-x)")
    ax.set_xlabel("x")
    ax.set_title(f"continuous: InverseCDF, chi-square p = {chi2.p_value:.2f}")
    ax.legend(fontsize=8)
    ax = axes[2]
    ax.plot(grid, beta22_cdf(grid), "k", label="F(x) = 3x^2 - 2x^3")
    for value, x in zip(np.asarray(shown_u)[:, 0], np.asarray(shown_x), strict=True):
        ax.annotate("", xy=(x, 0.0), xytext=(x, value), arrowprops={"arrowstyle": "->"})
        ax.plot([0.0, x], [value, value], color="tab:blue", lw=1)
    ax.set_xlabel("x = F^-1(u)")
    ax.set_ylabel("u")
    ax.set_title("the inverse-CDF transform")
    ax.legend(fontsize=8, loc="upper left")
    path = _save(figure, out, "random_variables", dpi)
    return {
        "figure": path.name,
        "num_samples": num_samples,
        "chi2_passed": bool(chi2.passed),
        "chi2_p_value": float(chi2.p_value),
        "chi2_statistic": float(chi2.statistic),
        "discrete_frequencies": frequencies.tolist(),
        "discrete_pmf": pmf.tolist(),
    }


# --- 2. the primary and the secondary estimator -------------------------------------------------


def exp_integrand(u):
    return jnp.exp(u[0])


EXP_INTEGRAL = math.e - 1.0
# Var f(U) = E[e^(2U)] - (e - 1)^2 = (e^2 - 1) / 2 - (e - 1)^2.
EXP_SIGMA = math.sqrt((math.e**2 - 1.0) / 2.0 - EXP_INTEGRAL**2)


def primary_and_secondary(
    key, num_replicates: int, max_budget: int, out: pathlib.Path, dpi: int
) -> dict:
    contribution = estimators.as_contribution(exp_integrand, 1)

    def draw(key):
        u = points.replicates(key, points.independent, num_replicates, max_budget, 1)
        # (R, N) primary estimates, and one secondary estimate with its error bar.
        return jax.vmap(jax.vmap(contribution))(u), estimators.estimate(contribution, u[0])

    values, one = _run(draw, key)
    values = np.asarray(values)
    budgets = [4**k for k in range(1, int(round(math.log(max_budget, 4))) + 1)]
    rmse = _prefix_rmse(values, EXP_INTEGRAL, budgets)
    slope = float(np.polyfit(np.log(budgets), np.log(rmse), 1)[0])

    figure, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    ax = axes[0]
    ax.hist(values[0], bins=40, density=True, alpha=0.6)
    ax.axvline(EXP_INTEGRAL, color="k", ls="--", label="I = e - 1")
    ax.set_xlabel("Y = f(U) = e^U")
    ax.set_title("primary estimator: one sample")
    ax.legend(fontsize=8)
    ax = axes[1]
    sums = np.cumsum(values.astype(np.float64), axis=1)
    for n in budgets[:4]:
        ax.hist(sums[:, n - 1] / n, bins=40, density=True, histtype="step", label=f"N = {n}")
    ax.axvline(EXP_INTEGRAL, color="k", ls="--")
    ax.set_xlabel("mean of N samples")
    ax.set_title(f"secondary estimator over {num_replicates} runs")
    ax.legend(fontsize=8)
    ax = axes[2]
    ax.loglog(budgets, rmse, "o-", label=f"RMSE over {num_replicates} runs (slope {slope:.2f})")
    ax.loglog(budgets, EXP_SIGMA / np.sqrt(budgets), "k--", label="sigma / sqrt(N)")
    ax.set_xlabel("N")
    ax.set_title("error falls as N^-1/2")
    ax.legend(fontsize=8)
    path = _save(figure, out, "estimators", dpi)
    return {
        "figure": path.name,
        "num_replicates": num_replicates,
        "budgets": budgets,
        "rmse": rmse.tolist(),
        "sigma": EXP_SIGMA,
        "slope": slope,
        "example_estimate": str(one),
    }


# --- 3. importance sampling ---------------------------------------------------------------------

PEAK, WIDTH = 0.7, 0.1


def peak_integrand(x):
    """exp(-(x - 0.7)^2 / (2 * 0.1^2)) on [0, 1], zero outside (Lebesgue measure)."""
    x = x[0]
    inside = (x >= 0.0) & (x <= 1.0)
    return jnp.where(inside, jnp.exp(-0.5 * ((x - PEAK) / WIDTH) ** 2), 0.0)


PEAK_INTEGRAL = (
    WIDTH
    * math.sqrt(math.pi / 2.0)
    * (
        math.erf((1.0 - PEAK) / (WIDTH * math.sqrt(2.0)))
        + math.erf(PEAK / (WIDTH * math.sqrt(2.0)))
    )
)


def importance_sampling(
    key, num_replicates: int, max_budget: int, out: pathlib.Path, dpi: int
) -> dict:
    samplers = {
        "uniform": distributions.UniformBox(jnp.zeros(1), jnp.ones(1)),
        "Normal(0.7, 0.1): p close to f / I": distributions.Normal(jnp.array([PEAK]), WIDTH),
        "Normal(0.3, 0.1): mismatched": distributions.Normal(jnp.array([0.3]), WIDTH),
    }
    budgets = [4**k for k in range(1, int(round(math.log(max_budget, 4))) + 1)]
    grid = np.linspace(0.0, 1.0, 401)

    def draw(key):
        values, pdfs = [], []
        for index, distribution in enumerate(samplers.values()):
            contribution = estimators.importance_sampling(peak_integrand, distribution)
            u = points.replicates(jax.random.fold_in(key, index), points.independent,
                                  num_replicates, max_budget, 1)  # fmt: skip
            values.append(jax.vmap(jax.vmap(contribution))(u))
            pdfs.append(jax.vmap(distribution.pdf)(jnp.asarray(grid)[:, None]))
        return values, pdfs, jax.vmap(peak_integrand)(jnp.asarray(grid)[:, None])

    all_values, pdfs, f_grid = _run(draw, key)
    rows = {}
    figure, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    axes[0].plot(grid, np.asarray(f_grid) / PEAK_INTEGRAL, "k", lw=2, label="f / I")
    for name, values, pdf in zip(samplers, all_values, pdfs, strict=True):
        values = np.asarray(values)
        rmse = _prefix_rmse(values, PEAK_INTEGRAL, budgets)
        sigma = float(np.std(values, ddof=1))
        rows[name] = {"sigma": sigma, "rmse": rmse.tolist(), "max_weight": float(values.max())}
        (line,) = axes[0].plot(grid, np.asarray(pdf), label=f"p: {name}")
        axes[1].loglog(budgets, rmse, "o-", color=line.get_color(),
                       label=f"{name}: sigma = {sigma:.3g}")  # fmt: skip
    axes[0].set_xlabel("x")
    axes[0].set_title("integrand and sampling densities")
    # Both panels are full of curves where a legend would go (the left one's two peaks, the
    # right one's three lines span the whole height), so the legends sit below the axes.
    below = {"fontsize": 7, "loc": "upper center", "bbox_to_anchor": (0.5, -0.16), "ncols": 2}
    axes[0].legend(**below)
    axes[1].set_xlabel("N")
    axes[1].set_title(f"RMSE of f(X)/p(X) over {num_replicates} runs")
    axes[1].legend(**{**below, "ncols": 1})
    path = _save(figure, out, "importance_sampling", dpi)
    return {"figure": path.name, "truth": PEAK_INTEGRAL, "budgets": budgets, "samplers": rows}


# --- 4. QMC and RQMC point sets -----------------------------------------------------------------


def qmc_points(key, out: pathlib.Path, dpi: int) -> dict:
    n = 256
    names = (
        "independent (iid)",
        "stratified 16 x 16",
        "Latin hypercube",
        "Sobol' (deterministic QMC)",
        "Sobol' + Owen scrambling (RQMC)",
        "Halton + permutations (RQMC)",
    )

    def draw(key):
        keys = jax.random.split(key, 6)
        return (
            points.independent(keys[0], n, 2),
            points.stratified(keys[1], n, 2, total=n),
            points.latin_hypercube(keys[2], n, 2, total=n),
            points.sobol(keys[3], n, 2, scramble="none"),
            points.sobol(keys[4], n, 2),
            points.halton(keys[5], n, 2),
        )

    sets = dict(zip(names, _run(draw, key), strict=True))
    figure, axes = plt.subplots(2, 3, figsize=(10, 7))
    for ax, (name, pts) in zip(axes.ravel(), sets.items(), strict=True):
        pts = np.asarray(pts)
        ax.scatter(pts[:, 0], pts[:, 1], s=4)
        ax.set_xticks(np.linspace(0, 1, 5))
        ax.set_yticks(np.linspace(0, 1, 5))
        ax.grid(True, lw=0.4)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=9)
    path = _save(figure, out, "qmc_points", dpi)
    return {"figure": path.name, "num_points": n}


# --- 5. distribution ray tracing ----------------------------------------------------------------


def _kept_levels(albedo: float, branching: int, max_depth: int, threshold: float) -> int:
    """Levels of the furnace's ray tree that are traced. Level k (the camera's hit is level 1)
    does direct lighting, which adds the emission one bounce further; its rays to level k + 1
    carry throughput (albedo / branching)^k and are traced only if that is >= threshold. The
    tree has max_depth - 1 levels; the expected radiance is that of levels + 1 path vertices."""
    levels = 1
    while levels < max_depth - 1 and (albedo / branching) ** levels >= threshold:
        levels += 1
    return levels


def distribution_ray_tracing(key, num_paths: int | None, out: pathlib.Path, dpi: int) -> dict:
    """Tree size against depth, and the bias of termination by contribution in a furnace.

    `num_paths=None` (the fast run) skips the measured points, whose program takes seconds to
    compile; the expected values need no rendering."""
    scene = render.furnace_sphere(0.5, 1.0, subdivisions=1)
    depths = np.arange(2, 9)
    tree = {
        b: [render.distribution_dimension(scene, max_depth=int(d), branching=b) for d in depths]
        for b in (1, 2, 4)
    }
    path = [render.path_dimension(scene, max_depth=int(d), integrator="path") - 2 for d in depths]
    albedo, emission, max_depth, branching = 0.5, 1.0, 4, 2
    thresholds = np.array([0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.6])
    expected = [
        float(
            testing.white_furnace_radiance(
                albedo, emission, _kept_levels(albedo, branching, max_depth, t) + 1
            )
        )
        for t in thresholds
    ]
    measured = None
    if num_paths is not None:
        dimension = render.distribution_dimension(scene, max_depth=max_depth, branching=branching)

        def furnace(u, threshold):
            def one(row):
                direction = warp.square_to_uniform_sphere(row[:2])
                radiance = render.trace_distribution(
                    scene, jnp.zeros(3), direction, row[2:], max_depth=max_depth,
                    branching=branching, threshold=threshold,
                )  # fmt: skip
                return radiance[0]

            return jax.vmap(one)(u)

        u = points.independent(key, num_paths, dimension + 2)
        compiled = _compiled(furnace, u, jnp.float32(0.0))
        measured = []
        for t in thresholds:
            values = np.asarray(compiled(u, jnp.float32(t)), np.float64)
            measured.append(
                (float(values.mean()), float(values.std(ddof=1) / math.sqrt(num_paths)))
            )

    figure, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    ax = axes[0]
    for b, sizes in tree.items():
        ax.semilogy(depths, sizes, "o-", label=f"distribution ray tracing, branching {b}")
    ax.semilogy(depths, path, "k^--", label="path tracing (one ray per vertex)")
    ax.set_xlabel("max_depth (path vertices)")
    ax.set_ylabel("uniforms per camera sample")
    ax.set_title("the ray tree grows as branching^(depth - 1)")
    ax.legend(fontsize=7)
    ax = axes[1]
    exact = float(testing.white_furnace_radiance(albedo, emission, max_depth))
    fine = np.linspace(0.0, thresholds[-1], 521)
    levels = [_kept_levels(albedo, branching, max_depth, t) + 1 for t in fine]
    curve = [float(testing.white_furnace_radiance(albedo, emission, k)) for k in levels]
    ax.plot(fine, curve, label="expected value")
    ax.axhline(exact, color="k", ls="--", label=f"unbiased (depth {max_depth}): {exact:g}")
    if measured is not None:
        ax.errorbar(thresholds, [m for m, _ in measured], yerr=[2 * e for _, e in measured],
                    fmt="s", color="tab:red", ms=3,
                    label=f"trace_distribution, {num_paths} rays, ± 2 s.e.")  # fmt: skip
    ax.set_xlabel("threshold (termination by contribution)")
    ax.set_ylabel("radiance")
    ax.set_title(f"furnace (a = {albedo}, branching {branching}): biased for threshold > 0")
    ax.legend(fontsize=7, loc="center right")
    path_png = _save(figure, out, "distribution_ray_tracing", dpi)
    return {
        "figure": path_png.name,
        "depths": depths.tolist(),
        "tree_dimension": {str(b): sizes for b, sizes in tree.items()},
        "path_dimension": path,
        "thresholds": thresholds.tolist(),
        "expected": expected,
        "measured": measured,
    }


# --- 6. Russian roulette -------------------------------------------------------------------------


def russian_roulette(key, num_samples: int, num_paths: int, out: pathlib.Path, dpi: int) -> dict:
    key_roulette, key_paths = jax.random.split(key)
    contribution = estimators.as_contribution(exp_integrand, 1)
    second_moment = (math.e**2 - 1.0) / 2.0
    probabilities = [1.0, 0.8, 0.6, 0.4, 0.2, 0.1]

    def roulette_estimates(key, survival):
        # One program for every q: the survival probability is traced, passed as a function.
        def one(q, key):
            roulette = estimators.russian_roulette(contribution, lambda u: q)
            return estimators.estimate(roulette, points.independent(key, num_samples, 2))

        return jax.vmap(one)(survival, jax.random.split(key, survival.shape[0]))

    estimates = _run(roulette_estimates, key_roulette, jnp.asarray(probabilities, jnp.float32))
    rows = [
        {
            "q": q,
            "mean": float(result.mean),
            "standard_error": float(result.standard_error),
            "variance": float(result.variance),
            "theory_variance": second_moment / q - EXP_INTEGRAL**2,
        }
        for q, result in zip(probabilities, _unstack(estimates), strict=True)
    ]

    # A white furnace (inside of an emitting diffuse sphere, albedo a, emission Le): the exact
    # radiance is Le / (1 - a); paths cut at D vertices see Le (1 - a^D) / (1 - a).
    albedo, emission, max_depth = 0.5, 1.0, 32
    scene = render.furnace_sphere(albedo, emission, subdivisions=1)
    dimension = render.path_dimension(scene, max_depth=max_depth, integrator="implicit")

    def furnace(u):
        def one(row):
            direction = warp.square_to_uniform_sphere(row[:2])
            radiance = render.trace_path(
                scene, jnp.zeros(3), direction, row[2:], integrator="implicit",
                max_depth=max_depth, rr="albedo",
            )  # fmt: skip
            return radiance[0]

        return jax.vmap(one)(u)

    u = points.independent(key_paths, num_paths, dimension)
    radiance = np.asarray(_run(furnace, u), np.float64)
    furnace_mean = float(radiance.mean())
    furnace_error = float(radiance.std(ddof=1) / math.sqrt(num_paths))
    depths = np.arange(1, 13)
    truncated = [float(testing.white_furnace_radiance(albedo, emission, int(d))) for d in depths]
    exact_cut = float(testing.white_furnace_radiance(albedo, emission, max_depth))
    exact = emission / (1.0 - albedo)

    figure, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    ax = axes[0]
    qs = np.array([row["q"] for row in rows])
    ax.plot(qs, [row["variance"] for row in rows], "o", label="measured variance")
    q_grid = np.linspace(0.08, 1.0, 100)
    ax.plot(q_grid, second_moment / q_grid - EXP_INTEGRAL**2, "k--", label="E[F^2]/q - I^2")
    ax.set_xlabel("survival probability q")
    ax.set_title(f"russian_roulette(F, q), mean stays {EXP_INTEGRAL:.4f}")
    ax2 = ax.twinx()
    ax2.errorbar(qs, [row["mean"] for row in rows],
                 yerr=[2 * row["standard_error"] for row in rows], fmt="s", color="tab:red",
                 ms=3, label="mean ± 2 s.e.")  # fmt: skip
    ax2.axhline(EXP_INTEGRAL, color="tab:red", lw=0.5)
    ax2.set_ylim(EXP_INTEGRAL - 0.15, EXP_INTEGRAL + 0.15)
    ax.legend(fontsize=8, loc="upper right")
    ax2.legend(fontsize=8, loc="center right")
    ax = axes[1]
    ax.plot(depths, truncated, "o-", label="paths cut at D vertices (biased)")
    ax.axhline(exact, color="k", ls="--", label=f"exact Le / (1 - a) = {exact:g}")
    ax.errorbar([depths[-1] + 1.5], [furnace_mean], yerr=[2 * furnace_error], fmt="s",
                color="tab:red", label="roulette by albedo, mean ± 2 s.e.")  # fmt: skip
    ax.set_xlabel("max_depth D")
    ax.set_ylabel("radiance")
    ax.set_title(f"white furnace, a = {albedo}: trace_path(rr='albedo')")
    ax.legend(fontsize=8, loc="lower right")
    path = _save(figure, out, "russian_roulette", dpi)
    return {
        "figure": path.name,
        "roulette": rows,
        "num_samples": num_samples,
        "furnace": {
            "albedo": albedo,
            "emission": emission,
            "max_depth": max_depth,
            "num_paths": num_paths,
            "mean": furnace_mean,
            "standard_error": furnace_error,
            "exact_at_max_depth": exact_cut,
        },
    }


# --- 7. numerical stability ---------------------------------------------------------------------


def stability(key, budgets, streamed_budgets, out: pathlib.Path, dpi: int) -> dict:
    value = np.float32(0.1)
    naive = []
    for n in budgets:
        running = np.add.accumulate(np.full(n, value, np.float32), dtype=np.float32)[-1]
        naive.append(abs(float(running / np.float32(n)) - float(value)) / float(value))

    def streams(key, value):
        # `value` is an argument, not a constant, so XLA cannot fold the whole stream away.
        def constant(u):
            return jnp.full((), value)

        return [jaxmc.integrate(constant, n, key=key, dimension=1).mean for n in streamed_budgets]

    streamed = [
        abs(float(mean) - float(value)) / float(value)
        for mean in _run(streams, key, jnp.float32(value))
    ]

    radii = np.logspace(-6, -0.5, 40)
    exact = (
        2.0
        * np.pi
        * (np.asarray(radii, np.float64) ** 2)
        / (1.0 + np.sqrt(1.0 - np.asarray(radii, np.float64) ** 2))
    )

    def solid_angles(radius):
        naive = 2.0 * jnp.pi * (1.0 - jnp.sqrt(1.0 - radius * radius))
        stable = jax.vmap(lambda r: distributions.UniformCone.subtending_sphere(r, 1.0).solid_angle)
        return naive, stable(radius)

    naive_solid_angle, stable_solid_angle = _run(solid_angles, jnp.asarray(radii, jnp.float32))
    naive_solid_angle = np.asarray(naive_solid_angle, np.float64)
    stable_solid_angle = np.asarray(stable_solid_angle, np.float64)
    naive_error = np.abs(naive_solid_angle - exact) / exact
    stable_error = np.abs(stable_solid_angle - exact) / exact

    figure, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    floor = 1e-9
    ax = axes[0]
    ax.loglog(budgets, np.maximum(naive, floor), "o-", label="float32 running sum, one at a time")
    ax.loglog(streamed_budgets, np.maximum(streamed, floor), "s-",
              label="jaxmc.integrate (float32)")  # fmt: skip
    ax.set_xlabel("N")
    ax.set_ylabel(f"relative error of the mean (0 drawn at {floor:g})")
    ax.set_title("mean of N samples equal to 0.1")
    ax.legend(fontsize=8)
    ax = axes[1]
    ax.loglog(radii, np.maximum(naive_error, floor), label="2 pi (1 - sqrt(1 - r^2)), float32")
    ax.loglog(radii, np.maximum(stable_error, floor),
              label="UniformCone.subtending_sphere(r, 1), float32")  # fmt: skip
    ax.set_xlabel("sphere radius r at distance 1")
    ax.set_ylabel("relative error of the solid angle")
    ax.set_title("1 - cos(theta) of a small cone")
    ax.legend(fontsize=8)
    path = _save(figure, out, "stability", dpi)
    return {
        "figure": path.name,
        "budgets": list(budgets),
        "naive_relative_error": naive,
        "integrate_budgets": list(streamed_budgets),
        "integrate_relative_error": streamed,
        "cone_naive_max_relative_error": float(naive_error.max()),
        "cone_stable_max_relative_error": float(stable_error.max()),
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="small budgets (smoke run)")
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "docs" / "figures")
    args = parser.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    keys = jax.random.split(jax.random.key(2026), len(FIGURES))
    fast = args.fast
    dpi = DPI["fast" if fast else "full"]
    start = time.perf_counter()
    results = {"fast": fast}
    results["random_variables"] = random_variables(keys[0], 2**14 if fast else 2**17, out, dpi)
    results["estimators"] = primary_and_secondary(
        keys[1], 256 if fast else 1024, 4**6 if fast else 4**8, out, dpi
    )
    results["importance_sampling"] = importance_sampling(
        keys[2], 64 if fast else 256, 4**5 if fast else 4**7, out, dpi
    )
    results["qmc_points"] = qmc_points(keys[3], out, dpi)
    results["distribution_ray_tracing"] = distribution_ray_tracing(
        keys[4], None if fast else 2**13, out, dpi
    )
    results["russian_roulette"] = russian_roulette(
        keys[5], 2**14 if fast else 2**18, 2**10 if fast else 2**14, out, dpi
    )
    results["stability"] = stability(
        keys[6],
        [2**k for k in range(10, 21 if fast else 25, 2)],
        [2**12, 2**18] if fast else [2**12, 2**16, 2**20, 2**24],
        out,
        dpi,
    )
    results["seconds"] = time.perf_counter() - start
    path = out / "lecture_figures.json"
    path.write_text(json.dumps(results, indent=1) + "\n")
    for name in FIGURES:
        print(f"{name:20s} {out / results[name]['figure']}")
    rv = results["random_variables"]
    print(
        f"inverse-CDF samples: chi-square p = {rv['chi2_p_value']:.3f} (passed {rv['chi2_passed']})"
    )
    est = results["estimators"]
    print(f"secondary estimator: RMSE slope {est['slope']:.3f} (theory -0.5)")
    print(f"one secondary estimate with its error bar: {est['example_estimate']}")
    for name, row in results["importance_sampling"]["samplers"].items():
        print(f"importance sampling, {name}: sigma {row['sigma']:.4g}")
    furnace = results["russian_roulette"]["furnace"]
    print(
        f"furnace with roulette: {furnace['mean']:.4f} ± {furnace['standard_error']:.4f} "
        f"(exact at max_depth {furnace['max_depth']}: {furnace['exact_at_max_depth']:.6f})"
    )
    print(f"{results['seconds']:.1f} s; numbers in {path}")
    return results


if __name__ == "__main__":
    # A second run loads the compiled programs from disk (JAXMC_COMPILATION_CACHE=0: off).
    jaxmc.enable_compilation_cache()
    main()
