"""Tests for jaxmc.distributions: goodness of fit, normalisation, inverses, gradients, errors."""

import zlib

import equinox as eqx
import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import optimistix as optx
import pytest
import scipy.stats
from jax.scipy.special import betainc, ndtr, ndtri
from jax.scipy.stats import beta as jax_beta
from jax.scipy.stats import norm as jax_norm

from jaxmc import distributions as dist
from jaxmc import testing
from jaxmc._distributions._base import check_uniforms

NUM_SAMPLES = 100_000


def _unit(v):
    v = np.asarray(v, float)
    return tuple(v / np.linalg.norm(v))


def _hemisphere(tau):
    return testing.SphericalDomain(upper_only=True, concentration=tau)


# name -> (factory, chi-square domain, bins). Built lazily so each test can pick its dtype.
CASES = {
    "box_2d": (lambda: dist.UniformBox([-1.0, 0.5], [2.0, 3.0]), ((-1, 0.5), (2, 3)), None),
    "box_1d": (lambda: dist.UniformBox([0.2], [0.7]), ((0.0,), (1.0,)), 50),
    "disk": (lambda: dist.UniformDisk(), ((-1, -1), (1, 1)), None),
    "triangle": (
        lambda: dist.UniformTriangle([0.0, 0.0], [1.0, 0.2], [0.3, 1.0]),
        ((0, 0), (1, 1)),
        None,
    ),
    "parallelogram": (
        lambda: dist.UniformParallelogram([0.1, 0.1], [0.5, 0.1], [0.2, 0.6]),
        ((0, 0), (1, 1)),
        None,
    ),
    "sphere": (lambda: dist.UniformSphere(), "sphere", None),
    "hemisphere": (lambda: dist.UniformHemisphere(), "hemisphere", None),
    "cosine_hemisphere": (lambda: dist.CosineHemisphere(), "hemisphere", None),
    # cos_cutoff = 0.5 falls on a polar bin edge of the 32 bins in cos(theta) on [-1, 1].
    "cone": (lambda: dist.UniformCone(0.5), "sphere", None),
    # The binning is uniform in (t / (t + tau)) / (1 / (1 + tau)), t = 1 - cos(theta); with
    # tau = t_max / (1 - 2 t_max) the rim t_max = 1e-3 sits on the middle polar bin edge.
    "small_cone": (
        lambda: dist.UniformCone(one_minus_cos_cutoff=1e-3),
        _hemisphere(1e-3 / (1 - 2e-3)),
        None,
    ),
    "normal_2d": (
        lambda: dist.Normal([0.5, -1.0], [0.7, 2.0]),
        ((0.5 - 6 * 0.7, -1 - 6 * 2.0), (0.5 + 6 * 0.7, -1 + 6 * 2.0)),
        None,
    ),
    "normal_1d": (lambda: dist.Normal([1.0], 0.5), ((1 - 3.0,), (1 + 3.0,)), None),
    "exponential": (lambda: dist.Exponential(1.5), ((0.0,), (20 / 1.5,)), None),
    "power_cosine": (lambda: dist.PowerCosineLobe.from_exponent(20.0), _hemisphere(1 / 20), None),
    "ggx": (lambda: dist.GGX(0.3), _hemisphere(0.09), None),
    "ggx_anisotropic": (lambda: dist.GGX(jnp.array([0.2, 0.5])), _hemisphere(0.1), None),
    "ggx_visible": (
        lambda: dist.GGXVisibleNormals(0.4, _unit([0.6, 0.0, 0.8])),
        _hemisphere(0.16),
        None,
    ),
    "piecewise_1d": (
        lambda: dist.PiecewiseConstant1D([1.0, 0.0, 3.0, 2.0, 0.5], -1.0, 2.0),
        ((-1.0,), (2.0,)),
        60,
    ),
    "piecewise_2d": (
        lambda: dist.PiecewiseConstant2D(
            [[1.0, 0.0, 2.0, 1.0], [0.0, 0.0, 0.0, 0.0], [3.0, 0.5, 0.0, 1.0]], ((0, -1), (2, 1))
        ),
        ((0, -1), (2, 1)),
        (30, 32),
    ),
    "mixture_sphere": (
        lambda: dist.Mixture(
            [
                dist.UniformSphere(),
                dist.PowerCosineLobe.from_exponent(5.0),
                dist.CosineHemisphere(),
            ],
            [1.0, 2.0, 1.0],
        ),
        "sphere",
        None,
    ),
    "mixture_line": (
        lambda: dist.Mixture(
            [dist.Exponential(2.0), dist.PiecewiseConstant1D([0.0, 1.0, 1.0, 0.0], 0.0, 8.0)],
            [0.3, 0.7],
        ),
        ((0.0,), (16.0,)),
        64,
    ),
    "inverse_cdf_beta_bisection": (
        lambda: dist.InverseCDF(
            lambda x: betainc(2.0, 5.0, x), lambda x: jax_beta.pdf(x, 2.0, 5.0), 0.0, 1.0
        ),
        "interval",
        None,
    ),
    "inverse_cdf_truncated_normal_newton": (
        lambda: dist.InverseCDF(ndtr, jax_norm.pdf, -1.0, 2.0, method="newton"),
        ((-1.0,), (2.0,)),
        None,
    ),
}

SIGNIFICANCE = testing.sidak_significance(0.01, len(CASES) + 3)  # + the discrete tests


def jit_vmap(function, *args):
    """jit(vmap(function)): eager vmap would compile every primitive separately (slow)."""
    return jax.jit(jax.vmap(function, *args))


def _uniforms(key, distribution, num=NUM_SAMPLES, dtype=None):
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    return jax.random.uniform(key, (num, distribution.dimension), dtype)


def _sample(distribution, u):
    return jax.jit(jax.vmap(distribution.sample))(u)


# Bisection over many samples is run-time bound: 27 s at LLVM -O0, 5.5 s at the default level.
_RUN_TIME_BOUND = {"inverse_cdf_beta_bisection"}


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(name, marks=pytest.mark.full_opt) if name in _RUN_TIME_BOUND else name
        for name in sorted(CASES)
    ],
)
def test_chi_square_goodness_of_fit(name, key):
    factory, domain, bins = CASES[name]
    distribution = factory()
    samples = _sample(
        distribution,
        _uniforms(jax.random.fold_in(key, zlib.crc32(name.encode()) % 1000), distribution),
    )
    result = testing.chi2_test(
        samples, distribution.pdf, domain, bins=bins, significance=SIGNIFICANCE
    )
    assert result.passed, result.message
    assert abs(result.pdf_integral - 1.0) < 1e-3  # the pdf integrates to 1 over the domain


@pytest.mark.parametrize("name", sorted(CASES))
def test_sample_and_pdf_consistent_across_eager_jit_vmap(name, key):
    distribution = CASES[name][0]()
    u = _uniforms(key, distribution, num=256)

    def both_ways(row):  # one compilation for the three functions
        sample = distribution.sample(row)
        return distribution.sample_and_pdf(row), sample, distribution.pdf(sample)

    (samples, densities), plain_samples, plain_densities = jit_vmap(both_ways)(u)
    np.testing.assert_allclose(samples, plain_samples, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(densities, plain_densities, rtol=1e-5)
    assert np.all(np.asarray(densities) > 0), "a sample with zero density"
    # One sample at a time (a Mixture then runs only the chosen branch of its switch): eagerly,
    # except for the root finds, whose op-by-op dispatch takes seconds; those run jitted.
    single = distribution.sample_and_pdf
    if isinstance(distribution, dist.InverseCDF):
        single = jax.jit(lambda row: distribution.sample_and_pdf(row))
    eager_sample, eager_density = single(u[0])
    # A root find stops within its tolerance (`InverseCDF`: the residual test, 16 x 8 eps
    # relative to u / density + 1, ~3e-5 here), and the batched and the single program round
    # `betainc` differently, so they may stop at different points inside it.
    sample_atol = 3e-5 if isinstance(distribution, dist.InverseCDF) else 1e-7
    np.testing.assert_allclose(eager_sample, samples[0], rtol=1e-6, atol=sample_atol)
    # The density belongs to the point the single program found.
    reference = samples[0] if sample_atol < 1e-6 else eager_sample
    reference_density = densities[0] if sample_atol < 1e-6 else distribution.pdf(reference)
    np.testing.assert_allclose(eager_density, reference_density, rtol=1e-5)
    np.testing.assert_allclose(distribution.pdf(eager_sample), reference_density, rtol=1e-5)


INVERTIBLE = [name for name in sorted(CASES) if hasattr(CASES[name][0](), "inverse")]
# Round-trip tolerance per dtype: a few hundred eps covers the warps' trigonometry.
ROUND_TRIP_TOLERANCE = {jnp.float32: 2e-4, jnp.float64: 1e-9}


@pytest.mark.parametrize("name", INVERTIBLE)
def test_inverse_round_trip(name, key, dtype):
    distribution = CASES[name][0]()
    u = jax.random.uniform(key, (64, distribution.dimension), dtype, minval=0.01, maxval=0.99)
    samples, recovered = jit_vmap(
        lambda row: (distribution.sample(row), distribution.inverse(distribution.sample(row)))
    )(u)
    assert samples.dtype == dtype and recovered.dtype == dtype  # float64 is kept under x64
    np.testing.assert_allclose(recovered, u, atol=ROUND_TRIP_TOLERANCE[dtype])


# --- Discrete distributions ---------------------------------------------------------------------

WEIGHTS = np.array([0.5, 0.0, 2.0, 1.0, 0.0, 0.1, 3.0, 0.0])


def _frequency_test(samples, weights):
    counts = np.bincount(np.asarray(samples), minlength=len(weights))
    assert counts.shape == (len(weights),), "an index outside 0..n-1 was sampled"
    assert np.all(counts[weights == 0] == 0), "a zero-weight entry was sampled"
    positive = weights > 0
    expected = weights[positive] / weights.sum() * len(samples)
    p_value = scipy.stats.chisquare(counts[positive], expected).pvalue
    assert p_value > SIGNIFICANCE, p_value


@pytest.mark.parametrize("cls", [dist.Discrete, dist.AliasTable])
def test_discrete_frequencies_match_weights(cls, key):
    distribution = cls(WEIGHTS)
    samples = _sample(distribution, _uniforms(key, distribution))
    assert samples.dtype == jnp.int32
    _frequency_test(samples, WEIGHTS)
    pmf = jit_vmap(distribution.pdf)(jnp.arange(len(WEIGHTS)))
    np.testing.assert_allclose(pmf, WEIGHTS / WEIGHTS.sum(), rtol=1e-6)
    np.testing.assert_allclose(jnp.sum(pmf), 1.0, rtol=1e-6)
    assert distribution.pdf(jnp.int32(-1)) == 0 and distribution.pdf(jnp.int32(8)) == 0


@pytest.mark.parametrize("cls", [dist.Discrete, dist.AliasTable])
def test_zero_weights_never_sampled_at_the_edges(cls, dtype):
    weights = jnp.array([0.0, 1.0, 0.0, 2.0, 0.0, 0.0], dtype)
    distribution = cls(weights)
    below_one = 1.0 - jnp.finfo(dtype).epsneg
    edges = jnp.array([0.0, 1 / 3, 1 / 3 - jnp.finfo(dtype).eps, 0.5, 5 / 6, below_one], dtype)
    indices = np.asarray(jit_vmap(distribution.sample)(edges[:, None]))
    assert np.all(np.isin(indices, [1, 3])), indices
    if cls is dist.Discrete:  # CDF inversion is monotone in u
        assert indices[-1] == 3 and indices[0] == 1


def test_sample_reuse_gives_independent_uniform(key):
    distribution = dist.Discrete(WEIGHTS)
    u = jax.random.uniform(key, (NUM_SAMPLES,))
    indices, remapped = jax.jit(jax.vmap(distribution.sample_reuse))(u)
    np.testing.assert_array_equal(indices, jit_vmap(distribution.sample)(u[:, None]))
    assert float(jnp.min(remapped)) >= 0 and float(jnp.max(remapped)) < 1
    # Within each chosen entry the remapped uniform is uniform on [0, 1).
    for index in np.nonzero(WEIGHTS)[0]:
        values = np.asarray(remapped[indices == index])
        p_value = scipy.stats.kstest(values, "uniform").pvalue
        assert p_value > SIGNIFICANCE / 5, (index, p_value)


def test_discrete_pmf_gradient_and_jit():
    weights = jnp.array([1.0, 2.0, 0.0, 5.0])
    gradient = jax.grad(lambda w: dist.Discrete(w).pdf(jnp.int32(1)))(weights)
    total = weights.sum()
    expected = -weights[1] / total**2 + jnp.array([0.0, 1.0, 0.0, 0.0]) / total
    np.testing.assert_allclose(gradient, expected, rtol=1e-6)
    jitted = jax.jit(lambda w, u: dist.Discrete(w).sample(u))(weights, jnp.array([0.2]))
    assert int(jitted) == int(dist.Discrete(weights).sample(jnp.array([0.2])))


@pytest.mark.parametrize("bad", [[1.0, -0.5, 2.0], [1.0, float("nan")], [0.0, 0.0], []])
@pytest.mark.parametrize("cls", [dist.Discrete, dist.AliasTable, dist.PiecewiseConstant1D])
def test_bad_weights_raise(cls, bad):
    with pytest.raises(ValueError):
        cls(jnp.asarray(bad, jnp.float32))


def test_bad_weights_raise_under_jit():
    sample = jax.jit(lambda w: dist.Discrete(w).sample(jnp.array([0.5])))
    assert int(sample(jnp.array([1.0, 1.0]))) == 1
    with pytest.raises(Exception, match="non-negative"):
        jax.block_until_ready(sample(jnp.array([1.0, -1.0])))
    with pytest.raises(ValueError, match="concrete"):
        jax.jit(lambda w: dist.AliasTable(w).sample(jnp.array([0.5])))(jnp.ones(3))


# --- Tabulated distributions ---------------------------------------------------------------------


def test_piecewise_1d_against_closed_form(dtype):
    values = jnp.array([1.0, 0.0, 3.0], dtype)
    distribution = dist.PiecewiseConstant1D(values, 1.0, 4.0)
    np.testing.assert_allclose(distribution.integral, 4.0)
    # CDF: 1/4 over [1, 2), flat over [2, 3), 3/4 over [3, 4].
    u = jnp.array([[0.0], [0.125], [0.25], [0.625]], dtype)
    np.testing.assert_allclose(jit_vmap(distribution.sample)(u), [1.0, 1.5, 3.0, 3.5], rtol=1e-6)
    np.testing.assert_allclose(distribution.pdf(jnp.asarray(3.5, dtype)), 0.75)
    assert distribution.pdf(jnp.asarray(2.5, dtype)) == 0
    assert (
        distribution.pdf(jnp.asarray(0.5, dtype)) == 0
        and distribution.pdf(jnp.asarray(4.5, dtype)) == 0
    )


def test_piecewise_2d_coordinates_follow_value_axes():
    # All mass in row 2 of 3 (x[0] in [2/3, 1]) and column 0 of 2 (x[1] in [0, 1/2]).
    values = jnp.zeros((3, 2)).at[2, 0].set(1.0)
    distribution = dist.PiecewiseConstant2D(values)
    samples = jit_vmap(distribution.sample)(jax.random.uniform(jax.random.key(3), (1000, 2)))
    assert np.all((samples[:, 0] >= 2 / 3 - 1e-6) & (samples[:, 1] <= 0.5 + 1e-6))
    np.testing.assert_allclose(distribution.pdf(jnp.array([0.8, 0.25])), 6.0, rtol=1e-6)
    # u[0] drives the marginal: increasing u[0] moves x[0] monotonically.
    uniform = dist.PiecewiseConstant2D(jnp.ones((4, 4)))
    np.testing.assert_allclose(uniform.sample(jnp.array([0.3, 0.9])), [0.3, 0.9], rtol=1e-6)


def test_piecewise_gradients_match_finite_differences():
    with jax.enable_x64(True):
        values = jnp.array([1.0, 0.5, 3.0, 2.0])
        x = jnp.asarray(0.6)
        u = jnp.array([0.55])

        def pdf_value(v):
            return dist.PiecewiseConstant1D(v, 0.0, 2.0).pdf(x)

        def sample_value(v):
            return dist.PiecewiseConstant1D(v, 0.0, 2.0).sample(u)

        for function in (jax.jit(pdf_value), jax.jit(sample_value)):
            gradient = jax.grad(function)(values)
            step = 1e-6
            finite = [
                (function(values.at[i].add(step)) - function(values.at[i].add(-step))) / (2 * step)
                for i in range(4)
            ]
            np.testing.assert_allclose(gradient, finite, rtol=1e-6, atol=1e-9)


# --- Mixtures ------------------------------------------------------------------------------------


def test_mixture_pdf_is_weighted_sum(key):
    components = [dist.UniformSphere(), dist.PowerCosineLobe.from_exponent(5.0), dist.GGX(0.5)]
    mixture = dist.Mixture(components, [1.0, 2.0, 1.0])
    assert mixture.dimension == 2 and mixture.measure == "solid_angle"
    directions = jit_vmap(dist.UniformSphere().sample)(jax.random.uniform(key, (64, 2)))
    expected = sum(
        w * jit_vmap(c.pdf)(directions) for w, c in zip([0.25, 0.5, 0.25], components, strict=True)
    )
    np.testing.assert_allclose(jit_vmap(mixture.pdf)(directions), expected, rtol=1e-6)
    gradient = jax.grad(lambda w: dist.Mixture(components, w).pdf(directions[0]))(jnp.ones(3))
    densities = jnp.stack([c.pdf(directions[0]) for c in components])
    np.testing.assert_allclose(gradient, (densities - densities.mean()) / 3, rtol=1e-5, atol=1e-7)


def test_mixture_rejects_mismatches():
    with pytest.raises(ValueError, match="measure"):
        dist.Mixture([dist.UniformSphere(), dist.UniformDisk()], [1.0, 1.0])
    with pytest.raises(ValueError, match="shape"):
        dist.Mixture([dist.UniformBox([0.0], [1.0]), dist.Exponential(1.0)], [1.0, 1.0])
    with pytest.raises(ValueError, match="weights"):
        dist.Mixture([dist.UniformSphere()], [1.0, 1.0])
    with pytest.raises(ValueError):
        dist.Mixture([], [])


def test_mixture_reuses_first_uniform():
    box = dist.UniformBox([0.0, 0.0], [1.0, 1.0])
    mixture = dist.Mixture([box, dist.UniformBox([2.0, 0.0], [3.0, 1.0])], [1.0, 1.0])
    # u[0] = 0.25 picks the first box and is remapped to 0.5; u[1] passes through.
    np.testing.assert_allclose(mixture.sample(jnp.array([0.25, 0.7])), [0.5, 0.7], rtol=1e-6)
    np.testing.assert_allclose(mixture.sample(jnp.array([0.75, 0.7])), [2.5, 0.7], rtol=1e-6)


# --- Inverse CDF by root finding -----------------------------------------------------------------


@pytest.mark.parametrize("method", ["bisection", "newton"])
def test_inverse_cdf_against_closed_form(method, dtype, key):
    distribution = dist.InverseCDF(lambda x: x**3, lambda x: 3 * x**2, 0.0, 1.0, method=method)
    u = jax.random.uniform(key, (2000, 1), dtype)
    samples = jax.jit(jax.vmap(distribution.sample))(u)
    assert samples.dtype == dtype
    exact = u[:, 0] ** (1 / 3)
    eps = float(jnp.finfo(dtype).eps)
    # Default tolerance 8 eps (u / density + 1) in x plus 8 eps relative, both ends of bisection.
    bound = 8 * eps * (u[:, 0] / (3 * exact**2 + 1e-30) + 1) + 16 * eps * exact + 2 * eps
    assert np.all(np.abs(samples - exact) <= bound), np.max(np.abs(samples - exact) / bound)


@pytest.mark.parametrize("method", ["bisection", "newton"])
def test_inverse_cdf_beta_and_truncated_normal_float64(method, key):
    with jax.enable_x64(True):
        u = jax.random.uniform(key, (200, 1), jnp.float64)
        beta = dist.InverseCDF(
            lambda x: betainc(2.0, 5.0, x),
            lambda x: jax_beta.pdf(x, 2.0, 5.0),
            0.0,
            1.0,
            method=method,
        )
        samples = jax.jit(jax.vmap(beta.sample))(u)
        np.testing.assert_allclose(
            samples, scipy.stats.beta.ppf(np.asarray(u[:, 0]), 2, 5), rtol=1e-9, atol=1e-12
        )
        truncated = dist.InverseCDF(ndtr, jax_norm.pdf, -1.0, 2.0, method=method)
        samples = jax.jit(jax.vmap(truncated.sample))(u)
        exact = ndtri(ndtr(-1.0) + u[:, 0] * (ndtr(2.0) - ndtr(-1.0)))
        np.testing.assert_allclose(samples, exact, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(
            jit_vmap(truncated.pdf)(samples), jax_norm.pdf(samples) / (ndtr(2.0) - ndtr(-1.0))
        )
        assert truncated.pdf(jnp.asarray(2.5)) == 0 and truncated.pdf(jnp.asarray(-1.5)) == 0


@pytest.mark.parametrize("method", ["bisection", "newton"])
def test_inverse_cdf_failure_is_visible(method):
    distribution = dist.InverseCDF(ndtr, jax_norm.pdf, -3.0, 3.0, method=method, max_steps=1)
    u = jnp.array([[0.3], [0.7]])
    solutions = jit_vmap(distribution.solve)(u)
    failed = jax.vmap(lambda result: result != optx.RESULTS.successful)(solutions.result)
    assert bool(jnp.any(failed))
    with pytest.raises(Exception, match="root find"):
        jax.block_until_ready(jax.jit(jax.vmap(distribution.sample))(u))


def _flat_stretch_cdf(x):
    """Density 1/0.7 on [0, 0.3] ∪ [0.6, 1] and 0 on (0.3, 0.6): the CDF is flat on the gap."""
    return (jnp.clip(x, 0.0, 0.3) + jnp.clip(x - 0.6, 0.0, 0.4)) / 0.7


def _flat_stretch_pdf(x):
    return jnp.where((x <= 0.3) | (x >= 0.6), 1.0 / 0.7, 0.0).astype(x.dtype)


def _flat_stretch_inverse(u):
    """The exact inverse: x = 0.7 u below the flat level 3/7, 0.6 + 0.7 (u - 3/7) above it."""
    return np.where(u < 0.3 / 0.7, 0.7 * u, 0.6 + 0.7 * (u - 0.3 / 0.7))


def _x_tolerance(distribution, u, x):
    """The documented bound on |x - root|: the step test `atol + rtol |x|`, with the default
    `atol = 8 eps (u / mean density of the table bracket + max(|low|, |high|))`, plus 2 eps for
    rounding x (the bracket's mean density is recomputed from the table, as `solve` does)."""
    eps = float(jnp.finfo(distribution.low.dtype).eps)
    grid, table = np.asarray(distribution.grid), np.asarray(distribution.table)
    upper = np.clip(np.searchsorted(table, np.asarray(u), side="right"), 1, len(grid) - 1)
    mean_density = (table[upper] - table[upper - 1]) / (grid[upper] - grid[upper - 1])
    scale = max(abs(float(distribution.low)), abs(float(distribution.high)))
    atol = 8 * eps * (np.asarray(u) / mean_density + scale)
    return atol + distribution.rtol * np.abs(np.asarray(x)) + 2 * eps


@pytest.mark.parametrize("method", ["bisection", "newton"])
def test_inverse_cdf_flat_stretch(method, dtype, key):
    distribution = dist.InverseCDF(
        _flat_stretch_cdf,
        _flat_stretch_pdf,
        jnp.asarray(0.0, dtype),
        jnp.asarray(1.0, dtype),
        method=method,
    )
    eps = float(jnp.finfo(dtype).eps)
    level = 0.3 / 0.7
    # Besides 2048 random u: a sweep of the table bracket [76/255, 77/255] that straddles the kink
    # at 0.3, where the interpolated guess lands in the gap for u > 0.4272 (F' = 0 there: plain
    # Newton cannot move and failed), then u = 0, u just above 0, u -> 1 and the flat level.
    straddle = np.linspace(0.2980392 / 0.7, level, 64, endpoint=False)
    ends = [0.0, 0.5 * eps, 1.0 - eps, level, level - 64 * eps, level + 64 * eps]
    u = jnp.concatenate(
        [jax.random.uniform(key, (2048,), dtype), jnp.asarray(np.r_[straddle, ends], dtype)]
    )
    solutions = jit_vmap(lambda v: distribution.solve(v[None]))(u)
    assert bool(jnp.all(solutions.result == optx.RESULTS.successful))
    x = jax.block_until_ready(jit_vmap(lambda v: distribution.sample(v[None]))(u))
    np.testing.assert_array_equal(x, solutions.value)
    assert x.dtype == dtype
    assert bool(jnp.all(jnp.isfinite(x) & (x >= 0.0) & (x <= 1.0)))
    assert float(x[-6]) == 0.0  # u = 0 gives low exactly
    # The largest density is 1/0.7, so |CDF(x) - u| <= |x - root| / 0.7 (+ rounding of F).
    cdf_error = np.abs(np.asarray(jax.vmap(distribution.normalized_cdf)(x) - u))
    assert np.all(cdf_error <= _x_tolerance(distribution, u, x) / 0.7 + 2 * eps)
    away = np.abs(np.asarray(u) - level) > 32 * eps
    exact = _flat_stretch_inverse(np.asarray(u, np.float64))
    error = np.abs(np.asarray(x, np.float64) - exact)
    assert np.all(error[away] <= _x_tolerance(distribution, u, x)[away])
    # Off the flat level the root is unique and outside the gap, and so is every sample: the
    # density is positive there. At u = 3/7 exactly every x in [0.3, 0.6] is a root.
    assert bool(jnp.all(jax.vmap(distribution.pdf)(x[away]) > 0))
    assert 0.3 - 32 * eps <= float(x[-3]) <= 0.6 + 32 * eps


def _comb_cdf(x):
    """Density 2 on the ten teeth [k/10, k/10 + 1/20], 0 between them: nine interior flat stretches
    and one at the top, so many table brackets straddle a kink at assorted fractions."""
    starts = jnp.arange(10, dtype=x.dtype) / 10
    return jnp.sum(2 * jnp.clip(x - starts, 0.0, 0.05))


def _comb_pdf(x):
    tooth = jnp.mod(10 * x, 1.0) <= 0.5
    return jnp.where(tooth, 2.0, 0.0).astype(x.dtype)


@pytest.mark.parametrize("method", ["bisection", "newton"])
def test_inverse_cdf_many_flat_stretches(method, dtype, key):
    distribution = dist.InverseCDF(
        _comb_cdf, _comb_pdf, jnp.asarray(0.0, dtype), jnp.asarray(1.0, dtype), method=method
    )
    u = jax.random.uniform(key, (2048,), dtype)
    solutions = jit_vmap(lambda v: distribution.solve(v[None]))(u)
    assert bool(jnp.all(solutions.result == optx.RESULTS.successful))
    x = np.asarray(jit_vmap(lambda v: distribution.sample(v[None]))(u), np.float64)
    u64 = np.asarray(u, np.float64)
    tooth = np.floor(10 * u64)
    exact = tooth / 10 + (10 * u64 - tooth) / 20
    # exact is on a tooth, so this also keeps x out of the flat stretches (up to the tolerance).
    assert np.all(np.abs(x - exact) <= _x_tolerance(distribution, u, x))


class _PowerCDF(eqx.Module):
    exponent: jax.Array

    def __call__(self, x):
        return x**self.exponent


def test_inverse_cdf_sample_gradient_by_implicit_function():
    with jax.enable_x64(True):
        u = jnp.array([0.3])

        def sample(exponent, method):
            cdf = _PowerCDF(exponent)
            pdf = lambda x: exponent * x ** (exponent - 1)
            return dist.InverseCDF(cdf, pdf, 0.0, 1.0, method=method).sample(u)

        a = jnp.asarray(2.5)
        exact = -jnp.log(u[0]) / a**2 * u[0] ** (1 / a)
        for method in ("bisection", "newton"):
            np.testing.assert_allclose(jax.grad(sample)(a, method), exact, rtol=1e-8)


def test_inverse_cdf_bad_input():
    with pytest.raises(ValueError, match="cdf"):
        dist.InverseCDF(lambda x: -x, lambda x: -jnp.ones_like(x), 0.0, 1.0)
    with pytest.raises(ValueError, match="nondecreasing"):
        dist.InverseCDF(
            lambda x: x + 0.3 * jnp.sin(12 * x), lambda x: 1 + 3.6 * jnp.cos(12 * x), 0.0, 1.0
        )
    with pytest.raises(ValueError, match="method"):
        dist.InverseCDF(lambda x: x, jnp.ones_like, 0.0, 1.0, method="secant")
    with pytest.raises(ValueError, match="low < high"):
        dist.InverseCDF(lambda x: x, jnp.ones_like, 1.0, 0.0)


# --- Parametric lobes and gradients ------------------------------------------------------------


def test_power_cosine_gradients_match_finite_differences():
    with jax.enable_x64(True):
        log_exponent = jnp.asarray(np.log(8.0))
        direction = jnp.asarray(_unit([0.3, -0.2, 0.9]))

        @jax.jit
        def pdf_value(theta):
            return dist.PowerCosineLobe(theta).pdf(direction)

        step = 1e-6
        finite = (pdf_value(log_exponent + step) - pdf_value(log_exponent - step)) / (2 * step)
        np.testing.assert_allclose(jax.grad(pdf_value)(log_exponent), finite, rtol=1e-7)

        # Reparameterised d/dtheta E[cos theta] with common random numbers vs closed form:
        # E[cos theta] = (n + 1) / (n + 2), so d/dtheta = n / (n + 2)^2 with n = e^theta.
        u = jax.random.uniform(jax.random.key(7), (200_000, 2), jnp.float64)

        @jax.jit
        def mean_cosine(theta):
            return jnp.mean(jax.vmap(dist.PowerCosineLobe(theta).sample)(u)[:, 2])

        gradients = jit_vmap(
            jax.grad(lambda theta, uu: dist.PowerCosineLobe(theta).sample(uu)[2]), (None, 0)
        )(log_exponent, u)
        n = 8.0
        standard_error = float(jnp.std(gradients) / np.sqrt(len(u)))
        assert abs(float(jnp.mean(gradients)) - n / (n + 2) ** 2) < 5 * standard_error
        finite = (mean_cosine(log_exponent + step) - mean_cosine(log_exponent - step)) / (2 * step)
        np.testing.assert_allclose(jax.grad(mean_cosine)(log_exponent), finite, rtol=1e-6)


def test_normal_gradients_match_finite_differences():
    with jax.enable_x64(True):
        mean, scale = jnp.array([0.5, -1.0]), jnp.array([0.7, 2.0])
        x = jnp.array([0.1, 0.4])
        u = jnp.array([0.2, 0.9])
        functions = {
            "pdf": lambda m, s: dist.Normal(m, s).pdf(x),
            "sample": lambda m, s: jnp.sum(dist.Normal(m, s).sample(u) ** 2),
        }
        step = 1e-6
        for function in map(jax.jit, functions.values()):
            gradient_mean, gradient_scale = jax.grad(function, argnums=(0, 1))(mean, scale)
            for i in range(2):
                basis = jnp.zeros(2).at[i].set(step)
                finite_mean = (function(mean + basis, scale) - function(mean - basis, scale)) / (
                    2 * step
                )
                finite_scale = (function(mean, scale + basis) - function(mean, scale - basis)) / (
                    2 * step
                )
                np.testing.assert_allclose(gradient_mean[i], finite_mean, rtol=1e-7, atol=1e-10)
                np.testing.assert_allclose(gradient_scale[i], finite_scale, rtol=1e-7, atol=1e-10)


def test_grad_acts_on_the_distribution_object():
    lobe = dist.PowerCosineLobe(jnp.asarray(1.0))
    direction = jnp.asarray(_unit([0.1, 0.2, 0.9]), jnp.float32)
    gradient = jax.grad(lambda d: jnp.log(d.pdf(direction)))(lobe)
    assert isinstance(gradient, dist.PowerCosineLobe) and jnp.isfinite(gradient.log_exponent)
    ggx_gradient = jax.grad(lambda d: d.pdf(direction))(dist.GGX(jnp.asarray(0.3)))
    assert jnp.isfinite(ggx_gradient.alpha)


def test_fit_power_cosine_lobe_with_optimistix():
    # Maximum likelihood on samples from exponent 12 recovers log(12) within 5 standard errors.
    with jax.enable_x64(True):
        truth = dist.PowerCosineLobe.from_exponent(12.0)
        samples = jit_vmap(truth.sample)(
            jax.random.uniform(jax.random.key(11), (20_000, 2), jnp.float64)
        )

        def loss(lobe, directions):
            return -jnp.mean(jnp.log(jax.vmap(lobe.pdf)(directions)))

        start = dist.PowerCosineLobe(jnp.asarray(0.0))
        fitted = optx.minimise(loss, optx.BFGS(rtol=1e-8, atol=1e-8), start, args=samples).value
        # Fisher information of log n: n^2 / (n + 1)^2 per sample.
        standard_error = (13.0 / 12.0) / np.sqrt(len(samples))
        assert abs(float(fitted.log_exponent) - np.log(12.0)) < 5 * standard_error


def test_pdfs_vanish_outside_support_with_finite_gradients():
    below = jnp.array([0.0, 0.6, -0.8])
    for lobe in [dist.PowerCosineLobe(jnp.asarray(1.0)), dist.GGX(jnp.asarray(0.3))]:
        assert lobe.pdf(below) == 0
        gradient = jax.grad(lambda d: d.pdf(below))(lobe)
        assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree.leaves(gradient))
    assert dist.Exponential(1.0).pdf(jnp.asarray(-1.0)) == 0
    assert jnp.isfinite(jax.grad(lambda r: dist.Exponential(r).pdf(jnp.asarray(-1.0)))(1.0))
    assert dist.UniformBox([0.0], [1.0]).pdf(jnp.array([1.5])) == 0


# --- Structure and bad input ---------------------------------------------------------------------


def test_abstract_and_final():
    with pytest.raises(TypeError):
        dist.AbstractDistribution()
    for name in dist.__dict__:
        value = getattr(dist, name)
        if isinstance(value, type) and issubclass(value, dist.AbstractDistribution):
            if value is not dist.AbstractDistribution:
                assert getattr(value, "__final__", False), name
    for name in sorted(CASES):
        distribution = CASES[name][0]()
        assert distribution.measure in ("lebesgue", "area", "solid_angle", "counting")
        assert isinstance(distribution.dimension, int)


def test_bad_input_raises():
    # Wrong uniform shapes: the jaxtyping hook of the test run rejects them first; without it
    # the distributions' own ValueError fires (checked through the unannotated helper).
    with pytest.raises((ValueError, jaxtyping.TypeCheckError)):
        dist.CosineHemisphere().sample(jnp.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        dist.Normal([0.0, 1.0]).sample(jnp.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        check_uniforms(jnp.zeros(3), 2, "CosineHemisphere")
    with pytest.raises(ValueError):
        dist.Normal([0.0, 1.0], [1.0, -1.0])
    with pytest.raises(ValueError):
        dist.Normal(0.0)
    with pytest.raises(ValueError):
        dist.Exponential(0.0)
    with pytest.raises(ValueError):
        dist.UniformBox([0.0, 1.0], [1.0, 0.5])
    with pytest.raises(ValueError):
        dist.UniformCone(1.0)
    with pytest.raises(ValueError):
        dist.UniformCone()
    with pytest.raises(ValueError):
        dist.UniformTriangle([0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0])
    with pytest.raises(ValueError):
        dist.GGX(-0.1)
    with pytest.raises(ValueError):
        dist.GGXVisibleNormals(0.3, [0.0, 0.0, -1.0])
    with pytest.raises(ValueError):
        dist.PiecewiseConstant1D(jnp.ones((2, 2)))
    with pytest.raises(ValueError):
        dist.PiecewiseConstant1D(jnp.ones(3), 1.0, 1.0)
    with pytest.raises(ValueError):
        dist.PiecewiseConstant2D(jnp.ones(4))
    with pytest.raises(ValueError):
        dist.PiecewiseConstant2D(jnp.ones((2, 2)), ((0, 0), (1,)))
    with pytest.raises(ValueError, match="index"):
        dist.Discrete([1.0, 1.0]).pdf(jnp.asarray(0.5))


def test_three_dimensional_planar_shapes(key):
    u = jax.random.uniform(key, (512, 2))
    triangle = dist.UniformTriangle([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0])
    parallelogram = dist.UniformParallelogram([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 1.0])
    for shape, area in [(triangle, 1.5), (parallelogram, np.sqrt(2.0))]:
        samples, densities = jit_vmap(shape.sample_and_pdf)(u)
        np.testing.assert_allclose(densities, 1 / area, rtol=1e-5)
        np.testing.assert_allclose(jit_vmap(shape.inverse)(samples), u, atol=2e-4)


def test_small_cone_is_stable_in_float32(key):
    radius, distance = 1e-4, 1.0
    cone = dist.UniformCone.subtending_sphere(radius, distance)
    np.testing.assert_allclose(cone.one_minus_cos_cutoff, 0.5 * radius**2, rtol=1e-6)
    np.testing.assert_allclose(cone.solid_angle, np.pi * radius**2, rtol=1e-6)
    directions, densities = jit_vmap(cone.sample_and_pdf)(jax.random.uniform(key, (256, 2)))
    np.testing.assert_allclose(densities, 1 / (np.pi * radius**2), rtol=1e-5)


# The sample-shape convention of AbstractDistribution: one variable by construction -> (),
# a point -> (k,), whatever the value of k (a 1-D Normal or UniformBox gives (1,)).
_SCALAR_SAMPLES = {"Exponential", "InverseCDF", "PiecewiseConstant1D", "Discrete", "AliasTable"}


def _shape_cases():
    cases = [factory() for factory, _, _ in CASES.values()]
    cases += [
        dist.UniformBox([0.0], [1.0]),
        dist.Discrete([1.0, 2.0]),
        dist.AliasTable([1.0, 2.0]),
        dist.Product([dist.Exponential(1.0), dist.Normal([0.0, 1.0])]),
        dist.UniformTriangle([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
    ]
    return cases


def test_one_sample_shape_convention_for_every_distribution():
    """Every public distribution follows the documented convention: scalar samples for the
    univariate classes, `(k,)` otherwise (k from the distribution, not from a value), and `pdf`
    takes that shape to a scalar."""
    seen = set()
    for distribution in _shape_cases():
        name = type(distribution).__name__
        seen.add(name)
        u = jnp.full((distribution.dimension,), 0.3)
        sample = jax.eval_shape(distribution.sample, u)
        if name == "Mixture":  # the components' common shape
            first = distribution.components[0]
            expected = jax.eval_shape(first.sample, jnp.full((first.dimension,), 0.3)).shape
            assert sample.shape == expected, (name, sample.shape)
        elif name in _SCALAR_SAMPLES:
            assert sample.shape == (), (name, sample.shape)
        else:
            assert len(sample.shape) == 1 and sample.shape[0] >= 1, (name, sample.shape)
        if name in ("Normal", "UniformBox"):
            assert sample.shape == (distribution.dimension,), name
        density = jax.eval_shape(distribution.pdf, jnp.zeros(sample.shape, sample.dtype))
        assert density.shape == (), (name, density.shape)
    public = {name for name in dist.__all__ if name != "AbstractDistribution"}
    assert public <= seen, f"distributions without a shape case: {sorted(public - seen)}"
