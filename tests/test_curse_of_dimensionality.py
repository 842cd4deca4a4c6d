"""Tests for the left-endpoint rectangle rule and the curse-of-dimensionality example."""

import importlib.util
import math
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate as scipy_integrate
from scipy import stats

from jaxmc import quadrature

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "curse_of_dimensionality.py"


def _compiled(function, *arguments, **keywords):
    return jax.jit(lambda: function(*arguments, **keywords))()


def _slope(counts, errors):
    return np.polyfit(np.log(counts), np.log(np.abs(errors)), 1)[0]


# ------------------------------------------------------------------------------ the rule


def test_rectangle_rule_nodes_and_weights(dtype):
    low, high, n = -0.5, 2.0, 10
    nodes, weights = quadrature.rectangle_rule(n, low, high)
    assert nodes.shape == weights.shape == (n,)
    assert nodes.dtype == weights.dtype == dtype
    h = (high - low) / n
    eps = np.finfo(dtype).eps
    np.testing.assert_allclose(nodes, low + np.arange(n) * h, rtol=0, atol=4 * eps * 2.0)
    np.testing.assert_allclose(weights, np.full(n, h), rtol=4 * eps)
    # Left ends: `low` is a node exactly, `high` is not one.
    assert nodes[0] == jnp.asarray(low, dtype)
    assert float(nodes[-1]) < high
    assert quadrature.rectangle_rule(1, 0.0, 1.0)[0].tolist() == [0.0]


def test_rectangle_rule_explicit_dtype():
    with jax.enable_x64(True):
        nodes, weights = quadrature.rectangle_rule(4, 0.0, 1.0, dtype=jnp.float32)
        assert nodes.dtype == weights.dtype == jnp.float32
        assert quadrature.rectangle_rule(3)[0].dtype == jnp.float64


def test_rectangle_exact_for_constants(dtype):
    low, high = -0.5, 2.0
    for n in (1, 2, 7, 64):
        estimate = _compiled(quadrature.integrate_rectangle, lambda x: 3.0 + 0.0 * x, n, low, high)
        assert estimate.dtype == dtype
        assert abs(float(estimate) - 7.5) <= 8 * n * np.finfo(dtype).eps * 7.5


@pytest.mark.parametrize("low, high", [(0.0, 1.0), (-0.5, 2.0)])
def test_rectangle_error_on_x_is_exactly_half_h(low, high):
    """integral of x minus the left Riemann sum is (high - low)**2 / (2 n): first order."""
    with jax.enable_x64(True):
        truth = (high**2 - low**2) / 2
        for n in (1, 2, 3, 7, 16, 100, 1000):
            estimate = float(_compiled(quadrature.integrate_rectangle, lambda x: x, n, low, high))
            expected = (high - low) ** 2 / (2 * n)
            assert abs((truth - estimate) - expected) <= 1e-13 * max(1.0, abs(truth)), n


def test_rectangle_error_constant_matches_euler_maclaurin():
    """n (I - Q_n) = (f(1) - f(0)) / 2 - (f'(1) - f'(0)) / (12 n) + O(n**-3) for f = exp."""
    with jax.enable_x64(True):
        truth = math.e - 1.0
        for n in (50, 100, 200):
            estimate = float(_compiled(quadrature.integrate_rectangle, jnp.exp, n))
            predicted = (math.e - 1.0) / 2 - (math.e - 1.0) / (12 * n)
            # The next term is n * h**4 (f'''(1) - f'''(0)) / 720 = (e - 1) / (720 n**3).
            assert abs(n * (truth - estimate) - predicted) <= 2 * (math.e - 1.0) / (720 * n**3)


@pytest.mark.parametrize(
    "f, low, high, truth",
    [
        (jnp.exp, 0.0, 1.0, math.e - 1.0),
        (lambda x: jnp.sqrt(1.0 + x), 0.0, 1.0, 2.0 / 3.0 * (2.0**1.5 - 1.0)),
        (jnp.cos, -1.0, 2.0, math.sin(2.0) + math.sin(1.0)),
    ],
)
def test_rectangle_convergence_slope_1d(f, low, high, truth):
    counts = [16, 32, 64, 128, 256, 512, 1024]
    with jax.enable_x64(True):
        errors = [
            float(_compiled(quadrature.integrate_rectangle, f, n, low, high)) - truth
            for n in counts
        ]
    assert -1.05 <= _slope(counts, errors) <= -0.95, errors


def test_rectangle_is_exact_on_periodic_integrands():
    """Why the example avoids periodic integrands: the leading h (f(1) - f(0)) / 2 term
    vanishes and the left Riemann sum of a trigonometric polynomial of degree < n is exact."""
    with jax.enable_x64(True):
        for n in (4, 5, 9):
            estimate = _compiled(
                quadrature.integrate_rectangle,
                lambda x: 1.0 + 0.5 * jnp.cos(2 * jnp.pi * x + 0.3) + jnp.sin(6 * jnp.pi * x),
                n,
            )
            assert abs(float(estimate) - 1.0) < 1e-14


@pytest.mark.parametrize(
    "dimension, counts", [(2, [8, 12, 16, 24, 32, 48, 64]), (3, [6, 8, 12, 16, 24, 32])]
)
def test_rectangle_tensor_rate_is_one_over_s(dimension, counts):
    """N = n**s points: error O(N**(-1/s)); on a product integrand the product rule is the
    product of the 1-D rules."""
    rates = np.array([1.0, 0.5, -0.7])[:dimension]
    truth = float(np.prod(np.expm1(rates) / rates))
    with jax.enable_x64(True):
        rate_vector = jnp.asarray(rates)
        estimates = [
            float(
                _compiled(
                    quadrature.integrate_tensor,
                    lambda x: jnp.exp(rate_vector @ x),
                    quadrature.rectangle_rule,
                    n,
                    dimension,
                )
            )
            for n in counts
        ]
        for n, estimate in zip(counts, estimates):
            product = np.prod(
                [
                    float(
                        _compiled(quadrature.integrate_rectangle, lambda x, r=r: jnp.exp(r * x), n)
                    )
                    for r in rates
                ]
            )
            assert abs(estimate - product) <= 1e-13 * abs(product)
    totals = [n**dimension for n in counts]
    slope = _slope(totals, np.array(estimates) - truth)
    assert abs(slope + 1.0 / dimension) <= 0.05 / dimension, slope


def test_rectangle_jit_matches_eager_and_tensor_rule():
    with jax.enable_x64(True):
        eager = quadrature.integrate_rectangle(jnp.exp, 33, 0.5, 1.5)
        jitted = jax.jit(lambda low: quadrature.integrate_rectangle(jnp.exp, 33, low, 1.5))(0.5)
        assert abs(float(eager) - float(jitted)) <= 1e-15
        nodes, weights = quadrature.tensor_rule(quadrature.rectangle_rule, (2, 3), 2)
        np.testing.assert_allclose(
            nodes, [[0, 0], [0, 1 / 3], [0, 2 / 3], [0.5, 0], [0.5, 1 / 3], [0.5, 2 / 3]]
        )
        np.testing.assert_allclose(weights, np.full(6, 1 / 6))


@pytest.mark.parametrize("num_points", [0, -1, 2.0, True])
def test_rectangle_bad_num_points(num_points):
    with pytest.raises(ValueError, match="num_points"):
        quadrature.rectangle_rule(num_points)
    with pytest.raises(ValueError, match="num_points"):
        quadrature.integrate_rectangle(jnp.exp, num_points)


def test_rectangle_bad_interval_and_dtype():
    with pytest.raises(ValueError, match="low < high"):
        quadrature.rectangle_rule(4, 1.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        quadrature.integrate_rectangle(jnp.exp, 4, 0.0, jnp.inf)
    with pytest.raises(ValueError, match="floating"):
        quadrature.rectangle_rule(4, dtype=jnp.int32)


# ------------------------------------------------------------------------------ the example


@pytest.fixture(scope="module")
def example():
    name = "curse_of_dimensionality"
    spec = importlib.util.spec_from_file_location(name, EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while the file executes
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        del sys.modules[name]


def test_example_closed_forms(example):
    """The integrand's normaliser, second moment and Euler–Maclaurin constant, by scipy."""
    constants = example.factor_integrals()
    a, c = example.WIDTH, example.CENTRE

    def g(x):
        return math.exp(-((a * (x - c)) ** 2))

    z = scipy_integrate.quad(g, 0, 1, epsabs=1e-14)[0]
    z2 = scipy_integrate.quad(lambda x: g(x) ** 2, 0, 1, epsabs=1e-14)[0]
    assert abs(constants["integral"] - z) < 1e-12
    assert abs(constants["relative_variance"] - (z2 / z**2 - 1)) < 1e-11
    assert abs(constants["rectangle_constant"] - (g(1) - g(0)) / (2 * z)) < 1e-14
    # Not periodic: the first-order term the example is about is present.
    assert abs(constants["rectangle_constant"]) > 0.1


def _exact_rectangle_error(example, dimension, num_points):
    """The product rule on a product integrand is the product of the 1-D sums (float64)."""
    n = round(num_points ** (1 / dimension))
    assert n**dimension == num_points
    a, c = example.WIDTH, example.CENTRE
    one_dimensional = np.mean(np.exp(-((a * (np.arange(n) / n - c)) ** 2)))
    return abs((one_dimensional / example.factor_integrals()["integral"]) ** dimension - 1.0)


def test_example_fast_run(example, tmp_path):
    """Runs the example in --fast mode; checks its outputs and the lecture's two facts.

    Thresholds: the rectangle errors are deterministic (checked against a float64 NumPy
    product). Monte Carlo's RMSE over R runs satisfies R rmse**2 / sigma_N**2 ~ chi2(R) with
    sigma_N the exact standard deviation, so it lies in the chi-square interval below with
    probability 1 - 1e-6 per check; the rectangle errors compared with it lie outside that
    interval by construction (asserted first), so the comparisons cannot flake.
    """
    results = example.main(["--fast", "--out", str(tmp_path), "--no-progress"])
    for path in results["figures"].values():
        assert path.exists() and path.stat().st_size > 10_000
    table = results["table_path"].read_text()
    assert "| s | rect | mid | GL | MC | RQMC |" in table and "## Raw records" in table
    rows = {row["dimension"]: row for row in results["rows"]}
    assert set(rows) == set(example.FAST.dimensions) >= {1, 5}

    replicates = example.FAST.replicates
    alpha = 1e-6
    low_factor = math.sqrt(stats.chi2.ppf(alpha / 2, replicates) / replicates)
    high_factor = math.sqrt(stats.chi2.ppf(1 - alpha / 2, replicates) / replicates)
    for dimension, row in rows.items():
        rectangle = row["curves"]["rectangle"]
        for num_points, error in zip(rectangle["samples"], rectangle["error"]):
            exact = _exact_rectangle_error(example, dimension, int(num_points))
            assert abs(error - exact) <= 1e-9 * exact + 1e-14

        monte_carlo = row["curves"][example.RANDOM[0]]
        num_mc, error_mc = int(monte_carlo["samples"][-1]), monte_carlo["error"][-1]
        sigma = example.monte_carlo_rmse(dimension, num_mc)
        assert low_factor * sigma <= error_mc <= high_factor * sigma, (dimension, error_mc, sigma)

        if dimension == 1:
            # With FEWER points than MC's largest run, the rectangle rule is more accurate.
            fewer = max(n for n in rectangle["samples"] if n <= num_mc)
            rectangle_error = _exact_rectangle_error(example, 1, int(fewer))
            assert rectangle_error < low_factor * sigma
            assert rectangle_error < error_mc
        if dimension == 5:
            # With MORE points than MC's largest run, the rectangle rule is less accurate.
            more = min(n for n in rectangle["samples"] if n >= num_mc)
            rectangle_error = _exact_rectangle_error(example, 5, int(more))
            assert rectangle_error > high_factor * sigma
            assert rectangle_error > error_mc
