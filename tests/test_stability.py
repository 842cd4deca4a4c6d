"""Stiff and extreme cases: singular integrands, narrow peaks, extreme magnitudes, 1e9 samples,
d = 1000, vanishing pdfs, grazing directions, sharp lobes, tiny and huge cones, roulette at
extreme throughputs, gradients at parameter edges and inverse-CDF sampling at the ends of [0, 1].

Every case states its input and the expected behaviour, and checks finiteness (values and, where
a gradient makes sense, gradients) and correctness: within 5 standard errors of the estimator's
own error bar, or within a stated bound where the error bar cannot be trusted. Most cases run in
float32 and float64 (the `dtype` fixture). Each case records what it measured in `MEASURED`;
`examples/stability_report.py` runs this file and prints those numbers as the table of
docs/stability.md.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
import scipy.special

import jaxmc
from jaxmc import distributions, points, testing, warp
from jaxmc import estimators as est

# (case, dtype name) -> one line of measured numbers, read by examples/stability_report.py.
MEASURED: dict[tuple[str, str], str] = {}

SIGMAS = 5.0


def _name(dtype) -> str:
    return jnp.dtype(dtype).name


def _eps(dtype) -> float:
    return float(jnp.finfo(dtype).eps)


def _record(case: str, dtype, text: str) -> None:
    MEASURED[(case, _name(dtype))] = text


def _finite_estimate(estimate) -> None:
    for leaf in (estimate.mean, estimate.standard_deviation, estimate.count):
        assert bool(jnp.all(jnp.isfinite(leaf))), estimate


def _check_unbiased(case, dtype, estimate, truth, *, rounding=0.0, invalid_allowed=0.0) -> str:
    """Asserts a finite estimate within 5 standard errors (+ `rounding` * |truth|) of `truth`."""
    _finite_estimate(estimate)
    mean = np.asarray(estimate.mean, np.float64)
    error = np.abs(mean - truth)
    bound = SIGMAS * np.asarray(estimate.standard_error, np.float64) + rounding * np.abs(truth)
    assert np.all(error <= bound), (case, mean, truth, estimate.standard_error)
    assert float(estimate.num_invalid) <= invalid_allowed, (case, estimate.num_invalid)
    standard_error = np.asarray(estimate.standard_error, np.float64)
    if np.all(standard_error > 0):
        distance = f"{float(np.max(error / standard_error)):.2g} σ"
    else:
        distance = f"σ = 0, within the rounding bound {_format(np.max(bound))}"
    text = (
        f"{_format(mean)} ± {_format(standard_error)} vs {_format(truth)}"
        f" (|err| = {_format(error)}, {distance})"
    )
    _record(case, dtype, text)
    return text


def _format(value) -> str:
    value = np.asarray(value, np.float64)
    if value.ndim == 0:
        return f"{float(value):.6g}"
    return "[" + ", ".join(f"{float(v):.6g}" for v in value.ravel()) + "]"


def _monte_carlo(integrand, num_samples, key, *, dimension=None, distribution=None, sobol=False):
    """Secondary estimate of `integrand` (a function of u, a `Contribution`, or f(x) with a
    `distribution`) over iid points, or 16 Owen-scrambled Sobol replicates. Cheaper to compile than
    `integrate`, which the streaming-specific cases below use."""
    if distribution is not None:
        contribution = est.importance_sampling(integrand, distribution)
    else:
        contribution = est.as_contribution(integrand, dimension)
    d = contribution.dimension

    # One jitted program: far cheaper to compile than op-by-op dispatch of the vmapped integrand.
    @jax.jit
    def run(key):
        if sobol:
            replicated = points.replicates(key, points.sobol, 16, num_samples // 16, d)
            return est.estimate_replicates(contribution, replicated)
        return est.estimate(contribution, points.independent(key, num_samples, d))

    return run(key)


class _Sampler:
    """A minimal sampler object (what `importance_sampling` asks for) defined by functions."""

    def __init__(self, dimension, sample, pdf):
        self.dimension = dimension
        self.sample = sample
        self.pdf = pdf

    def sample_and_pdf(self, u):
        x = self.sample(u)
        return x, self.pdf(x)


def _power_law(exponent: float) -> _Sampler:
    """Matched sampler of x^(-a) on (0, 1]: x = (1 - u)^(1 / (1 - a)), p = (1 - a) x^(-a).

    Uses 1 - u in (0, 1] so that u = 0 (which point sets produce) maps to x = 1, not to 0.
    """

    def sample(u):
        return (1.0 - u[0]) ** (1.0 / (1.0 - exponent))

    def pdf(x):
        positive = x > 0
        safe = jnp.where(positive, x, 1.0)
        return jnp.where(positive, (1.0 - exponent) * safe ** (-exponent), 0.0)

    return _Sampler(1, sample, pdf)


def _power_law_log_space(exponent: float) -> _Sampler:
    """The same sampler in y = log x (y <= 0): p(y) = (1 - a) exp((1 - a) y); nothing underflows."""

    def sample(u):
        return jnp.log1p(-u[0]) / (1.0 - exponent)

    def pdf(y):
        return (1.0 - exponent) * jnp.exp((1.0 - exponent) * y)

    return _Sampler(1, sample, pdf)


# --- 1. Integrable singularities on [0, 1] ------------------------------------------------------


def _singular(exponent):
    def f(u):
        return u[0] ** (-exponent)

    return f


def _zero_points_bound(num_samples, dtype) -> float:
    """Point sets produce u = 0 exactly with probability 2^-24 (float32) / 2^-53 per sample; a
    singular integrand is inf there, counted invalid. Allow the Poisson mean plus 5 of its sigmas
    plus 1."""
    rate = num_samples * 2.0 ** (-24 if _name(dtype) == "float32" else -53)
    return rate + 5.0 * math.sqrt(rate) + 1.0


def test_singular_inverse_sqrt_uniform(key, dtype):
    """x^(-1/2), uniform: the variance diverges only logarithmically (E f^2 = ∫ 1/x), the CLT still
    holds at rate sqrt(log N / N), so the 5σ test applies. Truth 2."""
    n = 2**21
    result = _monte_carlo(_singular(0.5), n, key, dimension=1)
    _check_unbiased(
        "1a x^-1/2 uniform", dtype, result, 2.0, invalid_allowed=_zero_points_bound(n, dtype)
    )


def test_singular_log_uniform(key, dtype):
    """log x, uniform: finite variance (E log^2 = 2). Truth -1."""
    n = 2**20
    result = _monte_carlo(lambda u: jnp.log(u[0]), n, key, dimension=1)
    _check_unbiased(
        "1b log x uniform", dtype, result, -1.0, invalid_allowed=_zero_points_bound(n, dtype)
    )


def _pareto_bounds(exponent: float, num_samples: int, failure: float) -> tuple[float, float]:
    """Bounds that hold with probability >= 1 - failure for the mean of N draws of U^(-a).

    The variance is infinite (a > 1/2), so the standard error means nothing. With alpha = 1/a,
    P(X > t) = t^(-alpha). Lower side (light tail, X >= 1): mean >= mean of min(X, T), and
    Cantelli bounds that below E min(X, T) - k sd(min(X, T)) / sqrt(N); best T chosen. Upper side:
    with probability >= 1 - N T^(-alpha) no draw exceeds T, then Chebyshev on min(X, T).
    """
    alpha = 1.0 / exponent
    truth = 1.0 / (1.0 - exponent)

    def truncated_moments(t):
        # E min(X, T) = truth - T^(1 - alpha) / (alpha - 1); E min(X, T)^2 = ∫_0^T 2 s P(X > s) ds.
        first = truth - t ** (1.0 - alpha) / (alpha - 1.0)
        second = 1.0 + 2.0 * (t ** (2.0 - alpha) - 1.0) / (2.0 - alpha)
        return first, math.sqrt(max(second - first**2, 0.0))

    k_lower = math.sqrt(2.0 / failure)  # Cantelli: P(below by k sd) <= 1 / (1 + k^2) < failure/2
    lower = max(
        truncated_moments(t)[0] - k_lower * truncated_moments(t)[1] / math.sqrt(num_samples)
        for t in np.geomspace(2.0, 1e12, 400)
    )
    t_upper = (num_samples / (failure / 4.0)) ** exponent
    first, deviation = truncated_moments(t_upper)
    upper = first + math.sqrt(4.0 / failure) * deviation / math.sqrt(num_samples)
    return lower, upper


def test_singular_infinite_variance_uniform(key, dtype):
    """x^(-0.9), uniform: infinite variance, the mean lies in the domain of a stable law of index
    1/0.9 and converges like N^(-0.1). Expected: a finite estimate (and finite, meaningless
    deviation); the 5σ test does NOT apply. Tested honestly: the mean lies within bounds that
    hold with probability >= 0.99 (`_pareto_bounds`), and sits below the truth more often than
    not (the heavy tail is one-sided). Truth 10."""
    n = 2**22
    result = _monte_carlo(_singular(0.9), n, key, dimension=1)
    _finite_estimate(result)
    assert float(result.num_invalid) <= _zero_points_bound(n, dtype)
    lower, upper = _pareto_bounds(0.9, n, 0.01)
    mean = float(result.mean)
    assert lower <= mean <= upper, (mean, lower, upper)
    _record(
        "1c x^-0.9 uniform",
        dtype,
        f"{mean:.6g} ± {float(result.standard_error):.2g} (error bar unreliable) vs 10; "
        f"99% bound [{lower:.3g}, {upper:.3g}]",
    )


@pytest.mark.parametrize("exponent", [0.5, 0.9])
def test_singular_matched_zero_variance(key, dtype, exponent):
    """Matched importance sampling of x^(-a): f/p = 1/(1 - a) for every sample, a zero-variance
    estimator. Expected: exact mean and a standard deviation at rounding level, never NaN.

    For a = 0.9 the samples x = (1 - u)^10 underflow float32 for 1 - u < ~1.6e-4 (flushed
    subnormals): f = inf with pdf = 0 there, so those contributions are counted invalid; the
    same estimator in log space (y = log x) is zero-variance in every dtype.
    """
    truth = 1.0 / (1.0 - exponent)
    n = 2**20
    eps = _eps(dtype)
    if exponent == 0.9:
        sampler = _power_law_log_space(exponent)
        integrand = lambda y: jnp.exp((1.0 - exponent) * y)  # noqa: E731  x^-a dx/dy
    else:
        sampler = _power_law(exponent)
        integrand = _singular_x(exponent)
    result = _monte_carlo(integrand, n, key, distribution=sampler)
    _finite_estimate(result)
    assert float(result.num_invalid) == 0
    assert abs(float(result.mean) - truth) <= 16 * eps * truth
    assert float(result.standard_deviation) <= 16 * eps * truth
    _record(
        f"1d x^-{exponent} matched" + (" (log space)" if exponent == 0.9 else ""),
        dtype,
        f"{float(result.mean):.9g} vs {truth:g}, "
        f"σ/truth = {float(result.standard_deviation) / truth:.2g}",
    )


def _singular_x(exponent):
    def f(x):
        positive = x > 0
        return jnp.where(positive, jnp.where(positive, x, 1.0) ** (-exponent), jnp.inf)

    return f


def test_singular_matched_x_space_underflow(key, dtype):
    """x^(-0.9) with the matched sampler written in x: in float64 zero variance; in float32 the
    samples that underflow to 0 are invalid (counted, entering as 0), a bias of exactly the
    missing mass ∫_0^x_min x^-0.9 = 10 x_min^0.1, which is what the estimate shows."""
    n = 2**20
    result = _monte_carlo(_singular_x(0.9), n, key, distribution=_power_law(0.9))
    _finite_estimate(result)
    invalid_fraction = float(result.num_invalid) / n
    mean = float(result.mean)
    if _name(dtype) == "float64":
        assert invalid_fraction == 0
        assert abs(mean - 10.0) <= 16 * _eps(dtype) * 10.0
    else:
        # Each invalid sample drops its 10: mean = 10 (1 - fraction) up to rounding.
        assert 0 < invalid_fraction < 1e-3
        assert abs(mean - 10.0 * (1.0 - invalid_fraction)) <= 1e-5
    _record(
        "1e x^-0.9 matched in x",
        dtype,
        f"{mean:.9g} vs 10, invalid fraction {invalid_fraction:.3g}",
    )


def test_singular_log_matched(key, dtype):
    """log x with the matched sampler x = (1 - u0)(1 - u1), whose density is -log x: f/p = -1."""

    def sample(u):
        return (1.0 - u[0]) * (1.0 - u[1])

    def pdf(x):
        return jnp.where(x > 0, -jnp.log(jnp.where(x > 0, x, 1.0)), 0.0)

    result = _monte_carlo(jnp.log, 2**20, key, distribution=_Sampler(2, sample, pdf))
    _finite_estimate(result)
    assert float(result.num_invalid) == 0
    assert abs(float(result.mean) + 1.0) <= 16 * _eps(dtype)
    assert float(result.standard_deviation) <= 16 * _eps(dtype)
    _record(
        "1f log x matched",
        dtype,
        f"{float(result.mean):.9g} vs -1, σ = {float(result.standard_deviation):.2g}",
    )


def test_singular_mismatched_finite_variance(key, dtype):
    """x^(-0.9) sampled from the power law of exponent 0.85 (not matched): the weight f/p =
    x^(-0.05) / 0.15 has finite variance (∫ f^2/p = ∫ x^-0.95 / 0.15 < inf), so 5σ applies."""
    n = 2**20
    result = _monte_carlo(_singular_x(0.9), n, key, distribution=_power_law(0.85))
    if _name(dtype) == "float32":
        # x = (1 - u)^(1/0.15) underflows for 1 - u < ~1.4e-6: about 24 float32 values of u.
        allowed = n * 2.0**-24 * 64
    else:
        allowed = 0.0
    _check_unbiased("1g x^-0.9 with p ∝ x^-0.85", dtype, result, 10.0, invalid_allowed=allowed)


# --- 2. Narrow peaks ---------------------------------------------------------------------------


def _gaussian_peak(center: float, width: float, dimension: int):
    def f(x):
        return jnp.prod(
            jnp.exp(-0.5 * ((x - center) / width) ** 2) / (width * math.sqrt(2.0 * math.pi))
        )

    truth = (
        scipy.special.ndtr((1.0 - center) / width) - scipy.special.ndtr(-center / width)
    ) ** dimension
    return f, float(truth)


def _inside_unit_cube(f):
    def g(x):
        inside = jnp.all((x >= 0.0) & (x <= 1.0))
        return jnp.where(inside, f(x), 0.0)

    return g


@pytest.mark.parametrize("width", [1e-2, 1e-4])
def test_narrow_peak_1d_uniform(key, dtype, width):
    """1-D normalised Gaussian of width σ at 0.5, uniform sampling: relative variance
    1/(2 sqrt(pi) σ) (28 at 1e-2, 2821 at 1e-4) is finite, so 5σ holds at N = 2^21."""
    f, truth = _gaussian_peak(0.5, width, 1)
    result = _monte_carlo(f, 2**21, key, dimension=1)
    _check_unbiased(f"2a peak σ={width:g} 1-D uniform", dtype, result, truth)


@pytest.mark.parametrize("width", [1e-2, 1e-4])
@pytest.mark.parametrize("dimension", [1, 5])
def test_narrow_peak_matched(key, dtype, width, dimension):
    """The same peak with `distributions.Normal(0.5, σ)`: f/p = 1 inside the cube (all samples
    are, the inverse CDF is clamped at 5.3σ / 8.3σ), a zero-variance estimator up to rounding of
    the two density evaluations (relative ~ eps z^2 per axis)."""
    f, truth = _gaussian_peak(0.5, width, dimension)
    normal = distributions.Normal(jnp.full((dimension,), 0.5), width)
    result = _monte_carlo(_inside_unit_cube(f), 2**18, key, distribution=normal)
    _finite_estimate(result)
    assert float(result.num_invalid) == 0
    tolerance = 128 * dimension * _eps(dtype)
    assert abs(float(result.mean) - truth) <= tolerance * truth
    assert float(result.standard_deviation) <= tolerance * truth
    _record(
        f"2b peak σ={width:g} {dimension}-D Normal IS",
        dtype,
        f"{float(result.mean):.9g} vs {truth:.9g}, σ = {float(result.standard_deviation):.2g}",
    )


@pytest.mark.parametrize("width", [1e-2, 1e-4])
def test_narrow_peak_5d_uniform_rare_event(key, dtype, width):
    """5-D peaks with uniform sampling are a rare-event regime: the relative variance per sample is
    (1/(2 sqrt(pi) σ))^5 = 1.8e7 (σ = 1e-2) or 1.8e17 (σ = 1e-4), far beyond N = 2^20. Expected:
    a finite estimate and finite error bar that do NOT cover the truth (the error bar cannot warn
    about a peak it never sampled). Tested honestly: Markov's inequality bounds the estimate
    above (P(mean >= 100 truth) <= 1%); for σ = 1e-4 the estimate is below 1e-3 unless a sample
    lands within 6.4σ of the centre (probability 6e-10), so the z-test against the truth fails."""
    f, truth = _gaussian_peak(0.5, width, 5)
    result = _monte_carlo(f, 2**20, key, dimension=5)
    _finite_estimate(result)
    assert float(result.num_invalid) == 0
    mean, error = float(result.mean), float(result.standard_error)
    assert mean <= 100.0 * truth
    if width == 1e-4:
        assert mean < 1e-3
        assert abs(mean - truth) > SIGMAS * error  # the z-test flags the failure
    _record(
        f"2c peak σ={width:g} 5-D uniform",
        dtype,
        f"{mean:.3g} ± {error:.2g} vs {truth:.6g} (rare event; z = "
        f"{abs(mean - truth) / max(error, 1e-300):.2g})",
    )


def test_corner_peak(key, dtype):
    """Peak at the corner (0, 0) in 2-D, σ = 1e-2: a quarter of the Gaussian mass, truth ~ 1/4.
    Uniform sampling (relative variance ~ 3.2e3) and `Normal(0, σ)` importance sampling, where
    f/p is the indicator of the cube (a Bernoulli(1/4) weight): both within 5σ."""
    f, truth = _gaussian_peak(0.0, 1e-2, 2)
    uniform = _monte_carlo(f, 2**21, key, dimension=2)
    _check_unbiased("2d corner peak uniform", dtype, uniform, truth)
    normal = distributions.Normal(jnp.zeros(2), 1e-2)
    matched = _monte_carlo(_inside_unit_cube(f), 2**20, key, distribution=normal)
    _check_unbiased("2d corner peak Normal IS", dtype, matched, truth, rounding=128 * _eps(dtype))


@pytest.mark.parametrize("point_set", ["independent", "sobol"])
def test_discontinuous_ball(key, dtype, point_set):
    """Indicator of the ball of radius 0.4 about the centre of [0,1]^3 (a discontinuous
    integrand), truth 4/3 π 0.4^3; iid and Owen-scrambled Sobol (16 replicates)."""
    truth = 4.0 / 3.0 * math.pi * 0.4**3

    def f(u):
        return jnp.where(jnp.sum((u - 0.5) ** 2) < 0.16, 1.0, 0.0).astype(u.dtype)

    result = _monte_carlo(f, 2**20, key, dimension=3, sobol=point_set == "sobol")
    _check_unbiased(f"2e ball indicator 3-D {point_set}", dtype, result, truth)


# --- 3. Extreme magnitudes ---------------------------------------------------------------------


@pytest.mark.parametrize("magnitude", [1e30, 1e-30])
def test_extreme_magnitudes_integrate(key, dtype, magnitude):
    """f = m (1 + u) with m = 1e30 or 1e-30: truth 1.5 m, deviation m/sqrt(12). In float32 the
    variance (1e59 / 1e-61) is not representable; the stored deviation is, so mean and error stay
    finite and nonzero, and 5σ holds."""
    result = jaxmc.integrate(lambda u: magnitude * (1.0 + u[0]), 2**20, key=key, dimension=1)
    _check_unbiased(f"3a m={magnitude:g} integrate", dtype, result, 1.5 * magnitude)
    deviation = float(result.standard_deviation)
    assert abs(deviation / (magnitude / math.sqrt(12.0)) - 1.0) < 0.01


@pytest.mark.parametrize("magnitude", [1e30, 1e-30])
def test_extreme_magnitudes_combine(key, dtype, magnitude):
    """`combine` of two batches of magnitude m equals `from_contributions` of both together, and a
    batch of 1e30 merged with one of 1e-30 keeps a finite deviation."""
    u = points.independent(key, 2**14, 2)
    first = est.from_contributions(magnitude * (1.0 + u[:, 0]))
    second = est.from_contributions(magnitude * (2.0 + u[:, 1]))
    merged = est.combine(first, second)
    together = est.from_contributions(magnitude * jnp.concatenate([1.0 + u[:, 0], 2.0 + u[:, 1]]))
    _finite_estimate(merged)
    relative_mean = abs(float(merged.mean) / float(together.mean) - 1.0)
    relative_deviation = abs(
        float(merged.standard_deviation) / float(together.standard_deviation) - 1.0
    )
    assert relative_mean <= 8 * _eps(dtype) and relative_deviation <= 64 * _eps(dtype)
    mixed = est.combine(est.from_contributions(1e30 * (1.0 + u[:, 0])), first)
    _finite_estimate(mixed)
    assert float(mixed.standard_deviation) > 0
    _record(
        f"3b m={magnitude:g} combine",
        dtype,
        f"merged vs pooled: mean rel. diff {relative_mean:.2g}, "
        f"σ rel. diff {relative_deviation:.2g}",
    )


def test_extreme_magnitudes_two_channels(key, dtype):
    """One integrand with channels of 1e30 and 1e-30 (RGB-style): each channel is scaled on its own,
    both within 5σ."""
    result = _monte_carlo(
        lambda u: jnp.stack([1e30 * (1.0 + u[0]), 1e-30 * (1.0 + u[0])]), 2**18, key, dimension=1
    )
    _check_unbiased("3c channels 1e30 & 1e-30", dtype, result, np.array([1.5e30, 1.5e-30]))


# --- 4. A billion samples ----------------------------------------------------------------------


@pytest.mark.full_opt
def test_billion_samples_constant_float32(key):
    """10^9 float32 samples of the constant 0.3 (not a power of two) via `integrate`: relative
    error <= 1e-6 (Kahan-compensated merges), deviation at rounding level."""
    result = jaxmc.integrate(lambda u: 0.3 + 0.0 * u[0], 10**9, key=key, dimension=1)
    assert result.mean.dtype == jnp.float32
    truth = float(np.float32(0.3))
    relative = abs(float(result.mean) / truth - 1.0)
    assert relative <= 1e-6
    assert float(result.count) == 1e9 and float(result.standard_deviation) <= 1e-6
    _record(
        "4a 1e9 × constant 0.3",
        jnp.float32,
        f"relative error {relative:.2g}, σ = {float(result.standard_deviation):.2g}",
    )


@pytest.mark.full_opt
def test_billion_samples_random_float32_vs_float64(key):
    """10^9 float32 samples of u^2 (truth 1/3) agree with 2^28 float64 samples within statistical
    error, and each is within 5σ of the truth (float64 is run at 2^28, not 10^9, to keep the file
    fast: it is ~3x slower per sample on CPU)."""

    def f(u):
        return u[0] ** 2

    truth = 1.0 / 3.0
    single = jaxmc.integrate(f, 10**9, key=key, dimension=1)
    _check_unbiased("4b 1e9 × u²", jnp.float32, single, truth)
    with jax.enable_x64(True):
        double = jaxmc.integrate(f, 2**28, key=key, dimension=1)
        _check_unbiased("4b 1e9 × u²", jnp.float64, double, truth)
    difference = abs(float(single.mean) - float(double.mean))
    combined = math.hypot(float(single.standard_error), float(double.standard_error))
    assert difference <= SIGMAS * combined
    MEASURED[("4b 1e9 × u²", "float64")] += (
        f"; |f32 − f64| = {difference:.2g} ({difference / combined:.2g} σ)"
    )


# --- 5. Very high dimension --------------------------------------------------------------------


@pytest.mark.parametrize("point_set", ["independent", "sobol"])
def test_dimension_1000(key, dtype, point_set):
    """prod_j (1 + c (u_j - 1/2)) over d = 1000 with c = 0.1: integral 1, per-sample variance
    (1 + c^2/12)^1000 - 1 = 1.30. iid (2^14 samples) and Owen-scrambled Sobol (16 replicates of
    2^10): 5σ, finite."""

    def f(u):
        return jnp.prod(1.0 + 0.1 * (u - 0.5))

    chosen = points.independent if point_set == "independent" else points.sobol
    result = jaxmc.integrate(f, 2**14, key=key, dimension=1000, points=chosen)
    _check_unbiased(f"5 d=1000 product {point_set}", dtype, result, 1.0)


# --- 6. A pdf that vanishes where f > 0 ---------------------------------------------------------


def test_vanishing_pdf_is_flagged(key, dtype):
    """Samples uniform on [0, 1] but a pdf that says 2 on [0, 1/2) and 0 on [1/2, 1] (a sampler
    whose pdf vanishes where it does sample and f > 0). f(x) = x, truth 1/2. Expected: about half
    the contributions are invalid (counted, entering as 0), the estimate stays finite but is
    biased (E[x/2; x < 1/2] = 1/16), a z-test against the truth rejects it, and
    `testing.chi2_test` rejects the sampler (samples in cells where the pdf has no mass)."""
    sampler = _Sampler(1, lambda u: u[0], lambda x: jnp.where(x < 0.5, 2.0, 0.0).astype(x.dtype))
    n = 2**18
    result = _monte_carlo(lambda x: x, n, key, distribution=sampler)
    _finite_estimate(result)
    invalid = float(result.num_invalid)
    assert abs(invalid / n - 0.5) < 5 * math.sqrt(0.25 / n)
    assert abs(float(result.mean) - 0.5) > SIGMAS * float(result.standard_error)
    samples = jax.vmap(sampler.sample)(points.independent(key, 20000, 1))
    check = testing.chi2_test(np.asarray(samples, np.float64), sampler.pdf, "interval")
    assert not check.passed
    _record(
        "6a pdf = 0 on half the samples",
        dtype,
        f"{float(result.mean):.4g} ± {float(result.standard_error):.2g} vs 0.5, invalid "
        f"{invalid / n:.3f} of N, chi2 passed = {check.passed}",
    )


def test_truncated_support_bias_is_silent_to_num_invalid(key, dtype):
    """A correct sampler of [0, 1/2] (pdf 2 there, 0 elsewhere) used for f = 1 on [0, 1]: it never
    samples where its pdf is 0, so `num_invalid` is 0 and the chi-square test passes — the bias
    (estimate 1/2, truth 1) is visible only to a z-test against a known value."""
    box = distributions.UniformBox([0.0], [0.5])
    result = _monte_carlo(lambda x: jnp.ones((), x.dtype), 2**16, key, distribution=box)
    _finite_estimate(result)
    assert float(result.num_invalid) == 0
    assert abs(float(result.mean) - 1.0) > SIGMAS * float(result.standard_error) + 0.4
    _record(
        "6b support [0, 1/2] for f on [0, 1]",
        dtype,
        f"{float(result.mean):.4g} ± {float(result.standard_error):.2g} vs 1, invalid 0 (silent)",
    )


# --- 7. Grazing directions, frames, degenerate triangles ----------------------------------------


def _grazing(dtype):
    cos_theta = 1e-8
    sin_theta = math.sqrt(1.0 - cos_theta**2)
    return jnp.asarray([sin_theta * 0.6, sin_theta * 0.8, cos_theta], dtype)


def test_grazing_direction_pdfs_and_inverses(dtype):
    """cos θ = 1e-8 (x^2 + y^2 = 1 - 1e-16, which rounds to 1 in float32): every hemisphere pdf is
    finite and >= 0, every inverse finite in [0, 1] and mapping back to within sqrt(eps) of the
    direction (the warps' resolution near the horizon), and the cosine pdf is cos θ / π."""
    v = _grazing(dtype)
    alpha = jnp.asarray(0.5, dtype)
    incident = jnp.asarray([0.0, 0.0, 1.0], dtype)
    pairs = {
        "cosine": (
            warp.square_to_cosine_hemisphere_pdf,
            warp.cosine_hemisphere_to_square,
            warp.square_to_cosine_hemisphere,
        ),
        "uniform": (
            warp.square_to_uniform_hemisphere_pdf,
            warp.uniform_hemisphere_to_square,
            warp.square_to_uniform_hemisphere,
        ),
        "power n=10": (
            lambda x: warp.square_to_power_cosine_hemisphere_pdf(x, 10.0),
            lambda x: warp.power_cosine_hemisphere_to_square(x, 10.0),
            lambda u: warp.square_to_power_cosine_hemisphere(u, 10.0),
        ),
        "ggx": (
            lambda x: warp.square_to_ggx_pdf(x, alpha),
            lambda x: warp.ggx_to_square(x, alpha),
            lambda u: warp.square_to_ggx(u, alpha),
        ),
        "cone 1-cos=1": (
            lambda x: warp.square_to_uniform_cone_pdf(x, one_minus_cos_cutoff=1.0),
            lambda x: warp.uniform_cone_to_square(x, one_minus_cos_cutoff=1.0),
            lambda u: warp.square_to_uniform_cone(u, one_minus_cos_cutoff=1.0),
        ),
    }

    @jax.jit
    def evaluate(v):
        return {
            name: (density(v), inverse(v), forward(inverse(v)))
            for name, (density, inverse, forward) in pairs.items()
        }

    cases = evaluate(v)
    worst = 0.0
    for name, (density, u, back) in cases.items():
        assert bool(jnp.isfinite(density)) and float(density) >= 0, name
        assert bool(jnp.all(jnp.isfinite(u)) & jnp.all((u >= 0) & (u <= 1))), (name, u)
        error = float(jnp.max(jnp.abs(back - v)))
        assert error <= 4 * math.sqrt(_eps(dtype)), (name, back, v)
        worst = max(worst, error)
    # Visible normals seen from +z: m . i = 1e-8 is unreachable from u (it needs
    # 1 - u0 ~ 1e-16), so only finiteness is asked of the inverse, and the density is ~0.
    visible_pdf = warp.square_to_ggx_visible_pdf(v, incident, alpha)
    visible_u = warp.ggx_visible_to_square(v, incident, alpha)
    assert bool(jnp.isfinite(visible_pdf)) and 0 <= float(visible_pdf) <= 1e-6
    assert bool(jnp.all(jnp.isfinite(visible_u)) & jnp.all((visible_u >= 0) & (visible_u <= 1)))
    cosine_pdf = float(cases["cosine"][0])
    assert abs(cosine_pdf - 1e-8 / math.pi) <= 1e-8 / math.pi * 1e-6
    # Grazing incidence for the visible-normal density: finite, and zero at exactly z = 0.
    grazing_incident = _grazing(dtype)
    normals = jax.jit(jax.vmap(lambda u: warp.square_to_ggx_visible(u, grazing_incident, alpha)))(
        points.independent(jax.random.key(3), 4096, 2, dtype=dtype)
    )
    densities = jax.jit(
        jax.vmap(lambda m: warp.square_to_ggx_visible_pdf(m, grazing_incident, alpha))
    )(normals)
    assert bool(jnp.all(jnp.isfinite(normals)) & jnp.all(jnp.isfinite(densities)))
    assert bool(jnp.all(densities >= 0))
    horizon = jnp.asarray([1.0, 0.0, 0.0], dtype)
    assert float(warp.square_to_ggx_visible_pdf(incident, horizon, alpha)) == 0.0
    _record(
        "7a cos θ = 1e-8 pdfs/inverses",
        dtype,
        f"all finite; cosine pdf {cosine_pdf:.6g} (exact {1e-8 / math.pi:.6g}); "
        f"worst round trip {worst:.2g}",
    )


@pytest.mark.parametrize(
    "normal",
    [
        (0.0, 0.0, 1.0),
        (0.0, 0.0, -1.0),
        (1e-8, 0.0, -1.0),
        (0.0, -1e-20, -1.0),
        (3e-4, -2e-4, -1.0),
        (1.0, 0.0, 0.0),
        (1.0, 0.0, -0.0),
    ],
)
def test_coordinate_system_near_poles(dtype, normal):
    """`coordinate_system` for n = ±z exactly, n just off -z (where the naive 1/(1 + z) blows up)
    and n on the equator with z = +0 and -0: orthonormal to 8 eps, right-handed, finite; a ray
    nearly parallel to n has local z ≈ 1 and a finite cosine pdf."""
    n = jnp.asarray(normal, dtype)
    n = n / jnp.linalg.norm(n)
    frame = warp.coordinate_system(n)
    assert bool(jnp.all(jnp.isfinite(frame)))
    gram = frame @ frame.T
    orthonormality = float(jnp.max(jnp.abs(gram - jnp.eye(3, dtype=dtype))))
    assert orthonormality <= 8 * _eps(dtype)
    assert float(jnp.linalg.det(frame)) > 0
    assert float(jnp.max(jnp.abs(frame[2] - n))) == 0.0
    ray = frame[2] + 1e-7 * frame[0]
    ray = ray / jnp.linalg.norm(ray)
    local = warp.to_local(frame, ray)
    expected = jnp.asarray([1e-7, 0.0, 1.0], dtype) / math.sqrt(1.0 + 1e-14)
    assert float(jnp.max(jnp.abs(local - expected))) <= 8 * _eps(dtype)
    assert bool(jnp.isfinite(warp.square_to_cosine_hemisphere_pdf(local)))
    _record(f"7b frame n={normal}", dtype, f"max |F Fᵀ − I| = {orthonormality:.2g}")


@pytest.mark.parametrize("shape", ["collinear", "coincident"])
def test_degenerate_triangle(key, dtype, shape):
    """A triangle of zero area: `square_to_triangle_pdf` is 0 on it; importance sampling of f = 1
    with `UniformTriangle` gives the correct integral 0 (the area) with every contribution counted
    invalid, never inf or NaN; the gradient of the estimate w.r.t. the vertices is finite."""
    p0 = jnp.asarray([0.0, 0.0, 0.0], dtype)
    p1 = jnp.asarray([1.0, 1.0, 1.0], dtype) if shape == "collinear" else p0
    p2 = jnp.asarray([2.0, 2.0, 2.0], dtype) if shape == "collinear" else p0
    x = warp.square_to_triangle(jnp.asarray([0.3, 0.6], dtype), p0, p1, p2)
    assert bool(jnp.all(jnp.isfinite(x)))
    assert float(warp.square_to_triangle_pdf(x, p0, p1, p2)) == 0.0
    u = points.independent(key, 256, 2)

    def mean_of(vertex):
        triangle = distributions.UniformTriangle(vertex, p1, p2)
        contribution = est.importance_sampling(lambda y: jnp.ones((), y.dtype), triangle)
        return est.estimate(contribution, u).mean

    triangle = distributions.UniformTriangle(p0, p1, p2)
    result = est.estimate(est.importance_sampling(lambda y: jnp.ones((), y.dtype), triangle), u)
    _finite_estimate(result)
    assert float(result.mean) == 0.0 and float(result.num_invalid) == 256
    gradient = jax.jit(jax.grad(mean_of))(p0)
    assert bool(jnp.all(jnp.isfinite(gradient)))
    _record(
        f"7c degenerate triangle ({shape})",
        dtype,
        f"estimate {float(result.mean):g} ± {float(result.standard_error):g}, invalid "
        f"{float(result.num_invalid):.0f}/256, gradient finite",
    )


# --- 8. Sharp and rough lobes ------------------------------------------------------------------


def _round_trip_error(distribution, u):
    samples = jax.jit(jax.vmap(distribution.sample))(u)
    back = jax.jit(jax.vmap(distribution.inverse))(samples)
    return samples, float(jnp.max(jnp.abs(back - u)))


def test_power_cosine_exponent_1e5(key, dtype):
    """Power-cosine lobe with n = 1e5 (θ ~ 3e-3): samples are unit vectors, the pdf is finite and
    positive at every sample (peak (n+1)/(2π) = 1.6e4), the inverse round trip is exact to 1e-4 in
    u (float32: cos^(n+1) amplifies the rounding of z by n), and the moments agree with the
    closed forms within 5σ: E[cos θ] = (n+1)/(n+2), E[sin^2 θ] = 2/(n+3)."""
    exponent = 1e5
    lobe = distributions.PowerCosineLobe.from_exponent(jnp.asarray(exponent, dtype))
    u = points.independent(key, 2**16, 2)
    samples, round_trip = _round_trip_error(lobe, u)
    densities = jax.jit(jax.vmap(lobe.pdf))(samples)
    assert bool(
        jnp.all(jnp.isfinite(samples)) & jnp.all(densities > 0) & jnp.all(jnp.isfinite(densities))
    )
    assert float(jnp.max(jnp.abs(jnp.linalg.norm(samples, axis=1) - 1.0))) <= 4 * _eps(dtype)
    assert round_trip <= (1e-4 if _name(dtype) == "float32" else 1e-9)
    sin_squared = _monte_carlo(
        lambda x: (x[0] ** 2 + x[1] ** 2) * lobe.pdf(x), 2**20, key, distribution=lobe
    )
    _check_unbiased(
        "8a power cosine n=1e5 E[sin²θ]",
        dtype,
        sin_squared,
        2.0 / (exponent + 3.0),
        rounding=64 * _eps(dtype),
    )
    MEASURED[("8a power cosine n=1e5 E[sin²θ]", _name(dtype))] += f"; round trip {round_trip:.2g}"


@pytest.mark.parametrize("alpha", [1e-4, 1.0])
def test_ggx_extreme_roughness(key, dtype, alpha):
    """GGX normals at α = 1e-4 (near-mirror) and 1: finite unit samples with positive pdf, the
    inverse round trip to 64 eps·(1 + 1/(1-u0)), and E[sin^2 θm] under D(m) cos θm within 5σ of
    the closed form α^2 (1/b - log(α^2)/b^2), b = α^2 - 1 (1/2 at α = 1)."""
    ggx = distributions.GGX(jnp.asarray(alpha, dtype))
    u = points.independent(key, 2**16, 2)
    samples, _ = _round_trip_error(ggx, u)
    back = jax.jit(jax.vmap(ggx.inverse))(samples)
    allowed = 64 * _eps(dtype) * (1.0 + 1.0 / (1.0 - u[:, :1]))
    round_trip = float(jnp.max(jnp.abs(back - u) / allowed))
    densities = jax.jit(jax.vmap(ggx.pdf))(samples)
    assert bool(jnp.all(jnp.isfinite(samples)) & jnp.all(jnp.isfinite(densities)))
    assert bool(jnp.all(densities > 0))
    assert round_trip <= 1.0
    if alpha == 1.0:
        truth = 0.5
    else:
        b = alpha**2 - 1.0
        truth = alpha**2 * (1.0 / b - math.log(alpha**2) / b**2)
    moment = _monte_carlo(
        lambda m: (m[0] ** 2 + m[1] ** 2) * ggx.pdf(m), 2**20, key, distribution=ggx
    )
    _check_unbiased(
        f"8b GGX α={alpha:g} E[sin²θm]", dtype, moment, truth, rounding=64 * _eps(dtype)
    )


# --- 9. Sphere lights: tiny and huge cones ------------------------------------------------------


@pytest.mark.parametrize("radius, distance", [(1e-5, 1.0), (1e3, 1000.5)])
def test_sphere_light_cone(key, dtype, radius, distance):
    """A sphere light of radius r at distance d, seen facing its centre: the cone has
    sin^2 α = (r/d)^2 and 1 − cos α = s / (1 + sqrt(1 − s)) (no cancellation; the naive
    1 − sqrt(1 − s) is 0 in float32 at r/d = 1e-5). Irradiance E = π L sin^2 α (L = 1) by
    `integrate` of cos θ with the cone distribution: within 5σ (+ the rounding of r/d, amplified by
    the condition number s / (2 sqrt(1 − s) (1 − cos α)) for the huge cone)."""
    cone = distributions.UniformCone.subtending_sphere(
        jnp.asarray(radius, dtype), jnp.asarray(distance, dtype)
    )
    s = (radius / distance) ** 2
    exact_extent = s / (1.0 + math.sqrt(1.0 - s))
    condition = 1.0 + s / (2.0 * math.sqrt(1.0 - s) * exact_extent)
    extent_error = abs(float(cone.one_minus_cos_cutoff) / exact_extent - 1.0)
    assert extent_error <= 8 * _eps(dtype) * condition
    naive = float(1.0 - jnp.sqrt(1.0 - jnp.asarray(s, dtype)))
    result = jaxmc.integrate(lambda x: x[2], 2**18, key=key, distribution=cone)
    assert float(result.num_invalid) == 0
    _check_unbiased(
        f"9 sphere r={radius:g} d={distance:g} E=π sin²α",
        dtype,
        result,
        math.pi * s,
        rounding=16 * _eps(dtype) * condition,
    )
    MEASURED[(f"9 sphere r={radius:g} d={distance:g} E=π sin²α", _name(dtype))] += (
        f"; 1−cos α rel. err {extent_error:.2g} "
        f"(naive 1 − √(1 − s): {naive:.3g} vs {exact_extent:.6g})"
    )


# --- 10. Russian roulette and splitting at extreme throughputs ----------------------------------


@pytest.mark.parametrize("throughput", [1e-20, 1e20])
def test_roulette_extreme_throughput(key, dtype, throughput):
    """Contribution F = t (1 + u0) with throughput t = 1e-20 or 1e20, roulette with the clamped
    survival probability q = clip(t, 0.05, 1) (0.05 or 1); F/q neither underflows nor overflows:
    5σ of 1.5 t. Splitting by 2.5 of the same F: 5σ."""
    contribution = est.as_contribution(lambda u: throughput * (1.0 + u[0]), 1)
    q = float(np.clip(throughput, 0.05, 1.0))
    rouletted = est.russian_roulette(contribution, q)
    result = _monte_carlo(rouletted, 2**20, key)
    _check_unbiased(f"10a roulette t={throughput:g} q={q:g}", dtype, result, 1.5 * throughput)
    split = _monte_carlo(est.splitting(contribution, 2.5), 2**18, key)
    _check_unbiased(f"10b splitting ×2.5 t={throughput:g}", dtype, split, 1.5 * throughput)


def test_roulette_throughput_dependent(key, dtype):
    """F = 10^(40 u0 - 20), spanning 1e-20 ... 1e20 within one estimate, with q = clip(F, 0.05, 1)
    read from the same u: truth (1e20 - 1e-20) / (40 ln 10), 5σ; F^2 would overflow float32, the
    stored deviation does not."""

    def throughput(u):
        return jnp.exp((40.0 * u[0] - 20.0) * math.log(10.0))

    contribution = est.as_contribution(throughput, 1)
    rouletted = est.russian_roulette(contribution, lambda u: jnp.clip(throughput(u), 0.05, 1.0))
    result = _monte_carlo(rouletted, 2**20, key)
    truth = (1e20 - 1e-20) / (40.0 * math.log(10.0))
    _check_unbiased("10c roulette q = clip(F, .05, 1), F ∈ [1e-20, 1e20]", dtype, result, truth)


# --- 11. Gradients at the edges ----------------------------------------------------------------


def _finite_difference(function, value, dtype, relative_step=1e-6):
    step = relative_step * max(abs(value), 1e-300)
    compiled = jax.jit(function)
    upper = compiled(jnp.asarray(value + step, dtype))
    lower = compiled(jnp.asarray(value - step, dtype))
    return (upper - lower) / (2.0 * step)


def _check_gradient(case, dtype, function, value):
    """Gradient finite in every dtype; equal to central differences (relative 1e-5) in float64."""
    gradient = float(jax.jit(jax.grad(function))(jnp.asarray(value, dtype)))
    assert math.isfinite(gradient), case
    text = f"grad {gradient:.6g}"
    if _name(dtype) == "float64":
        reference = float(_finite_difference(function, value, dtype))
        assert abs(gradient - reference) <= 1e-5 * abs(reference) + 1e-300, (gradient, reference)
        text += (
            f", finite difference {reference:.6g} (rel. diff {abs(gradient / reference - 1):.2g})"
        )
    _record(case, dtype, text)


def test_gradient_power_cosine_log_exponent(key, dtype):
    """d/d(log n) of the IS estimate of ∫ cos^m θ dω (m = 1e5) sampled from the lobe with
    log n = log(1e5 * 1.1), fixed uniforms: finite; float64 matches finite differences."""
    u = points.independent(key, 4096, 2)

    def estimate(log_exponent):
        lobe = distributions.PowerCosineLobe(log_exponent)
        integrand = lambda x: jnp.exp(1e5 * jnp.log(jnp.maximum(x[2], 1e-30)))  # noqa: E731
        return est.estimate(est.importance_sampling(integrand, lobe), u).mean

    _check_gradient("11a ∂/∂ log n, n = 1.1e5", dtype, estimate, math.log(1.1e5))


def test_gradient_ggx_alpha(key, dtype):
    """d/dα of the IS estimate of ∫ D(m; 1.5e-4) cos θm dω (= 1) from `GGX(α)` samples at
    α = 1e-4, fixed uniforms: finite; float64 matches finite differences."""
    u = points.independent(key, 4096, 2)
    target = jnp.asarray(1.5e-4, dtype)

    def estimate(alpha):
        ggx = distributions.GGX(alpha)
        return est.estimate(
            est.importance_sampling(lambda m: warp.square_to_ggx_pdf(m, target), ggx), u
        ).mean

    _check_gradient("11b ∂/∂α GGX, α = 1e-4", dtype, estimate, 1e-4)


def test_gradient_cone_extent(key, dtype):
    """d/dt of the irradiance estimate through a cone of extent t = 1 − cos θmax = 1e-10: the
    estimate is 2π t mean(1 − u0 t), so the derivative is ~2π; finite, and equal to finite
    differences in float64. Also d/dr through `subtending_sphere` at r = 1e-5: 2π r."""
    u = points.independent(key, 4096, 2)

    def estimate(extent):
        cone = distributions.UniformCone(one_minus_cos_cutoff=extent)
        return est.estimate(est.importance_sampling(lambda x: x[2], cone), u).mean

    _check_gradient("11c ∂/∂(1−cos θmax) at 1e-10", dtype, estimate, 1e-10)

    def through_radius(radius):
        cone = distributions.UniformCone.subtending_sphere(radius, jnp.ones((), radius.dtype))
        return est.estimate(est.importance_sampling(lambda x: x[2], cone), u).mean

    gradient = float(jax.jit(jax.grad(through_radius))(jnp.asarray(1e-5, dtype)))
    assert abs(gradient / (2.0 * math.pi * 1e-5) - 1.0) <= 1e-4
    MEASURED[("11c ∂/∂(1−cos θmax) at 1e-10", _name(dtype))] += (
        f"; ∂E/∂r at r=1e-5: {gradient:.6g} (2πr = {2 * math.pi * 1e-5:.6g})"
    )


def test_gradient_normal_scale(key, dtype):
    """d/d(scale) of the IS estimate of a Gaussian peak of width 1e-4 with `Normal(0.5, s)`,
    s = 1.5e-4: finite; float64 matches finite differences."""
    u = points.independent(key, 4096, 1)
    f, _ = _gaussian_peak(0.5, 1e-4, 1)

    def estimate(scale):
        normal = distributions.Normal(jnp.full((1,), 0.5, scale.dtype), scale)
        return est.estimate(est.importance_sampling(f, normal), u).mean

    _check_gradient("11d ∂/∂scale Normal, s = 1.5e-4", dtype, estimate, 1.5e-4)


# --- 12. Inverse CDF by root finding at the ends and on flat stretches --------------------------


def _gap_distribution(dtype, method):
    """Density 1/0.7 on [0, 0.3] ∪ [0.6, 1], 0 on the gap (0.3, 0.6): a CDF with a flat stretch."""

    def cdf(x):
        return (jnp.clip(x, 0.0, 0.3) + jnp.clip(x - 0.6, 0.0, 0.4)) / 0.7

    def pdf(x):
        return jnp.where((x <= 0.3) | (x >= 0.6), 1.0 / 0.7, 0.0).astype(x.dtype)

    return distributions.InverseCDF(
        cdf, pdf, jnp.asarray(0.0, dtype), jnp.asarray(1.0, dtype), method=method
    )


@pytest.mark.parametrize("method", ["bisection", "newton"])
def test_inverse_cdf_ends(dtype, method):
    """`InverseCDF` at u = 0, u = eps/2, u = 1 − eps, exactly at the CDF level 3/7 of the flat
    stretch (any x in [0.3, 0.6] is a root) and at u = 1/2: x is finite and in [low, high],
    x(0) = low, and CDF(x) = u within 32 eps; both methods."""
    distribution = _gap_distribution(dtype, method)
    eps = _eps(dtype)
    u = jnp.asarray([0.0, 0.5 * eps, 1.0 - eps, 0.3 / 0.7, 0.5], dtype)
    x = jax.jit(jax.vmap(lambda v: distribution.sample(v[None])))(u)
    assert bool(jnp.all(jnp.isfinite(x)) & jnp.all((x >= 0.0) & (x <= 1.0)))
    worst = float(jnp.max(jnp.abs(jax.vmap(distribution.normalized_cdf)(x) - u)))
    assert worst <= 32 * eps
    assert float(x[0]) == 0.0
    assert 0.3 - 32 * eps <= float(x[3]) <= 0.6 + 32 * eps
    _record(
        f"12a InverseCDF {method} ends",
        dtype,
        f"max |CDF(x) − u| = {worst:.2g}; x(0) = {float(x[0]):g}, x(1−eps) = {float(x[2]):.9g}, "
        f"x(3/7) = {float(x[3]):.6g}",
    )


@pytest.mark.parametrize("method", ["bisection", "newton"])
def test_inverse_cdf_flat_stretch(key, dtype, method):
    """Both methods on a CDF with a flat stretch (pdf 0 on (0.3, 0.6)), 512 random u: finite, in
    range, CDF(x) = u within 32 eps, and no sample strictly inside the gap (pdf > 0 at every
    sample). Newton is safeguarded by bisection inside the table bracket, so F' = 0 does not
    stop it."""
    distribution = _gap_distribution(dtype, method)
    eps = _eps(dtype)
    u = points.independent(key, 512, 1)[:, 0]
    x = jax.jit(jax.vmap(lambda v: distribution.sample(v[None])))(u)
    assert bool(jnp.all(jnp.isfinite(x)) & jnp.all((x >= 0.0) & (x <= 1.0)))
    worst = float(jnp.max(jnp.abs(jax.vmap(distribution.normalized_cdf)(x) - u)))
    assert worst <= 32 * eps
    assert bool(jnp.all(jax.vmap(distribution.pdf)(x) > 0))
    _record(
        f"12b InverseCDF {method}, flat stretch",
        dtype,
        f"512 u: max |CDF(x) − u| = {worst:.2g}, none in the gap",
    )


def test_inverse_cdf_flat_stretch_newton_just_below(dtype):
    """Newton on the same CDF for u just below the flat level (u = 0.428 < 3/7): the table bracket
    straddles the kink at 0.3 and the interpolated guess lands in the gap, where F' = 0, so plain
    Newton cannot move (it used to report failure). The safeguard bisects there: the solve must
    succeed, `sample` must not raise, and x = 0.7 u within 32 eps, as bisection gives."""
    newton = _gap_distribution(dtype, "newton")
    bisection = _gap_distribution(dtype, "bisection")
    u = jnp.asarray([0.428], dtype)
    eps = _eps(dtype)
    solution = jax.jit(lambda v: newton.solve(v))(u)
    assert bool(solution.result == optx.RESULTS.successful)
    x = float(jax.block_until_ready(jax.jit(lambda v: newton.sample(v))(u)))
    reference = float(jax.jit(lambda v: bisection.sample(v))(u))
    assert abs(x - 0.7 * 0.428) <= 32 * eps
    assert abs(reference - 0.7 * 0.428) <= 32 * eps
    _record(
        "12c InverseCDF newton, u just below a flat stretch",
        dtype,
        f"newton x = {x:.9g} in {int(solution.stats['num_steps'])} steps; "
        f"bisection x = {reference:.9g} (exact {0.7 * 0.428:.9g})",
    )
