"""Tests for `jaxmc.integrate`: streaming, point sets, replicates, tolerances, precision."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmc
from jaxmc import estimators as est
from jaxmc import points


def _smooth(u):
    # Smooth product integrand: each factor e^u / (e - 1) integrates to 1, so the integral is 1.
    return jnp.prod(jnp.exp(u) / (math.e - 1.0))


def _assert_unbiased(estimate, truth, sigmas=5.0):
    error = np.abs(np.asarray(estimate.mean, np.float64) - truth)
    assert np.all(error <= sigmas * np.asarray(estimate.standard_error)), (
        estimate.mean,
        truth,
        estimate.standard_error,
    )
    assert float(estimate.num_invalid) == 0


def test_iid_unbiased(key, dtype):
    result = jaxmc.integrate(_smooth, 200_000, key=key, dimension=5)
    assert result.mean.dtype == dtype
    assert float(result.count) == 200_000 and float(result.num_samples) == 200_000
    _assert_unbiased(result, 1.0)


def test_chunking_does_not_change_iid_result(key):
    """Counter-based points: the same samples whatever the chunking, so the same estimate."""
    one = jaxmc.integrate(_smooth, 50_000, key=key, dimension=5, chunk_size=50_000)
    many = jaxmc.integrate(_smooth, 50_000, key=key, dimension=5, chunk_size=4096)
    np.testing.assert_allclose(one.mean, many.mean, rtol=2e-6)
    np.testing.assert_allclose(one.standard_deviation, many.standard_deviation, rtol=1e-4)
    direct = est.estimate(est.as_contribution(_smooth, 5), points.independent(key, 50_000, 5))
    np.testing.assert_allclose(one.mean, direct.mean, rtol=2e-6)


@pytest.mark.parametrize(
    "point_set",
    [
        points.sobol,
        functools.partial(points.sobol, scramble="shift"),
        points.halton,
        points.lattice,
        points.stratified,
        points.latin_hypercube,
    ],
    ids=["sobol-owen", "sobol-shift", "halton", "lattice", "stratified", "lhs"],
)
def test_randomized_point_sets_unbiased(key, point_set):
    dimension = 2 if point_set is points.stratified else 5
    num = 16 * 4096 if dimension == 5 else 16 * 4096
    result = jaxmc.integrate(
        _smooth, num, key=key, dimension=dimension, points=point_set, chunk_size=8192
    )
    assert float(result.count) == 16 and float(result.num_samples) == num
    _assert_unbiased(result, 1.0)


def test_rqmc_beats_iid_at_equal_budget(key):
    iid = jaxmc.integrate(_smooth, 2**16, key=key, dimension=5)
    rqmc = jaxmc.integrate(_smooth, 2**16, key=key, dimension=5, points=points.sobol)
    assert rqmc.standard_error < 0.05 * iid.standard_error


def test_sobol_chunks_continue_one_sequence(key):
    """Chunking a Sobol stream must not restart the sequence (else balance and error are lost)."""
    whole = jaxmc.integrate(
        _smooth,
        8 * 2**12,
        key=key,
        dimension=5,
        points=points.sobol,
        num_replicates=8,
        chunk_size=8 * 2**12,
    )
    chunked = jaxmc.integrate(
        _smooth,
        8 * 2**12,
        key=key,
        dimension=5,
        points=points.sobol,
        num_replicates=8,
        chunk_size=8 * 2**8,
    )
    np.testing.assert_allclose(whole.mean, chunked.mean, rtol=1e-6)
    np.testing.assert_allclose(whole.standard_deviation, chunked.standard_deviation, rtol=1e-3)


def test_distribution_argument_importance_samples(key):
    class Linear:
        dimension = 1

        def sample_and_pdf(self, u):
            x = jnp.sqrt(u[0])
            return x, 2.0 * x

    result = jaxmc.integrate(lambda x: 3.0 * x**2, 100_000, key=key, distribution=Linear())
    _assert_unbiased(result, 1.0)


def test_vector_valued_and_partial_last_chunk(key):
    f = lambda u: jnp.stack([u[0], 3.0 * u[1] ** 2, jnp.ones_like(u[0])])  # noqa: E731
    result = jaxmc.integrate(f, 10_001, key=key, dimension=2, chunk_size=4096)
    assert result.mean.shape == (3,) and float(result.count) == 10_001
    _assert_unbiased(result, np.array([0.5, 1.0, 1.0]))


def test_tolerance_stops_early(key):
    f = lambda u: jnp.exp(u[0])  # noqa: E731
    result = jaxmc.integrate(f, 10_000_000, key=key, dimension=1, rtol=1e-3, chunk_size=4096)
    assert float(result.relative_error) <= 1e-3
    assert float(result.count) < 1_000_000  # needs ~2.4e5 samples, far below the budget
    _assert_unbiased(result, math.e - 1.0)
    rqmc = jaxmc.integrate(
        f, 2**24, key=key, dimension=1, points=points.sobol, atol=1e-7, chunk_size=2**12
    )
    assert float(rqmc.standard_error) <= 1e-7
    assert float(rqmc.num_samples) < 2**24


def test_budget_exhausted_before_tolerance(key):
    result = jaxmc.integrate(_smooth, 8192, key=key, dimension=5, rtol=1e-9, chunk_size=1024)
    assert float(result.count) == 8192 and float(result.relative_error) > 1e-9


def test_jit_matches_eager(key):
    run = lambda k: jaxmc.integrate(_smooth, 20_000, key=k, dimension=5, chunk_size=4096)  # noqa: E731
    eager, jitted = run(key), jax.jit(run)(key)
    np.testing.assert_allclose(eager.mean, jitted.mean, rtol=1e-6)


def test_many_samples_float32_constant_and_random(key):
    """2^26 float32 samples: a constant stays exact, a random integrand agrees with float64."""
    constant = jaxmc.integrate(
        lambda u: jnp.full((), 0.3, u.dtype), 2**26, key=key, dimension=1, chunk_size=2**16
    )
    assert abs(float(constant.mean) - float(np.float32(0.3))) <= 1e-6 * 0.3
    assert float(constant.count) == 2**26
    random32 = jaxmc.integrate(lambda u: u[0], 2**24, key=key, dimension=1)
    with jax.enable_x64(True):
        random64 = jaxmc.integrate(lambda u: u[0], 2**24, key=key, dimension=1)
    # The same points up to their float32 rounding: the means agree far inside the error bar.
    assert abs(float(random32.mean) - float(random64.mean)) < 0.05 * float(random64.standard_error)


def test_invalid_contributions_are_reported(key):
    f = lambda u: jnp.where(u[0] < 0.01, jnp.nan, 1.0)  # noqa: E731
    result = jaxmc.integrate(f, 100_000, key=key, dimension=1, chunk_size=8192)
    assert np.isfinite(result.mean)
    assert 500 < float(result.num_invalid) < 1500


def test_bad_arguments(key):
    with pytest.raises(ValueError, match="dimension"):
        jaxmc.integrate(_smooth, 10, key=key)
    with pytest.raises(ValueError, match="replicates"):
        jaxmc.integrate(_smooth, 64, key=key, dimension=5, points=points.sobol, num_replicates=1)
    with pytest.raises(ValueError, match="multiple"):
        jaxmc.integrate(_smooth, 100, key=key, dimension=5, points=points.sobol, num_replicates=16)
    with pytest.raises(ValueError, match="finite design"):
        jaxmc.integrate(
            _smooth, 1024, key=key, dimension=2, points=points.latin_hypercube, rtol=1e-3
        )
    with pytest.raises(ValueError, match="num_samples"):
        jaxmc.integrate(_smooth, 0, key=key, dimension=5)
    with pytest.raises(ValueError, match="floating"):
        jaxmc.integrate(lambda u: jnp.int32(1), 16, key=key, dimension=1)


@pytest.mark.parametrize("magnitude", [1e30, 1e-30])
def test_extreme_magnitudes_stream_in_float32(key, magnitude):
    f = lambda u: jnp.float32(magnitude) * 2.0 * u[0]  # noqa: E731
    result = jaxmc.integrate(f, 200_000, key=key, dimension=1, chunk_size=8192)
    assert np.isfinite(result.mean) and np.isfinite(result.standard_deviation)
    assert abs(float(result.mean) / magnitude - 1.0) < 5 * float(result.standard_error) / magnitude
    np.testing.assert_allclose(
        float(result.standard_deviation) / magnitude, 2 / math.sqrt(12), rtol=0.01
    )


def test_fast_path_overflow_falls_back_to_robust(key):
    """Values ~1 in the pilot, then 1e30 spikes: the shifted float32 squares overflow, the
    stream is recomputed robustly and the estimate stays finite and right."""
    f = lambda u: jnp.where(u[0] < 1e-5, jnp.float32(1e30), jnp.float32(1.0))  # noqa: E731
    result = jaxmc.integrate(f, 2**20, key=key, dimension=1, chunk_size=2**14)
    assert np.isfinite(result.mean) and np.isfinite(result.standard_deviation)
    assert float(result.num_invalid) == 0
    truth = 1e30 * 1e-5 + (1 - 1e-5)
    assert abs(float(result.mean) - truth) < 5 * float(result.standard_error)
    tolerance_run = jaxmc.integrate(f, 2**22, key=key, dimension=1, chunk_size=2**14, rtol=0.3)
    assert np.isfinite(tolerance_run.mean) and float(tolerance_run.relative_error) <= 0.3


def test_eager_calls_see_changed_globals():
    """No hidden cache: an eager call after a global the integrand reads has changed uses the
    new value (a cache keyed on the integrand object would silently return the old result)."""
    scale = {"value": 1.0}

    def f(u):
        return scale["value"] * u[0]

    first = jaxmc.integrate(f, 4096, key=jax.random.key(0), dimension=1)
    scale["value"] = 3.0
    second = jaxmc.integrate(f, 4096, key=jax.random.key(0), dimension=1)
    np.testing.assert_allclose(second.mean, 3.0 * first.mean, rtol=1e-6)
