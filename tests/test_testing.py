"""Tests of jaxmc.testing: the chi-square test accepts correct samplers and rejects wrong ones."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

import jaxmc
from jaxmc import estimators, points, testing, warp
from jaxmc._testing import _statistics
from jaxmc._testing._chi2 import _pooled_statistic

NUM_SAMPLES = 1 << 16


def _directions(key, sample, num_samples=NUM_SAMPLES):
    u = jax.random.uniform(key, (num_samples, 2))
    return np.asarray(jax.jit(jax.vmap(sample))(u))


@pytest.fixture(scope="module")
def cosine_samples():
    return _directions(jax.random.key(7), warp.square_to_cosine_hemisphere)


def test_accepts_the_right_pdf(cosine_samples):
    result = testing.chi2_test(cosine_samples, warp.square_to_cosine_hemisphere_pdf, "hemisphere")
    assert result.passed, result.message
    assert result.p_value > 0.01
    assert result.observed.shape == (32, 64) == result.expected.shape
    assert result.observed.sum() == NUM_SAMPLES
    np.testing.assert_allclose(result.expected.sum(), NUM_SAMPLES, rtol=1e-6)
    assert result.num_outside == 0 and result.num_nonfinite == 0 and result.num_zero_pdf == 0
    assert result.message.startswith("passed: chi-square") and "\n" not in result.message
    assert bool(result) and result.check() is result


def test_rejects_uniform_samples_against_the_cosine_pdf(key):
    uniform = _directions(key, warp.square_to_uniform_hemisphere)
    result = testing.chi2_test(uniform, warp.square_to_cosine_hemisphere_pdf, "hemisphere")
    assert not result.passed and not result
    assert result.p_value < 1e-12
    assert result.message.startswith("FAILED: chi-square")
    with pytest.raises(AssertionError, match="does not match the pdf"):
        result.check()


def test_rejects_a_normalized_but_slightly_wrong_shape(cosine_samples):
    # cos^1.15 instead of cos^1: the same kind of lobe, a few percent off in places.
    wrong = lambda v: warp.square_to_power_cosine_hemisphere_pdf(v, 1.15)
    result = testing.chi2_test(cosine_samples, wrong, "hemisphere")
    assert abs(result.pdf_integral - 1.0) < 1e-4
    assert not result.passed and result.p_value < 1e-6


def test_rejects_a_pdf_off_by_a_few_percent(cosine_samples):
    scaled = lambda v: 1.03 * warp.square_to_cosine_hemisphere_pdf(v)
    result = testing.chi2_test(cosine_samples, scaled, "hemisphere")
    assert not result.passed
    assert "integrates to 1.03" in result.message
    shrunk = lambda v: 0.97 * warp.square_to_cosine_hemisphere_pdf(v)
    assert not testing.chi2_test(cosine_samples, shrunk, "hemisphere").passed


def test_reports_samples_outside_the_domain_and_nans(cosine_samples):
    samples = cosine_samples.copy()
    samples[:3, 2] *= -1.0  # below the horizon
    samples[3] = [2.0, 0.0, 0.0]  # not a unit vector
    samples[4, 0] = np.nan
    result = testing.chi2_test(samples, warp.square_to_cosine_hemisphere_pdf, "hemisphere")
    assert not result.passed
    assert result.num_outside == 4 and result.num_nonfinite == 1
    assert "outside" in result.message and "non-finite" in result.message


def test_reports_samples_where_the_pdf_has_no_mass(key):
    u = jax.random.uniform(key, (NUM_SAMPLES, 2))
    disk = np.asarray(jax.vmap(warp.square_to_uniform_disk)(u))
    right_half = lambda p: jnp.where(
        (p[0] > 0.0) & (p[0] * p[0] + p[1] * p[1] <= 1.0), 2.0 / jnp.pi, 0.0
    )
    result = testing.chi2_test(disk, right_half, ((-1.0, -1.0), (1.0, 1.0)))
    assert not result.passed and "no mass" in result.message


def test_box_domains_in_one_and_two_dimensions(key):
    u = jax.random.uniform(key, (NUM_SAMPLES,))
    normal = np.asarray(jax.vmap(warp.interval_to_std_normal)(u))
    result = testing.chi2_test(normal, warp.interval_to_std_normal_pdf, ((-6.0,), (6.0,)))
    assert result.passed, result.message
    vector_pdf = lambda x: warp.interval_to_std_normal_pdf(x[0])
    assert testing.chi2_test(normal[:, None], vector_pdf, ((-6.0,), (6.0,))).passed
    shifted = lambda x: warp.interval_to_std_normal_pdf(x - 0.05)
    assert not testing.chi2_test(normal, shifted, ((-6.0,), (6.0,))).passed
    uniform = np.asarray(u)
    assert testing.chi2_test(uniform, lambda x: jnp.ones_like(x), "interval").passed
    assert not testing.chi2_test(uniform, lambda x: 2.0 * x, "interval").passed


def test_wrong_shapes_and_bad_arguments_raise(cosine_samples):
    pdf = warp.square_to_cosine_hemisphere_pdf
    with pytest.raises(ValueError, match="shape"):
        testing.chi2_test(cosine_samples[:, :2], pdf, "hemisphere")
    with pytest.raises(ValueError, match="shape"):
        testing.chi2_test(cosine_samples, pdf, ((0.0, 0.0), (1.0, 1.0)))
    with pytest.raises(ValueError, match="shape"):
        testing.chi2_test(cosine_samples[0], pdf, "sphere")
    with pytest.raises(ValueError, match="unknown domain"):
        testing.chi2_test(cosine_samples, pdf, "torus")
    with pytest.raises(ValueError, match="high > low"):
        testing.chi2_test(cosine_samples[:, :2], pdf, ((0.0, 1.0), (1.0, 0.5)))
    with pytest.raises(ValueError, match="bins"):
        testing.chi2_test(cosine_samples, pdf, "hemisphere", bins=(4, 4, 4))
    with pytest.raises(ValueError, match="concentration"):
        testing.SphericalDomain(upper_only=True, concentration=-1.0)


def test_too_few_samples_fail_rather_than_pass(cosine_samples):
    result = testing.chi2_test(
        cosine_samples[:3], warp.square_to_cosine_hemisphere_pdf, "hemisphere"
    )
    assert not result.passed and "too few cells" in result.message


def test_survival_function_and_sidak_match_scipy():
    for statistic, dof in [(3.0, 1), (100.0, 90), (2100.0, 2047), (10.0, 30)]:
        np.testing.assert_allclose(
            testing.chi_square_survival(statistic, dof),
            scipy.stats.chi2.sf(statistic, dof),
            rtol=1e-10,
        )
    for t, dof in [(2.0, 3.0), (0.3, 31.0), (5.0, 1.3e5), (4.0, np.inf)]:
        np.testing.assert_allclose(
            _statistics.student_t_two_sided(t, dof), 2 * scipy.stats.t.sf(t, dof), rtol=1e-8
        )
    for f, d1, d2 in [(4.0, 31.0, 1.3e5), (0.25, 15.0, 240.0), (1.0, 7.0, 248.0)]:
        tail = 2 * min(scipy.stats.f.sf(f, d1, d2), scipy.stats.f.cdf(f, d1, d2))
        np.testing.assert_allclose(_statistics.f_two_sided(f, d1, d2), tail, rtol=1e-8)
    assert testing.sidak_significance(0.01, 1) == pytest.approx(0.01)
    per_test = testing.sidak_significance(0.01, 20)
    assert (1.0 - per_test) ** 20 == pytest.approx(0.99)


def test_pooling():
    observed = np.array([0.0, 2.0, 1.0, 3.0, 12.0, 8.0])
    expected = np.array([1.0, 2.0, 2.0, 2.0, 10.0, 10.0])
    statistic, cells = _pooled_statistic(observed, expected, 5.0)
    # Sorted by expected count: (1, 2, 2) pool to 5 expected; the last 2 is still below the
    # threshold, so it pools with the next cell (12 expected); the final 10 stands alone.
    pooled = (3.0 - 5.0) ** 2 / 5.0 + (15.0 - 12.0) ** 2 / 12.0 + (8.0 - 10.0) ** 2 / 10.0
    assert cells == 3
    assert statistic == pytest.approx(pooled)


def test_pdf_integral():
    result = testing.pdf_integral(warp.square_to_cosine_hemisphere_pdf, "hemisphere")
    assert abs(result.value - 1.0) < 1e-6 and result.error < 1e-4
    half = testing.pdf_integral(warp.square_to_uniform_sphere_pdf, "hemisphere")
    assert half.value == pytest.approx(0.5, abs=1e-6)
    sphere = testing.pdf_integral(warp.square_to_uniform_sphere_pdf, "sphere")
    assert sphere.value == pytest.approx(1.0, abs=1e-6)
    disk = testing.pdf_integral(warp.square_to_uniform_disk_pdf, ((-1.0, -1.0), (1.0, 1.0)))
    assert disk.value == pytest.approx(1.0, abs=2e-4)
    normal = testing.pdf_integral(warp.interval_to_std_normal_pdf, ((-6.0,), (6.0,)))
    assert normal.value == pytest.approx(1.0 - 2 * scipy.stats.norm.sf(6.0), abs=1e-6)
    # A sharp lobe needs bins concentrated at the pole.
    sharp = lambda v: warp.square_to_power_cosine_hemisphere_pdf(v, 1e4)
    focused = testing.pdf_integral(
        sharp, testing.SphericalDomain(upper_only=True, concentration=1e-4)
    )
    assert abs(focused.value - 1.0) < 1e-4


def test_round_trip_error(key):
    u = jax.random.uniform(key, (256, 2), minval=0.01, maxval=0.99)
    good = testing.round_trip_error(
        warp.square_to_cosine_hemisphere, warp.cosine_hemisphere_to_square, u
    )
    assert good < 1e-5
    wrong = testing.round_trip_error(
        warp.square_to_cosine_hemisphere, warp.uniform_hemisphere_to_square, u
    )
    assert wrong > 0.1
    with pytest.raises(ValueError, match="shape"):
        testing.round_trip_error(
            warp.square_to_cosine_hemisphere, warp.cosine_hemisphere_to_square, u[0]
        )


# ----------------------------------------------------------------------------------------------
# chi2_test: zero pdf at a sample, cell layouts, named domains, the Šidák family.


def test_chi2_fails_at_once_on_a_sample_where_the_pdf_is_zero(cosine_samples):
    # u[0] = 1 sends the cosine warp to the horizon, z = 0, where its pdf is exactly 0: one such
    # sample cannot move the histogram, but it is a sampler/pdf mismatch all the same.
    horizon = warp.square_to_cosine_hemisphere(jnp.asarray([1.0, 0.3]))
    assert float(warp.square_to_cosine_hemisphere_pdf(horizon)) == 0.0
    samples = np.concatenate([cosine_samples, np.asarray(horizon)[None]])
    result = testing.chi2_test(samples, warp.square_to_cosine_hemisphere_pdf, "hemisphere")
    assert result.p_value > 0.01  # the histogram alone would pass
    assert not result and result.num_zero_pdf == 1 and result.num_outside == 0
    assert "1 samples where the pdf is zero" in result.message


def test_spherical_cell_layouts(key):
    uniform_pdf = warp.square_to_uniform_sphere_pdf
    sphere = _directions(key, warp.square_to_uniform_sphere)
    equal_area = testing.chi2_test(sphere, uniform_pdf, "sphere")
    theta_phi = testing.chi2_test(sphere, uniform_pdf, "sphere_theta_phi")
    assert equal_area and theta_phi, (equal_area.message, theta_phi.message)
    # Equal-area cells (uniform in cos theta and phi) expect the same count everywhere.
    np.testing.assert_allclose(equal_area.expected, NUM_SAMPLES / (32 * 64), rtol=1e-6)
    # Cells uniform in theta hold solid angle (cos theta_i - cos theta_{i+1}) / 2 / 64.
    edges = np.linspace(0.0, np.pi, 33)
    rows = NUM_SAMPLES * (np.cos(edges[:-1]) - np.cos(edges[1:])) / 2.0 / 64.0
    np.testing.assert_allclose(theta_phi.expected, np.repeat(rows[:, None], 64, 1), rtol=1e-6)
    assert testing.SphericalDomain().equal_area
    assert not testing.SphericalDomain(cells="theta_phi").equal_area
    assert not testing.SphericalDomain(concentration=0.1).equal_area

    cosine = _directions(key, warp.square_to_cosine_hemisphere)
    cosine_pdf = warp.square_to_cosine_hemisphere_pdf
    assert testing.chi2_test(cosine, cosine_pdf, "hemisphere_theta_phi").passed
    uniform = _directions(key, warp.square_to_uniform_hemisphere)
    assert not testing.chi2_test(uniform, cosine_pdf, "hemisphere_theta_phi").passed
    with pytest.raises(ValueError, match="cells"):
        testing.SphericalDomain(cells="healpix")
    with pytest.raises(ValueError, match="equal_area"):
        testing.SphericalDomain(cells="theta_phi", concentration=0.1)


def test_unit_square_and_the_sidak_family(key):
    u = np.asarray(jax.random.uniform(key, (NUM_SAMPLES, 2)))
    result = testing.chi2_test(u, lambda x: jnp.ones(()), "square", num_tests=20)
    assert result.passed, result.message
    assert result.significance == pytest.approx(testing.sidak_significance(0.01, 20))
    tilted = lambda x: 2.0 * x[0]  # normalized, wrong shape
    assert not testing.chi2_test(u, tilted, "square", num_tests=20)
    with pytest.raises(ValueError, match="num_tests"):
        testing.chi2_test(u, tilted, "square", num_tests=0)


# ----------------------------------------------------------------------------------------------
# pdf_normalization and inverse_roundtrip


def test_pdf_normalization():
    good = testing.pdf_normalization(warp.square_to_cosine_hemisphere_pdf, "hemisphere")
    assert good and good.check() is good
    assert abs(good.integral - 1.0) < 1e-6 and good.error < 1e-4 and abs(good.statistic) < 1e-6
    assert good.message.startswith("passed: pdf integrates to")
    scaled = lambda v: 1.03 * warp.square_to_cosine_hemisphere_pdf(v)
    bad = testing.pdf_normalization(scaled, "hemisphere")
    assert not bad and bad.integral == pytest.approx(1.03, abs=1e-5)
    with pytest.raises(AssertionError, match=r"misses 1 by \+0.03"):
        bad.check()
    # A sphere's density over the hemisphere only: half the mass is missing.
    assert not testing.pdf_normalization(warp.square_to_uniform_sphere_pdf, "hemisphere")
    disk = ((-1.0, -1.0), (1.0, 1.0))
    assert testing.pdf_normalization(warp.square_to_uniform_disk_pdf, disk, tolerance=1e-3)
    with pytest.raises(ValueError, match="tolerance"):
        testing.pdf_normalization(warp.square_to_uniform_disk_pdf, disk, tolerance=0.0)


def test_inverse_roundtrip(key):
    good = testing.inverse_roundtrip(
        warp.square_to_cosine_hemisphere, warp.cosine_hemisphere_to_square, dimension=2
    )
    assert good and good.max_error < 1e-5 and good.worst_u.shape == (2,)
    assert good.message.startswith("passed: max |inverse(warp(u)) - u|")
    wrong = testing.inverse_roundtrip(
        warp.square_to_cosine_hemisphere, warp.uniform_hemisphere_to_square, dimension=2
    )
    assert not wrong and wrong.max_error > 0.1
    with pytest.raises(AssertionError, match="FAILED"):
        wrong.check()
    # Given u, and the same answer as round_trip_error.
    u = jax.random.uniform(key, (256, 2), minval=0.01, maxval=0.99)
    given = testing.inverse_roundtrip(
        warp.square_to_cosine_hemisphere, warp.cosine_hemisphere_to_square, u
    )
    assert given.max_error == testing.round_trip_error(
        warp.square_to_cosine_hemisphere, warp.cosine_hemisphere_to_square, u
    )
    # A NaN anywhere fails (max() would otherwise be at the mercy of NaN ordering).
    nan_inverse = lambda v: jnp.where(v[2] > 0.9, jnp.nan, warp.cosine_hemisphere_to_square(v))
    broken = testing.inverse_roundtrip(warp.square_to_cosine_hemisphere, nan_inverse, u)
    assert not broken and broken.num_nonfinite > 0 and "not finite" in broken.message
    # Drawn u is reproducible and stays off the faces by the margin.
    again = testing.inverse_roundtrip(
        warp.square_to_cosine_hemisphere, warp.cosine_hemisphere_to_square, dimension=2
    )
    assert again.max_error == good.max_error
    with pytest.raises(ValueError, match="dimension"):
        testing.inverse_roundtrip(warp.square_to_cosine_hemisphere, nan_inverse)
    with pytest.raises(ValueError, match="not both"):
        testing.inverse_roundtrip(warp.square_to_cosine_hemisphere, nan_inverse, u, key=key)


def test_inverse_roundtrip_float64():
    with jax.enable_x64(True):
        result = testing.inverse_roundtrip(
            warp.square_to_uniform_sphere, warp.uniform_sphere_to_square, dimension=2
        )
        assert result.tolerance == 1e-9
        assert result, result.message


# ----------------------------------------------------------------------------------------------
# unbiasedness


def _square_contribution(scale=1.0):
    # E[scale * u^2] = scale / 3 on [0, 1) (Lebesgue).
    return estimators.Contribution(lambda u: scale * u[0] ** 2, 1)


def _render_square(num_samples=1 << 12, scale=1.0):
    contribution = _square_contribution(scale)
    return lambda key: jaxmc.integrate(contribution, num_samples, key=key)


def _scale_deviation(estimate, factor):
    return eqx.tree_at(
        lambda e: e.standard_deviation, estimate, estimate.standard_deviation * factor
    )


def test_unbiasedness_of_one_estimate(key):
    # E[u^2] = 1/3; the same compiled from_contributions serves both estimators.
    u = jax.random.uniform(key, (1 << 16,))
    estimate = estimators.from_contributions(u**2)
    good = testing.unbiasedness(estimate, 1.0 / 3.0)
    assert good and good.check() is good
    assert good.num_replicates == 1 and np.isnan(good.honesty_p_value)
    assert good.degrees_of_freedom == (1 << 16) - 1
    expected_z = (float(estimate.mean) - 1 / 3) / float(estimate.standard_error)
    assert good.statistic == pytest.approx(expected_z, rel=1e-4)
    assert good.message.startswith("passed: mean")
    # The truth moved by 6 standard errors is rejected.
    shifted = 1.0 / 3.0 + 6.0 * float(estimate.standard_error)
    bad = testing.unbiasedness(estimate, shifted)
    assert not bad and bad.statistic == pytest.approx(expected_z - 6.0, rel=1e-4)
    assert bad.p_value < 1e-6
    with pytest.raises(AssertionError, match="off the truth"):
        bad.check()
    # A biased estimator (3% too large) is rejected.
    biased = estimators.from_contributions(1.03 * u**2)
    assert not testing.unbiasedness(biased, 1.0 / 3.0)


def test_unbiasedness_of_replicates_and_honest_error_bars(key):
    render = _render_square()
    good = testing.unbiasedness(render, 1.0 / 3.0, key=key, num_replicates=32)
    assert good, good.message
    assert good.num_replicates == 32 and good.honesty_degrees_of_freedom == (31.0, 32 * 4095.0)
    assert 0.01 < good.honesty_p_value <= 1.0 and 0.01 < good.bias_p_value <= 1.0
    # A stack of estimates (count of shape (R,)) is read as replicates, like the callable form:
    # the same keys give the same numbers as the callable run under lax.map.
    stacked = jax.jit(jax.vmap(render))(jax.random.split(key, 32))
    assert stacked.count.shape == (32,)
    from_stack = testing.unbiasedness(stacked, 1.0 / 3.0)
    assert from_stack.num_replicates == 32 and from_stack.passed
    np.testing.assert_allclose(from_stack.mean, good.mean, rtol=1e-6)
    # Halved standard deviation: the mean is fine, the error bars are not.
    halved = testing.unbiasedness(_scale_deviation(stacked, 0.5), 1.0 / 3.0)
    assert not halved and halved.honesty_statistic == pytest.approx(4.0 * good.honesty_statistic)
    assert halved.honesty_p_value < 1e-6
    with pytest.raises(AssertionError, match="standard errors do not match"):
        halved.check()
    # Overstated error bars are dishonest too (two-sided F-test).
    tripled = testing.unbiasedness(_scale_deviation(stacked, 3.0), 1.0 / 3.0)
    assert not tripled and tripled.honesty_statistic < 0.3
    # A biased estimator fails the z-test with honest error bars.
    biased = testing.unbiasedness(_render_square(scale=1.03), 1 / 3, key=key, num_replicates=32)
    assert not biased and biased.bias_p_value < 1e-6 and biased.honesty_p_value > 0.01
    # Randomised QMC: each replicate's own error comes from 16 scrambled Sobol replicates.
    sobol = lambda k: jaxmc.integrate(_square_contribution(), 1 << 12, key=k, points=points.sobol)
    assert testing.unbiasedness(sobol, 1.0 / 3.0, key=key, num_replicates=8).check()
    # A Python loop for estimators that cannot be traced.
    looped = testing.unbiasedness(render, 1.0 / 3.0, key=key, num_replicates=4, jit=False)
    assert looped.num_replicates == 4 and looped.passed


def test_unbiasedness_in_both_dtypes(key, dtype):
    contribution = estimators.Contribution(lambda u: jnp.exp(u[0]), 1)
    render = lambda k: jaxmc.integrate(contribution, 1 << 12, key=k)
    result = testing.unbiasedness(render, np.e - 1.0, key=key, num_replicates=8)
    assert result, result.message
    biased = testing.unbiasedness(render, 1.01 * (np.e - 1.0), key=key, num_replicates=8)
    assert not biased


def test_unbiasedness_channels_invalid_contributions_and_bad_input(key):
    u = jax.random.uniform(key, (1 << 14,))
    truth = np.array([1 / 2, 1 / 3, 1 / 4])
    estimate = estimators.from_contributions(jnp.stack([u, u**2, u**3], axis=1))
    result = testing.unbiasedness(estimate, truth)
    assert result and result.z.shape == (3,) and result.mean.shape == (3,)
    wrong = testing.unbiasedness(estimate, truth * np.array([1.0, 1.0, 1.03]))
    assert not wrong and "channel 2" in wrong.message
    # NaN contributions enter as 0 and are counted invalid: the check fails whatever z says.
    holes = estimators.from_contributions(jnp.where(u < 1e-3, jnp.nan, u))
    assert float(holes.num_invalid) > 0
    failed = testing.unbiasedness(holes, 0.5)
    assert not failed and "invalid contributions" in failed.message
    with pytest.raises(ValueError, match="channels"):
        testing.unbiasedness(estimate, np.ones(2))
    with pytest.raises(ValueError, match="callable"):
        testing.unbiasedness(estimate, truth, num_replicates=4)
    with pytest.raises(ValueError, match="Estimate"):
        testing.unbiasedness(lambda k: jnp.ones(()), 1.0, key=key, num_replicates=2)
    with pytest.raises(ValueError, match="num_replicates"):
        testing.unbiasedness(_render_square(), 1.0, key=key, num_replicates=0)


def test_unbiasedness_p_values_are_calibrated(key):
    # Normal contributions make both reference distributions exact: under the null hypothesis
    # the p-values of 200 independent calls are uniform (Kolmogorov-Smirnov, Šidák over 2).
    num_calls, num_replicates, num_contributions = 200, 8, 32
    values = jax.random.normal(key, (num_calls, num_replicates, num_contributions))
    stacks = jax.vmap(jax.vmap(estimators.from_contributions))(values)
    bias, honesty = [], []
    for index in range(num_calls):
        stack = jax.tree_util.tree_map(lambda leaf: leaf[index], stacks)
        result = testing.unbiasedness(stack, 0.0)
        bias.append(result.bias_p_value)
        honesty.append(result.honesty_p_value)
    # Single estimates of 4 contributions: the t reference (3 degrees of freedom) keeps the
    # z-test calibrated where a normal reference would reject far too often.
    small = jax.vmap(estimators.from_contributions)(values[:100, 0, :4])
    single = [
        testing.unbiasedness(jax.tree_util.tree_map(lambda leaf: leaf[i], small), 0.0).p_value
        for i in range(100)
    ]
    level = testing.sidak_significance(0.01, 3)
    assert scipy.stats.kstest(single, "uniform").pvalue > level
    assert scipy.stats.kstest(bias, "uniform").pvalue > level
    assert scipy.stats.kstest(honesty, "uniform").pvalue > level
    # The same statistics see a mean shifted by half a pooled standard error of one call...
    shifted = [
        testing.unbiasedness(jax.tree_util.tree_map(lambda leaf: leaf[i], stacks), 0.3).bias_p_value
        for i in range(40)
    ]
    assert scipy.stats.kstest(shifted, "uniform").pvalue < level


# ----------------------------------------------------------------------------------------------
# white furnace


def test_white_furnace_radiance():
    assert testing.white_furnace_radiance(0.5, 2.0, 3) == pytest.approx(2.0 * 1.75)
    assert testing.white_furnace_radiance(0.5, 2.0, 1) == pytest.approx(2.0)
    assert testing.white_furnace_radiance(1.0, 2.0, 7) == pytest.approx(14.0)
    assert testing.white_furnace_radiance(0.0, 2.0, 7) == pytest.approx(2.0)
    assert testing.white_furnace_radiance(0.5, 2.0, None) == pytest.approx(4.0)
    assert testing.white_furnace_radiance(0.5, 2.0, -1) == pytest.approx(4.0)
    near_one = 1.0 - 1e-12
    direct = sum(near_one**k for k in range(1000))
    assert testing.white_furnace_radiance(near_one, 1.0, 1000) == pytest.approx(direct, rel=1e-12)
    rgb = testing.white_furnace_radiance(np.array([0.2, 0.5, 1.0]), 1.0, 2)
    np.testing.assert_allclose(rgb, [1.2, 1.5, 2.0])
    for albedo, depth in [(1.0, None), (1.5, 3), (-0.1, 3), (0.5, 0), (0.5, 2.5)]:
        with pytest.raises(ValueError):
            testing.white_furnace_radiance(albedo, 1.0, depth)


def _furnace_path(albedo, emission, max_depth, survival, *, compensate=True, depths=None):
    """One path in a closed diffuse furnace, as a `Contribution` of uniforms.

    Each vertex adds the emission and continues, after Russian roulette with probability
    `survival`, along a cosine-sampled direction; its weight brdf * cos / pdf is the albedo.
    `compensate=False` forgets the 1/q of the roulette (the classic bias); `depths` traces a
    different number of vertices than the furnace claims (an off-by-one).
    """
    albedo = jnp.asarray(albedo, jnp.float32)
    emission = jnp.asarray(emission, jnp.float32)
    depths = max_depth if depths is None else depths

    def from_vertex(depth):
        if depth == depths:
            return estimators.Contribution(lambda u: emission, 2)
        rest = from_vertex(depth + 1)
        if compensate:
            rest = estimators.russian_roulette(rest, survival)
        else:
            inner = rest
            rest = estimators.Contribution(
                lambda u: jnp.where(u[-1] < survival, inner(u[:-1]), jnp.zeros_like(emission)),
                inner.dimension + 1,
            )

        def vertex(u):
            direction = warp.square_to_cosine_hemisphere(u[:2])
            density = warp.square_to_cosine_hemisphere_pdf(direction)
            positive = density > 0.0
            cosine_over_pdf = jnp.where(
                positive, direction[2] / jnp.where(positive, density, 1.0), 0.0
            )
            weight = albedo / jnp.pi * cosine_over_pdf
            return emission + weight * rest(u[2:])

        return estimators.Contribution(vertex, 2 + rest.dimension)

    path = from_vertex(1)
    return lambda key: jaxmc.integrate(path, 1 << 13, key=key)


FURNACE = dict(albedo=(0.3, 0.6, 0.9), emission=(1.0, 0.5, 0.25), max_depth=4)


def test_white_furnace_accepts_a_correct_path_tracer(key):
    render = _furnace_path(**FURNACE, survival=0.7)
    result = testing.white_furnace(render, **FURNACE, key=key, num_tests=2)
    assert result, result.message
    assert result.message.startswith("passed: white furnace")
    np.testing.assert_allclose(
        result.truth, testing.white_furnace_radiance(FURNACE["albedo"], FURNACE["emission"], 4)
    )
    # Albedo 1: every vertex adds Le, so L = Le * max_depth.
    white = dict(albedo=1.0, emission=0.5, max_depth=3)
    testing.white_furnace(
        _furnace_path(**white, survival=0.8), **white, key=key, num_tests=2
    ).check()


def test_white_furnace_rejects_biased_and_dishonest_path_tracers(key):
    forgot_weight = _furnace_path(**FURNACE, survival=0.7, compensate=False)
    result = testing.white_furnace(forgot_weight, **FURNACE, key=key)
    assert not result and result.bias_p_value < 1e-10
    with pytest.raises(AssertionError, match="white furnace.*off the truth"):
        result.check()
    one_short = _furnace_path(**FURNACE, survival=0.7, depths=3)
    assert not testing.white_furnace(one_short, **FURNACE, key=key)
    honest = _furnace_path(**FURNACE, survival=0.7)
    dishonest = lambda k: _scale_deviation(honest(k), 0.5)
    result = testing.white_furnace(dishonest, **FURNACE, key=key)
    assert not result and result.honesty_p_value < 1e-3 and result.bias_p_value > 0.01


def _lambertian_furnace(scale=1.0):
    """Direct emission 2.533 seen through a white Lambertian bounce, cosine-sampled, float32:
    every contribution is 2.533 * scale up to float32 rounding (zero variance)."""
    emission = 2.533 * scale
    sampler = jaxmc.distributions.CosineHemisphere()

    def render(key):
        u = jax.random.uniform(key, (1 << 12, 2), jnp.float32)
        x, density = jax.vmap(sampler.sample_and_pdf)(u)
        brdf_cos = jnp.float32(emission / np.pi) * jnp.maximum(x[:, 2], jnp.float32(0.0))
        return estimators.from_contributions(brdf_cos / density)

    return render


def test_zero_variance_float32_estimators_are_judged_against_rounding(key):
    """A correct zero-variance float32 furnace passes (its mean rounds to 2.5329999923706055,
    its error bars are ~1e-9, below the rounding of a float32 mean) in both checks; a bias of
    1e-3 relative, far beyond the rounding, still fails."""
    render = _lambertian_furnace()
    single = render(key)
    assert single.mean.dtype == jnp.float32
    assert float(single.standard_error) < 1e-7 and float(single.mean) != 2.533
    one = testing.unbiasedness(single, 2.533)
    assert one, one.message
    assert "rounding" in one.message and 0.0 < float(one.rounding) < 1e-5
    replicated = testing.unbiasedness(render, 2.533, key=key)
    assert replicated, replicated.message
    furnace = testing.white_furnace(render, albedo=1.0, emission=2.533, max_depth=1, key=key)
    assert furnace, furnace.message
    biased = _lambertian_furnace(scale=1.0 + 1e-3)
    assert not testing.unbiasedness(biased(key), 2.533)
    result = testing.white_furnace(biased, albedo=1.0, emission=2.533, max_depth=1, key=key)
    assert not result and result.bias_p_value < 1e-6
    with pytest.raises(AssertionError, match="off the truth"):
        result.check()


def test_rounding_allowance_does_not_hide_a_spread_of_replicate_means(key):
    """Replicates that each claim a zero error but disagree beyond rounding fail the honesty
    test: the allowance covers rounding, not dishonest error bars."""
    means = 2.533 + 1e-4 * jax.random.normal(key, (16,), jnp.float32)
    stacked = estimators.Estimate(
        mean=means,
        standard_deviation=jnp.zeros(16, jnp.float32),
        count=jnp.full(16, 4096.0, jnp.float32),
        num_samples=jnp.full(16, 4096.0, jnp.float32),
        num_invalid=jnp.zeros(16, jnp.float32),
    )
    result = testing.unbiasedness(stacked, float(jnp.mean(means)))
    assert not result and "do not match" in result.message
