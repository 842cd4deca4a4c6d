"""Bad input: each case gives a clear error or a documented run-time behaviour, never silent NaN.

One test (or one parametrised group) per row of `docs/bad_input.md`. Trace-time errors are
`ValueError`/`TypeError` with a message naming the problem; run-time behaviour is either counted
(`Estimate.num_invalid`) or raised by the opt-in checks (`jaxmc.estimators.checked`,
`importance_sampling(..., checks=True)`, `integrate(..., checks=True)`).

The test run type-checks `jaxmc` with jaxtyping + beartype; where an annotation rejects an
argument before the library's own check, `jaxtyping.TypeCheckError` is accepted, but its message
must still name the parameter and the expected type.
"""

import contextlib
import functools
import operator
import re
import warnings
from typing import ClassVar

import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest

import jaxmc
from jaxmc import distributions, points, warp
from jaxmc import estimators as est

POINT_SETS = {
    "independent": (points.independent, {}),
    "stratified": (points.stratified, {}),
    "latin_hypercube": (points.latin_hypercube, {}),
    "sobol": (points.sobol, {}),
    "halton": (points.halton, {}),
    "lattice": (points.lattice, {}),
}
CLEAR_ERRORS = (ValueError, TypeError, jaxtyping.TypeCheckError)


@contextlib.contextmanager
def _raises(exceptions, *messages):
    """Like `pytest.raises`, and the message must contain every one of `messages`."""
    with pytest.raises(exceptions) as info:
        yield info
    text = str(info.value)
    for message in messages:
        assert message in text, f"{message!r} not in error message {text!r}"


def _constant_points(value):
    """A (deliberately wrong) point set whose every coordinate is `value`."""

    def point_set(key, num_points, dimension, *, start=0, dtype=None):
        del key, start
        return jnp.full((num_points, dimension), value, dtype or jnp.zeros(()).dtype)

    point_set.independent_samples = True
    return point_set


class _BadPdf(distributions.AbstractDistribution):
    """Uniform samples on [0, 1) with a pdf that is -1 on [0, 1/2) and NaN on [1/2, 1)."""

    dimension: ClassVar[int] = 1
    measure: ClassVar[str] = "lebesgue"

    def sample(self, u):
        return u

    def pdf(self, x):
        return jnp.where(x[0] < 0.5, jnp.asarray(-1.0, x.dtype), jnp.asarray(jnp.nan, x.dtype))


class _VectorPdf(distributions.AbstractDistribution):
    """A broken sampler whose pdf has shape (2,) instead of ()."""

    dimension: ClassVar[int] = 1
    measure: ClassVar[str] = "lebesgue"

    def sample(self, u):
        return u

    def pdf(self, x):
        return jnp.ones((2,), x.dtype)

    # Overridden here (outside the type-checked package), so that the library's own check, not
    # the base class's return annotation, is what rejects the pdf.
    def sample_and_pdf(self, u):
        return u, self.pdf(u)


def _linear(u):
    return u[0]


# ---------------------------------------------------------------------------------------------
# Wrong shapes and dimensions (trace time).


def test_contribution_rejects_wrong_u_shape():
    contribution = est.as_contribution(_linear, 2)
    for u in (jnp.zeros(3), jnp.zeros((2, 2)), jnp.zeros(())):
        with _raises(ValueError, "dimension 2", "shape (2,)", str(list(u.shape))):
            contribution(u)


@pytest.mark.parametrize("shape", [(10, 3), (10,), (2, 10, 2)])
def test_estimate_rejects_points_of_wrong_shape(shape):
    contribution = est.as_contribution(_linear, 2)
    with _raises(ValueError, "points must be floats of shape (num, 2)", str(list(shape))):
        est.estimate(contribution, jnp.zeros(shape))


def test_estimate_replicates_rejects_points_of_wrong_shape():
    contribution = est.as_contribution(_linear, 2)
    with _raises(ValueError, "(num_replicates, num, 2)"):
        est.estimate_replicates(contribution, jnp.zeros((4, 2)))
    with _raises(ValueError, "(num_replicates, num, 2)"):
        est.estimate_replicates(contribution, jnp.zeros((4, 8, 3)))


def test_integrate_dimension_must_match_distribution_and_contribution(key):
    with _raises(ValueError, "dimension=3", "distribution's 2"):
        jaxmc.integrate(
            _linear, 1024, key=key, dimension=3, distribution=distributions.CosineHemisphere()
        )
    with _raises(ValueError, "dimension=3", "contribution's 2"):
        jaxmc.integrate(est.as_contribution(_linear, 2), 1024, key=key, dimension=3)
    with _raises(ValueError, "needs `dimension`"):
        jaxmc.integrate(_linear, 1024, key=key)
    with _raises(ValueError, "positive int"):
        jaxmc.integrate(_linear, 1024, key=key, dimension=0)
    with _raises(CLEAR_ERRORS, "dimension") as info:
        jaxmc.integrate(_linear, 1024, key=key, dimension=2.0)
    if isinstance(info.value, jaxtyping.TypeCheckError):
        assert "int" in str(info.value)


def test_distribution_parameters_of_wrong_shape():
    with _raises(ValueError, "mean must have shape (d,)"):
        distributions.Normal(jnp.zeros((2, 2)))
    with _raises(ValueError, "scale must be a scalar or shape (2,)"):
        distributions.Normal(jnp.zeros(2), jnp.ones(3))
    with _raises(ValueError, "scale must be positive"):
        distributions.Normal(jnp.zeros(2), -1.0)
    with _raises(ValueError, "log_exponent must be a scalar"):
        distributions.PowerCosineLobe(jnp.zeros(3))
    with _raises(ValueError, "uniforms of shape (2,)", "(3,)"):
        distributions.Normal(jnp.zeros(2)).sample(jnp.zeros(3))


def test_distribution_with_non_scalar_pdf_is_rejected(key):
    contribution = est.importance_sampling(_linear, _VectorPdf())
    with _raises(ValueError, "_VectorPdf.sample_and_pdf must return a scalar pdf", "(2,)"):
        contribution(jnp.zeros(1))
    with _raises(ValueError, "scalar pdf"):
        jaxmc.integrate(_linear, 1024, key=key, distribution=_VectorPdf())


def test_not_a_distribution(key):
    with _raises(TypeError, "sample_and_pdf"):
        jaxmc.integrate(_linear, 1024, key=key, distribution=3)
    with _raises(TypeError, "sample_and_pdf"):
        est.importance_sampling(_linear, object())


def test_from_contributions_rejects_bad_arrays():
    with _raises(ValueError, "at least one contribution", "()"):
        est.from_contributions(jnp.zeros(()))
    with _raises(ValueError, "mask must be booleans of shape (4,)", "(3,)"):
        est.from_contributions(jnp.zeros(4), jnp.ones(3, bool))
    with _raises(ValueError, "mask must be booleans of shape (4,)", "float32"):
        est.from_contributions(jnp.zeros(4), jnp.ones(4))


# ---------------------------------------------------------------------------------------------
# u outside [0, 1) or NaN: unchecked pure maps by default, the opt-in `checked` raises at run time.


def test_warps_do_not_check_u():
    # Documented: warps are pure maps; a bad u gives finite garbage, no error (and no check cost).
    direction = warp.square_to_cosine_hemisphere(jnp.array([1.5, -0.2]))
    assert direction.shape == (3,) and bool(jnp.all(jnp.isfinite(direction)))


@pytest.mark.parametrize(
    "bad_u, message",
    [
        ([0.5, 1.0], "outside [0, 1)^d"),
        ([-0.1, 0.5], "outside [0, 1)^d"),
        ([0.5, jnp.nan], "not finite"),
        ([jnp.inf, 0.5], "not finite"),
    ],
)
def test_checked_raises_under_jit_and_vmap(bad_u, message):
    contribution = est.checked(est.as_contribution(lambda u: u[0] + u[1], 2))
    good = jnp.array([[0.25, 0.5], [0.0, 0.999]])
    bad = jnp.concatenate([good, jnp.asarray([bad_u], good.dtype)])
    run = jax.jit(lambda p: est.estimate(contribution, p).mean)
    np.testing.assert_allclose(run(good), 0.5 * (0.75 + 0.999), rtol=1e-6)
    with pytest.raises(RuntimeError, match=re.escape(message)):
        jax.block_until_ready(run(bad))


def test_unchecked_default_is_unchanged_and_checked_agrees_on_good_input(key):
    plain = est.as_contribution(lambda u: jnp.sin(u[0]) * u[1], 2)
    inside = points.independent(key, 256, 2)
    np.testing.assert_array_equal(
        est.estimate(est.checked(plain), inside).mean, est.estimate(plain, inside).mean
    )
    # The unchecked default silently accepts u = 1.5 (no error, no check cost).
    outside = jnp.full((8, 2), 1.5)
    np.testing.assert_allclose(est.estimate(plain, outside).mean, np.sin(1.5) * 1.5, rtol=1e-6)
    with pytest.raises(RuntimeError, match="outside"):
        jax.block_until_ready(est.estimate(est.checked(plain), outside).mean)


def test_checked_keeps_dimension_and_evaluations():
    inner = est.antithetic(est.as_contribution(_linear, 3))
    wrapped = est.checked(inner)
    assert (wrapped.dimension, wrapped.evaluations) == (3, 2)
    # The antithetic reflection folds 1 - 0 = 1 back to 0, so a checked inner contribution is fine.
    checked_inner = est.antithetic(est.checked(est.as_contribution(_linear, 3)))
    assert float(checked_inner(jnp.zeros(3))) == 0.0


@pytest.mark.parametrize("value", [1.5, float("nan")])
def test_integrate_checks_option(key, value):
    bad = _constant_points(value)
    unchecked = jaxmc.integrate(lambda u: u[0], 2**13, key=key, dimension=1, points=bad)
    if np.isnan(value):
        assert float(unchecked.num_invalid) == 2**13 and float(unchecked.mean) == 0.0
    else:
        assert float(unchecked.num_invalid) == 0 and float(unchecked.mean) == value
    with pytest.raises(RuntimeError, match="jaxmc checked"):
        jax.block_until_ready(
            jaxmc.integrate(lambda u: u[0], 2**13, key=key, dimension=1, points=bad, checks=True)
        )


def test_integrate_checks_do_not_change_results(key):
    f = lambda x: x[2]  # noqa: E731
    cosine = distributions.CosineHemisphere()
    for kwargs in ({"points": None}, {"points": points.sobol}):
        plain = jaxmc.integrate(f, 2**14, key=key, distribution=cosine, **kwargs)
        checked = jaxmc.integrate(f, 2**14, key=key, distribution=cosine, checks=True, **kwargs)
        for field in ("mean", "standard_deviation", "count", "num_invalid"):
            np.testing.assert_array_equal(getattr(plain, field), getattr(checked, field))


def test_checked_finite_values():
    nan_at_half = est.as_contribution(
        lambda u: jnp.where(u[0] < 0.5, u[0], jnp.asarray(jnp.nan, u.dtype)), 1
    )
    u = jnp.linspace(0.0, 0.99, 8)[:, None]
    counted = est.estimate(est.checked(nan_at_half), u)
    assert float(counted.num_invalid) == 4
    with pytest.raises(RuntimeError, match="NaN or inf"):
        jax.block_until_ready(est.estimate(est.checked(nan_at_half, finite_values=True), u).mean)


# ---------------------------------------------------------------------------------------------
# Negative or NaN pdf values.


def test_negative_and_nan_pdf_are_counted_never_used(key):
    u = points.independent(key, 1000, 1)
    result = est.estimate(est.importance_sampling(lambda x: x[0] + 1.0, _BadPdf()), u)
    assert float(result.num_invalid) == 1000
    assert float(result.mean) == 0.0 and float(result.standard_deviation) == 0.0
    streamed = jaxmc.integrate(lambda x: x[0] + 1.0, 2**14, key=key, distribution=_BadPdf())
    assert float(streamed.num_invalid) == 2**14 and bool(jnp.isfinite(streamed.mean))
    # Where the integrand is 0 a bad pdf costs nothing: 0 is the right contribution.
    zero = est.estimate(est.importance_sampling(lambda x: 0.0 * x[0], _BadPdf()), u)
    assert float(zero.num_invalid) == 0 and float(zero.mean) == 0.0


def test_negative_pdf_gradient_stays_finite():
    contribution = est.importance_sampling(lambda x: x[0] + 1.0, _BadPdf())
    gradient = jax.grad(lambda u: jnp.nan_to_num(contribution(u)))(jnp.array([0.25]))
    assert bool(jnp.all(jnp.isfinite(gradient)))


def test_importance_sampling_checks_raise_on_bad_pdf(key):
    contribution = est.importance_sampling(lambda x: x[0], _BadPdf(), checks=True)
    with pytest.raises(RuntimeError, match="negative, NaN or infinite pdf"):
        jax.block_until_ready(jax.jit(contribution)(jnp.array([0.25])))
    with pytest.raises(RuntimeError, match="negative, NaN or infinite pdf"):
        jax.block_until_ready(
            jaxmc.integrate(lambda x: x[0], 2**12, key=key, distribution=_BadPdf(), checks=True)
        )
    good = est.importance_sampling(lambda x: x[2], distributions.CosineHemisphere(), checks=True)
    assert bool(jnp.isfinite(jax.jit(good)(jnp.array([0.3, 0.6]))))


# ---------------------------------------------------------------------------------------------
# NaN / inf integrand values: counted in num_invalid, the mean stays finite.


def test_nan_integrand_in_estimate(key, dtype):
    u = points.independent(key, 4096, 1, dtype=dtype)
    bad = u[:, 0] < 0.1
    f = lambda v: jnp.where(v[0] < 0.1, jnp.asarray(jnp.nan, v.dtype), v[0])  # noqa: E731
    result = est.estimate(est.as_contribution(f, 1), u)
    assert float(result.num_invalid) == int(bad.sum())
    expected = np.where(np.asarray(bad), 0.0, np.asarray(u[:, 0], np.float64)).mean()
    np.testing.assert_allclose(float(result.mean), expected, rtol=1e-5)
    assert bool(jnp.isfinite(result.standard_deviation))


@pytest.mark.parametrize("bad_value", [jnp.nan, jnp.inf, -jnp.inf])
def test_nonfinite_integrand_in_integrate_fast_path(key, dtype, bad_value):
    # 2^16 iid samples in chunks of 4096: a pilot, then 15 fused fast chunks, which meet the bad
    # values and are recomputed robustly. iid results do not depend on chunking, so the invalid
    # count must equal the number of points with u[0] < 1/64, exactly.
    num = 2**16

    def f(u):
        return jnp.where(u[0] < 1.0 / 64.0, jnp.asarray(bad_value, u.dtype), jnp.ones_like(u[0]))

    result = jaxmc.integrate(f, num, key=key, dimension=1, chunk_size=4096)
    assert result.mean.dtype == dtype
    expected_invalid = int(jnp.sum(points.independent(key, num, 1, dtype=dtype)[:, 0] < 1 / 64))
    assert float(result.num_invalid) == expected_invalid > 0
    np.testing.assert_allclose(float(result.mean), 1.0 - expected_invalid / num, rtol=1e-5)
    assert bool(jnp.isfinite(result.standard_deviation))


def test_nonfinite_integrand_with_replicates_and_tolerance(key):
    f = lambda u: jnp.where(u[0] < 0.001, jnp.nan, 1.0)  # noqa: E731
    rqmc = jaxmc.integrate(f, 2**16, key=key, dimension=1, points=points.sobol)
    assert float(rqmc.num_invalid) > 0 and bool(jnp.isfinite(rqmc.mean))
    assert abs(float(rqmc.mean) - 0.999) < 1e-3
    stopped = jaxmc.integrate(f, 2**20, key=key, dimension=1, rtol=1e-3)
    assert float(stopped.num_invalid) > 0 and bool(jnp.isfinite(stopped.mean))
    everything = jaxmc.integrate(lambda u: jnp.nan * u[0], 2**12, key=key, dimension=1)
    assert float(everything.num_invalid) == 2**12 and float(everything.mean) == 0.0


def test_contributions_near_float_max_do_not_become_nan(key):
    # Scales of 2**128 used to overflow to inf, and 0 * inf gave a silent NaN mean.
    values = jnp.array([3.0e38, 3.3e38, 3.1e38], jnp.float32)
    result = est.from_contributions(values)
    np.testing.assert_allclose(float(result.mean), 3.1333333e38, rtol=1e-6)
    np.testing.assert_allclose(float(result.standard_deviation), 1.5275252e37, rtol=1e-5)
    # Values of both signs near the maximum: a deviation above 2**127 in the fast path.
    signs = lambda u: jnp.where(u[0] < 0.5, -3.0e38, 3.0e38)  # noqa: E731
    streamed = jaxmc.integrate(signs, 2**15, key=key, dimension=1, chunk_size=4096)
    assert float(streamed.num_invalid) == 0
    assert bool(jnp.isfinite(streamed.mean)) and bool(jnp.isfinite(streamed.standard_deviation))
    np.testing.assert_allclose(float(streamed.standard_deviation), 3.0e38, rtol=1e-3)
    assert abs(float(streamed.mean)) < 5 * float(streamed.standard_error)
    overflow = jaxmc.integrate(lambda u: 3e38 * u[0] + 3e38, 2**14, key=key, dimension=1)
    assert float(overflow.num_invalid) > 0 and bool(jnp.isfinite(overflow.mean))


# ---------------------------------------------------------------------------------------------
# Zero samples and single samples.


def test_zero_samples_are_errors(key):
    with _raises(ValueError, "num_samples must be a positive int, got 0"):
        jaxmc.integrate(_linear, 0, key=key, dimension=1)
    for values in (jnp.zeros((0,)), jnp.zeros((0, 3))):
        with _raises(ValueError, "need at least one contribution"):
            est.from_contributions(values)
    with _raises(ValueError, "need at least one contribution"):
        est.estimate(est.as_contribution(_linear, 2), jnp.zeros((0, 2)))


@pytest.mark.parametrize("name", sorted(POINT_SETS))
def test_zero_points_give_empty_arrays(name, key):
    function, options = POINT_SETS[name]
    empty = function(key, 0, 3, **options)
    assert empty.shape == (0, 3) and empty.dtype == jnp.zeros(()).dtype
    assert points.replicates(key, function, 0, 4, 2, **options).shape == (0, 4, 2)


def test_one_sample_has_an_unbounded_interval(key):
    one = jaxmc.integrate(_linear, 1, key=key, dimension=1)
    assert float(one.count) == 1 and float(one.standard_deviation) == 0.0
    low, high = one.confidence_interval()
    assert float(low) == -np.inf and float(high) == np.inf
    channels = est.from_contributions(jnp.ones((1, 3)))
    low, high = channels.confidence_interval(0.9)
    assert bool(jnp.all(jnp.isneginf(low))) and bool(jnp.all(jnp.isposinf(high)))


# ---------------------------------------------------------------------------------------------
# Sobol counts that are not powers of two, and dimensions beyond the tables.


def test_sobol_non_power_of_two_warns(key):
    with pytest.warns(UserWarning, match="power of 2"):
        points.sobol(key, 1000, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        points.sobol(key, 1024, 2)
        points.sobol(key, 1000, 2, start=1024)  # a later chunk of one stream: no warning
    with pytest.warns(UserWarning, match="1000 Sobol' points per replicate"):
        jaxmc.integrate(_linear, 16 * 1000, key=key, dimension=1, points=points.sobol)


def test_dimension_beyond_the_tables(key):
    with _raises(ValueError, "at most 21201 dimensions", "21202"):
        points.sobol(key, 4, 21202)
    with _raises(ValueError, "at most 21201 dimensions"):
        jaxmc.integrate(_linear, 16 * 64, key=key, dimension=21202, points=points.sobol)
    with _raises(ValueError, "250 coordinates", "dimension=251"):
        points.lattice(key, 4, 251)
    with _raises(ValueError, "generating_vector has 2 coordinates"):
        points.lattice(key, 4, 3, generating_vector=[1, 3])
    # Halton has no table (primes are computed): a high dimension works.
    high = points.halton(key, 4, 1500)
    assert high.shape == (4, 1500) and bool(jnp.all((high >= 0) & (high < 1)))


# ---------------------------------------------------------------------------------------------
# Integer (and other non-float) dtypes.


@pytest.mark.parametrize(
    "integrand, dtype_name",
    [
        (lambda u: jnp.int32(1), "int32"),
        (lambda u: u[0] > 0.5, "bool"),
        (lambda u: u[0].astype(jnp.complex64), "complex64"),
    ],
)
def test_non_float_integrand_output(key, integrand, dtype_name):
    with _raises(ValueError, "floating-point", dtype_name):
        jaxmc.integrate(integrand, 1024, key=key, dimension=1)
    with _raises(ValueError, "floating point", dtype_name):
        est.estimate(est.as_contribution(integrand, 1), points.independent(key, 8, 1))


@pytest.mark.parametrize("name", sorted(POINT_SETS))
@pytest.mark.parametrize("bad_dtype", [jnp.int32, jnp.float16, jnp.uint32])
def test_point_sets_reject_non_float_dtypes(name, bad_dtype, key):
    function, options = POINT_SETS[name]
    with _raises(ValueError, "dtype must be float32 or float64", jnp.dtype(bad_dtype).name):
        function(key, 4, 2, dtype=bad_dtype, **options)


def test_integer_uniforms_and_points_are_rejected():
    contribution = est.as_contribution(_linear, 2)
    with _raises(ValueError, "floating-point u", "int32"):
        contribution(jnp.zeros(2, jnp.int32))
    with _raises(ValueError, "points must be floats", "int32"):
        est.estimate(contribution, jnp.zeros((4, 2), jnp.int32))


def test_integer_distribution_parameters_become_floats():
    normal = distributions.Normal(jnp.zeros(2, jnp.int32), 1)
    assert normal.mean.dtype == jnp.zeros(()).dtype and normal.scale.dtype == normal.mean.dtype


# ---------------------------------------------------------------------------------------------
# Keys of the wrong kind.


@pytest.mark.parametrize("name", sorted(POINT_SETS))
@pytest.mark.parametrize(
    "bad_key, fragment",
    [
        (jnp.zeros(2, jnp.float32), "float32[2]"),
        (jnp.zeros(3, jnp.uint32), "uint32[3]"),
        (jnp.zeros(4, jnp.uint32), "uint32[4]"),
        (0, "(a seed?)"),
    ],
    ids=["float", "uint32x3", "uint32x4", "int-seed"],
)
def test_point_sets_reject_bad_keys(name, bad_key, fragment):
    function, options = POINT_SETS[name]
    with _raises(ValueError, "jax.random.key(seed)", fragment):
        function(bad_key, 4, 2, **options)


def test_integrate_rejects_bad_keys(key):
    with _raises(TypeError, "jax.random.key(0)", "int 0"):
        jaxmc.integrate(_linear, 1024, key=0, dimension=1)
    with _raises(TypeError, "jax.random.key(seed)"):
        jaxmc.integrate(_linear, 1024, key=None, dimension=1)
    with _raises(ValueError, "jax.random.key(seed)", "float32[2]"):
        jaxmc.integrate(_linear, 1024, key=jnp.zeros(2), dimension=1)
    with _raises(ValueError, "jax.random.key(seed)", "uint32[4]"):
        jaxmc.integrate(_linear, 16 * 64, key=jnp.zeros(4, jnp.uint32), dimension=1)
    with _raises(ValueError, "single key", "(2,)"):
        jaxmc.integrate(_linear, 1024, key=jax.random.split(key), dimension=1)


@pytest.mark.parametrize("impl", ["threefry2x32", "rbg", "unsafe_rbg"])
def test_typed_keys_of_any_implementation_work(impl):
    typed = jax.random.key(3, impl=impl)
    for name, (function, options) in POINT_SETS.items():
        values = function(typed, 16, 2, **options)
        assert values.shape == (16, 2) and bool(jnp.all((values >= 0) & (values < 1))), name
    for point_set in (None, points.sobol):
        result = jaxmc.integrate(_linear, 2**12, key=typed, dimension=1, points=point_set)
        assert abs(float(result.mean) - 0.5) < 5 * float(result.standard_error) + 1e-6


def test_legacy_key_equals_its_typed_key_in_integrate():
    legacy = jax.random.PRNGKey(5)
    typed = jax.random.wrap_key_data(legacy)
    for point_set in (None, points.sobol):
        a = jaxmc.integrate(_linear, 2**12, key=legacy, dimension=1, points=point_set)
        b = jaxmc.integrate(_linear, 2**12, key=typed, dimension=1, points=point_set)
        np.testing.assert_array_equal(a.mean, b.mean)


# ---------------------------------------------------------------------------------------------
# Mismatched estimates in `combine`.


def _estimate_of(shape, dtype=jnp.float32):
    return est.from_contributions(jnp.ones((4,) + shape, dtype))


@pytest.mark.parametrize("other_shape", [(2,), (), (1,), (3, 1)])
def test_combine_rejects_mismatched_channels(other_shape):
    with _raises(ValueError, "same shape and dtype", "float32[3]", str(list(other_shape))):
        est.combine(_estimate_of((3,)), _estimate_of(other_shape))


def test_combine_rejects_mixed_dtypes():
    single = _estimate_of((3,))
    with jax.enable_x64(True):
        double = _estimate_of((3,), jnp.float64)
        with _raises(ValueError, "float32[3]", "float64[3]"):
            est.combine(single, double)
    integer_count = est.Estimate(
        jnp.ones(3), jnp.ones(3), jnp.asarray(4), jnp.asarray(4.0), jnp.asarray(0.0)
    )
    with _raises(ValueError, "count"):
        est.combine(single, integer_count)


def test_combine_rejects_non_estimates():
    with _raises(CLEAR_ERRORS, "second") as info:
        est.combine(_estimate_of((3,)), jnp.ones(3))
    assert "Estimate" in str(info.value)


def test_combine_still_merges_matching_batches():
    stacked = jax.vmap(lambda _: _estimate_of((3,)))(jnp.arange(5))
    merged = jax.vmap(est.combine)(stacked, stacked)
    assert merged.mean.shape == (5, 3) and bool(jnp.all(merged.count == 8))
    empty = est.empty_estimate((3,), jnp.float32)
    np.testing.assert_array_equal(est.combine(empty, _estimate_of((3,))).mean, jnp.ones(3))


# ---------------------------------------------------------------------------------------------
# Other arguments of `integrate`.


@pytest.mark.parametrize(
    "kwargs, exception, message",
    [
        ({"chunk_size": 0}, ValueError, "chunk_size must be a positive int"),
        ({"atol": -1.0}, ValueError, "finite and non-negative"),
        ({"rtol": float("nan")}, ValueError, "finite and non-negative"),
        ({"points": points.sobol, "num_replicates": 1}, ValueError, "num_replicates >= 2"),
        ({"points": points.sobol, "num_replicates": 3}, ValueError, "multiple of num_replicates"),
        ({"points": points.latin_hypercube, "rtol": 1e-3}, ValueError, "finite design"),
        ({"points": jnp.zeros((4, 1))}, CLEAR_ERRORS, "points"),
    ],
    ids=[
        "chunk0",
        "atol-negative",
        "rtol-nan",
        "one-replicate",
        "not-multiple",
        "lhs-tol",
        "array",
    ],
)
def test_integrate_bad_options(key, kwargs, exception, message):
    with _raises(exception, message) as info:
        jaxmc.integrate(_linear, 1024, key=key, dimension=1, **kwargs)
    if "points" in kwargs and not callable(kwargs["points"]):
        assert "Callable" in str(info.value) or "point-set function" in str(info.value)


def test_num_samples_must_be_an_int(key):
    with _raises(CLEAR_ERRORS, "num_samples") as info:
        jaxmc.integrate(_linear, 1024.0, key=key, dimension=1)
    assert "int" in str(info.value)


def test_partial_point_sets_still_accepted(key):
    shifted = functools.partial(points.sobol, scramble="shift")
    result = jaxmc.integrate(_linear, 2**12, key=key, dimension=1, points=shifted, checks=True)
    assert abs(float(result.mean) - 0.5) < 5 * float(result.standard_error) + 1e-6


# ---------------------------------------------------------------------------------------------
# Issue 17, part A: `checks=True` means what it says, `require_valid`, reads past `dimension`,
# integer-like counts, notes on failed traces, a forgotten key, printing of estimates.


def _nan_below_half(u):
    return jnp.where(u[0] < 0.5, jnp.asarray(jnp.nan, u.dtype), u[0])


def test_integrate_checks_raise_on_invalid_contributions_with_the_count(key):
    unchecked = jaxmc.integrate(_nan_below_half, 2**12, key=key, dimension=1)
    count = int(unchecked.num_invalid)
    assert 0 < count < 2**12
    with _raises(ValueError, f"{count} invalid contributions", "jnp.where", "checks=True"):
        jaxmc.integrate(_nan_below_half, 2**12, key=key, dimension=1, checks=True)
    # With QMC replicates the count is summed over every replicate.
    with _raises(ValueError, "invalid contributions"):
        jaxmc.integrate(
            _nan_below_half, 2**12, key=key, dimension=1, points=points.sobol, checks=True
        )
    # Good input: the same estimate as the unchecked default.
    good = jaxmc.integrate(_linear, 2**12, key=key, dimension=1, checks=True)
    np.testing.assert_array_equal(
        good.mean, jaxmc.integrate(_linear, 2**12, key=key, dimension=1).mean
    )


def test_integrate_checks_raise_on_zero_pdf_where_the_integrand_is_not_zero(key):
    class _HalfZeroPdf(distributions.AbstractDistribution):
        """Uniform samples on [0, 1) that claim pdf 0 on [1/2, 1): biased wherever f != 0."""

        dimension: ClassVar[int] = 1
        measure: ClassVar[str] = "lebesgue"

        def sample(self, u):
            return u

        def pdf(self, x):
            return jnp.where(x[0] < 0.5, jnp.ones((), x.dtype), jnp.zeros((), x.dtype))

    f = lambda x: x[0] + 1.0  # noqa: E731
    unchecked = jaxmc.integrate(f, 2**12, key=key, distribution=_HalfZeroPdf())
    count = int(unchecked.num_invalid)
    assert count > 0
    with _raises(ValueError, f"{count} invalid contributions", "pdf"):
        jaxmc.integrate(f, 2**12, key=key, distribution=_HalfZeroPdf(), checks=True)


def test_integrate_checks_under_jit_and_vmap_raise_when_the_program_runs(key):
    # Under `jit` the count is a tracer: the check is an `eqx.error_if` on it, a RuntimeError
    # at run time (without the count), and the unchecked program keeps the count.
    run = jax.jit(
        lambda k: jaxmc.integrate(_nan_below_half, 2**12, key=k, dimension=1, checks=True).mean
    )
    with pytest.raises(RuntimeError, match="some contributions are invalid"):
        jax.block_until_ready(run(key))
    counted = jax.jit(lambda k: jaxmc.integrate(_nan_below_half, 2**12, key=k, dimension=1))(key)
    assert float(counted.num_invalid) > 0
    good = jax.jit(lambda k: jaxmc.integrate(_linear, 2**12, key=k, dimension=1, checks=True).mean)(
        key
    )
    assert abs(float(good) - 0.5) < 0.05

    def at(threshold):
        integrand = lambda u: jnp.where(u[0] < threshold, jnp.nan, u[0])  # noqa: E731
        return jaxmc.integrate(integrand, 2**10, key=key, dimension=1, checks=True).mean

    np.testing.assert_allclose(jax.vmap(at)(jnp.array([0.0, -1.0])), 0.5, atol=0.05)
    with pytest.raises(RuntimeError, match="some contributions are invalid"):
        jax.block_until_ready(jax.vmap(at)(jnp.array([0.0, 0.5])))


def test_checks_true_and_false_do_not_share_a_program(key):
    # Either order: a cached unchecked program must not serve a checked call, nor the reverse.
    bad = _constant_points(1.5)
    for order in ((False, True), (True, False)):
        for checks in order:
            run = functools.partial(
                jaxmc.integrate, _linear, 2**10, key=key, dimension=1, points=bad, checks=checks
            )
            if checks:
                with pytest.raises(RuntimeError, match="outside"):
                    jax.block_until_ready(run())
            else:
                assert float(run().mean) == 1.5


def test_require_valid(key):
    good = jaxmc.integrate(_linear, 2**10, key=key, dimension=1)
    assert good.require_valid() is good
    bad = jaxmc.integrate(_nan_below_half, 2**10, key=key, dimension=1)
    count = int(bad.num_invalid)
    with _raises(ValueError, "Estimate.require_valid()", f"{count} invalid contributions"):
        bad.require_valid()
    # Batched (vmap): the total count (3 + 5 of the 8 points) and how many estimates have any.
    batch = jax.vmap(
        lambda t: est.estimate(
            est.as_contribution(lambda u: jnp.where(u[0] < t, jnp.nan, u[0]), 1),
            jnp.linspace(0.0, 0.99, 8)[:, None],
        )
    )(jnp.array([0.0, 0.3, 0.6]))
    with _raises(ValueError, "8 invalid contributions", "in 2 of the 3 estimates", "(3,)"):
        batch.require_valid()
    # Traced: a run-time check, raised when the program runs.
    with pytest.raises(RuntimeError, match="some contributions are invalid"):
        jax.block_until_ready(jax.jit(lambda e: e.require_valid().mean)(bad))
    np.testing.assert_array_equal(jax.jit(lambda e: e.require_valid().mean)(good), good.mean)


@pytest.mark.parametrize(
    "integrand, read, needed",
    [
        (lambda u: u[0] + u[5], "u[5]", 6),
        (lambda u: u[-3], "u[-3]", 3),
        (lambda u: jnp.sum(u[jnp.array([0, 4])]), "u[4]", 5),
        (lambda u: jax.jit(lambda v: v[2])(u), "u[2]", 3),
        (lambda u: jnp.take(u, 2), "u[2]", 3),
    ],
    ids=["static", "negative", "index-array", "nested-jit", "take"],
)
def test_integrate_checks_catch_reads_past_dimension(key, integrand, read, needed):
    # Unchecked, JAX clamps the index: a valid-looking estimate of another integral.
    jaxmc.integrate(integrand, 2**10, key=key, dimension=2)
    with _raises(ValueError, read, "dimension=2", f"should have been dimension={needed}"):
        jaxmc.integrate(integrand, 2**10, key=key, dimension=2, checks=True)
    # Found from the jaxpr at trace time, so also under an outer `jit`.
    with _raises(ValueError, f"should have been dimension={needed}"):
        jax.jit(lambda k: jaxmc.integrate(integrand, 2**10, key=k, dimension=2, checks=True).mean)(
            key
        )


def test_integrate_checks_accept_reads_inside_dimension(key):
    def integrand(u):
        last = u[-1] + u[jnp.array([0, 1])].sum() + jnp.take(u, 1)
        # A data-dependent index is not a static read: not reported.
        return last + u[(u[0] * 2).astype(jnp.int32)]

    result = jaxmc.integrate(integrand, 2**10, key=key, dimension=2, checks=True)
    assert float(result.num_invalid) == 0


@pytest.mark.parametrize("kind", [np.int64, np.int32, np.uint16, operator.index])
def test_integer_like_counts_are_accepted(key, kind):
    reference = jaxmc.integrate(_linear, 1024, key=key, dimension=1)
    result = jaxmc.integrate(_linear, kind(1024), key=key, dimension=kind(1), chunk_size=kind(1024))
    np.testing.assert_array_equal(result.mean, reference.mean)
    sobol = jaxmc.integrate(
        _linear,
        kind(1024),
        key=key,
        dimension=kind(1),
        points=points.sobol,
        num_replicates=kind(8),
    )
    assert float(sobol.count) == 8
    assert est.as_contribution(_linear, kind(2)).dimension == 2
    assert type(est.as_contribution(_linear, kind(2)).dimension) is int
    for name, (function, options) in POINT_SETS.items():
        assert function(key, kind(4), kind(2), **options).shape == (4, 2), name


@pytest.mark.parametrize("bad", [True, 2.5, 2.0, 0, -3, np.float64(2.0)])
def test_non_integer_counts_are_still_rejected(key, bad):
    with _raises(CLEAR_ERRORS, "num_samples"):
        jaxmc.integrate(_linear, bad, key=key, dimension=1)
    with _raises(CLEAR_ERRORS, "dimension"):
        jaxmc.integrate(_linear, 1024, key=key, dimension=bad)
    with _raises(CLEAR_ERRORS, "dimension"):
        est.as_contribution(_linear, bad)
    if bad not in (0,):  # zero points is a documented empty result
        with _raises(CLEAR_ERRORS, "num_points"):
            points.independent(key, bad, 2)


@pytest.mark.parametrize(
    "integrand, jax_message",
    [
        (lambda u: u[:, 0], "Too many indices"),
        (lambda u: jnp.ones((3, 4)) @ u, "dot_general"),
    ],
    ids=["batch-indexing", "wrong-inner-shape"],
)
@pytest.mark.parametrize("checks", [False, True])
def test_failed_trace_says_what_the_integrand_receives(key, integrand, jax_message, checks):
    with pytest.raises(Exception) as info:
        jaxmc.integrate(integrand, 2**10, key=key, dimension=2, checks=checks)
    assert jax_message in str(info.value)
    note = "\n".join(getattr(info.value, "__notes__", []))
    for fragment in ("one point u", "shape (2,)", "vmapped", "u[:, 0]", "scalar"):
        assert fragment in note, (fragment, note)


def test_failed_trace_with_a_distribution_names_the_sample(key):
    with pytest.raises(IndexError) as info:
        jaxmc.integrate(
            lambda x: x[:, 2], 2**10, key=key, distribution=distributions.CosineHemisphere()
        )
    note = "\n".join(getattr(info.value, "__notes__", []))
    assert "CosineHemisphere" in note and "one sample x" in note and "vmapped" in note


@pytest.mark.parametrize("name", sorted(POINT_SETS))
def test_point_set_without_a_key_says_so(name):
    function, options = POINT_SETS[name]
    with _raises(TypeError, "first argument must be a typed key jax.random.key(seed)", "int 16"):
        function(16, 2, **options)
    # Other binding errors, with a key, are Python's own.
    with pytest.raises(TypeError, match="dimension"):
        function(jax.random.key(0), 16, **options)


def test_sobol_estimate_prints_the_digits_its_error_supports(key):
    result = jaxmc.integrate(
        lambda u: u[0] + u[1], 2**16, key=key, dimension=2, points=points.sobol
    )
    error = float(result.standard_error)
    assert 1e-8 < error < 1e-5
    text = str(result)
    mean_text = text.split(" ± ")[0]
    # Down to the error's second significant digit: 1.0000003 ± 6.4e-07 has 7 decimals or more.
    decimals = len(mean_text.split(".")[1])
    assert decimals == 1 - int(np.floor(np.log10(error))), text
    assert f"{result:g}" == text
    assert f"{result:.3f}".startswith("1.000 ± ")  # an explicit precision is the caller's
    # Trailing zeros stay (they are digits the error supports), and no bare "12346." appears.
    assert str(_fixed_estimate(1.0, 3.9e-7)).startswith("1.00000000 ± 3.9e-07")
    assert str(_fixed_estimate(12345.6, 12.0)).startswith("12346 ± 12 ")
    assert str(_fixed_estimate(0.5, 0.009)).startswith("0.5000 ± 0.0090")
    assert str(_fixed_estimate(2.533, 0.0)).startswith("2.533 ± 0")


def _fixed_estimate(mean, error, count=100.0):
    value = jnp.asarray(mean, jnp.float32)
    return est.Estimate(
        value,
        jnp.asarray(error * np.sqrt(count), jnp.float32),
        jnp.asarray(count),
        jnp.asarray(count),
        jnp.asarray(0.0),
    )


def test_batched_estimates_print(key):
    batch = jax.vmap(lambda a: jaxmc.integrate(lambda u: a * u[0], 2**10, key=key, dimension=1))(
        jnp.arange(6.0)
    )
    text = str(batch)
    assert re.match(r"Estimate batch of shape \(6,\): 0 ± 0, 0\.\d{4} ± 0\.00\d\d, ", text), text
    assert text.count(" ± ") == 4 and "..." in text and "n=1024 each" in text
    assert re.match(r"Estimate batch of shape \(6,\): 0\.00 ± 0, 0\.\d\d ± ", f"{batch:.2f}")
    rgb = jax.vmap(lambda a: jaxmc.integrate(lambda u: a * u, 2**10, key=key, dimension=3))(
        jnp.arange(2.0)
    )
    assert str(rgb).startswith("Estimate batch of shape (2,): [0 ± 0, 0 ± 0, 0 ± 0], [0.")
    bad = jax.vmap(
        lambda t: jaxmc.integrate(
            lambda u: jnp.where(u[0] < t, jnp.nan, u[0]), 2**10, key=key, dimension=1
        )
    )(jnp.array([0.0, 0.5]))
    assert "invalid contributions in all" in str(bad)
    # Inside `jit` an estimate is traced: it prints its shape instead of failing.
    printed = []
    jax.jit(lambda e: printed.append(str(e)) or e.mean)(batch)
    assert printed == ["Estimate(traced: mean float32[6])"]


def test_batched_estimates_with_channels_have_per_estimate_errors(key):
    # count has the batch shape (2,), the mean (2, 3): the batch axis must not meet the channels.
    rgb = jax.vmap(lambda a: jaxmc.integrate(lambda u: a * u, 2**10, key=key, dimension=3))(
        jnp.array([1.0, 2.0])
    )
    one = jaxmc.integrate(lambda u: 2.0 * u, 2**10, key=key, dimension=3)
    np.testing.assert_allclose(rgb.standard_error[1], one.standard_error, rtol=1e-5)
    low, high = rgb.confidence_interval()
    one_low, one_high = one.confidence_interval()
    assert low.shape == (2, 3)
    np.testing.assert_allclose(low[1], one_low, rtol=1e-5)
    np.testing.assert_allclose(high[1], one_high, rtol=1e-5)
