"""Smoke test of examples/lecture_figures.py (the theory pages' figures), run as a script."""

import importlib.util
import json
import math
import pathlib
import subprocess
import sys

import numpy as np
from scipy import stats

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "lecture_figures.py"


def _figure_names() -> tuple[str, ...]:
    """The example's own list of figures (its module body only defines functions)."""
    spec = importlib.util.spec_from_file_location("lecture_figures", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.FIGURES


def test_lecture_figures_fast_run(tmp_path):
    """`--fast` run: every figure is written, and the numbers behind them are right.

    - Inverse-CDF samples of p(x) = 6x(1 - x) pass `testing.chi2_test` at significance 0.01,
      and the `Discrete` frequencies fit the pmf (chi-square, significance 1e-3).
    - Secondary estimator of the integral of e^x: with R replicates, R (RMSE / (sigma/sqrt(N)))^2
      is approximately chi-square with R degrees of freedom (each replicate's error is close to
      normal with variance sigma^2 / N; e^U has kurtosis below 3, so its means' squared errors
      vary less than a normal's and the interval is conservative). Each of the K budgets is
      checked at the Sidak level for a family significance of 1e-3.
    - Importance sampling with a pdf of nearly the integrand's shape has a per-sample deviation
      far below uniform sampling's (0.009 against 0.34 at the pinned seed; the check asks 10x).
    - Distribution ray tracing: termination by contribution can only lower the furnace's expected
      radiance (1.875 unbiased at depth 4), and the ray tree outgrows a path.
    - Russian roulette stays unbiased: each mean within 4 standard errors of the truth (about
      6e-5 per test for a normal mean), and the furnace with roulette by albedo is within 4
      standard errors of the exact depth-32 radiance.
    - `jaxmc.integrate` keeps the float32 mean of equal samples exact to 1e-6 where a running
      float32 sum has drifted by more than 1e-3, and the stable cone extent is right to 1e-6.
    """
    completed = subprocess.run(
        [sys.executable, str(EXAMPLE), "--fast", "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert completed.returncode == 0, completed.stderr[-4000:]
    results = json.loads((tmp_path / "lecture_figures.json").read_text())
    assert results["fast"] is True
    figures = _figure_names()
    assert len(figures) == 7  # the figures made for the theory pages
    for name in figures:
        figure = tmp_path / results[name]["figure"]
        assert figure == tmp_path / f"{name}.png"
        assert figure.exists() and figure.stat().st_size > 1000, name

    random_variables = results["random_variables"]
    assert random_variables["chi2_passed"], random_variables
    counts = np.asarray(random_variables["discrete_frequencies"]) * random_variables["num_samples"]
    expected = np.asarray(random_variables["discrete_pmf"]) * random_variables["num_samples"]
    assert stats.chisquare(np.rint(counts), expected).pvalue > 1e-3, (counts, expected)

    secondary = results["estimators"]
    budgets = np.asarray(secondary["budgets"])
    rmse = np.asarray(secondary["rmse"])
    replicates = secondary["num_replicates"]
    sigma = math.sqrt((math.e**2 - 1.0) / 2.0 - (math.e - 1.0) ** 2)
    assert math.isclose(secondary["sigma"], sigma, rel_tol=1e-12)
    level = 1.0 - (1.0 - 1e-3) ** (1.0 / budgets.size)
    low, high = stats.chi2.ppf([level / 2.0, 1.0 - level / 2.0], replicates)
    statistic = replicates * (rmse / (sigma / np.sqrt(budgets))) ** 2
    assert np.all((statistic > low) & (statistic < high)), (statistic, low, high)

    samplers = results["importance_sampling"]["samplers"]
    uniform = samplers["uniform"]["sigma"]
    matched = samplers["Normal(0.7, 0.1): p close to f / I"]["sigma"]
    assert matched < 0.1 * uniform, samplers

    tree = results["distribution_ray_tracing"]
    assert tree["measured"] is None  # the fast run skips the furnace renders
    expected = np.asarray(tree["expected"])
    assert expected[0] == 1.875 and np.all(np.diff(expected) <= 0), expected  # Le (1 - a^4)/(1 - a)
    for sizes in tree["tree_dimension"].values():
        assert np.all(np.diff(sizes) > 0), sizes
    assert tree["tree_dimension"]["4"][-1] > 100 * tree["path_dimension"][-1]

    roulette = results["russian_roulette"]
    truth = math.e - 1.0
    for row in roulette["roulette"]:
        assert abs(row["mean"] - truth) < 4.0 * row["standard_error"], row
    furnace = roulette["furnace"]
    assert abs(furnace["mean"] - furnace["exact_at_max_depth"]) < 4.0 * furnace["standard_error"]

    stability = results["stability"]
    assert max(stability["integrate_relative_error"]) < 1e-6, stability
    assert stability["naive_relative_error"][-1] > 1e-3, stability
    assert stability["cone_stable_max_relative_error"] < 1e-6, stability
