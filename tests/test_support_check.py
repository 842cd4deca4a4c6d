"""`testing.support_coverage`: a proposal whose pdf vanishes where the integrand does not is
flagged, with the missed integral within 5 standard errors of the exact value; proposals that
cover the integrand's support pass."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from jaxmc import distributions, testing

ONE = lambda x: jnp.ones(())  # noqa: E731


@pytest.mark.parametrize(
    ("proposal", "domain", "measure", "missed"),
    [
        # The three cases: f = 1 on [0, 1] with a box on [0, 0.5] (IS gives 0.5 ± 0),
        # f = 1 on the sphere with cosine sampling (IS gives 2 pi for 4 pi), and a
        # piecewise-constant proposal with a zero bin (IS gives 0.75 ± 0).
        (distributions.UniformBox([0.0], [0.5]), "interval", 1.0, 0.5),
        (distributions.CosineHemisphere(), "sphere", 4.0 * math.pi, 2.0 * math.pi),
        (distributions.PiecewiseConstant1D([1.0, 0.0, 1.0, 1.0]), "interval", 1.0, 0.25),
    ],
    ids=["box_half", "cosine_on_sphere", "piecewise_zero_bin"],
)
def test_support_miss_is_flagged_with_the_missed_mass(proposal, domain, measure, missed):
    result = testing.support_coverage(ONE, proposal, domain)
    assert not result.passed and result.num_witnesses > 0, result.message
    assert result.domain_measure == pytest.approx(measure)
    # f = 1, so the missed integral is the uncovered measure; both within 5 standard errors.
    assert abs(result.uncovered_integral - missed) <= 5.0 * result.uncovered_integral_error
    assert abs(result.uncovered_measure - missed) <= 5.0 * result.uncovered_measure_error
    assert result.uncovered_integral_error > 0.0
    with pytest.raises(AssertionError, match="pdf = 0 and f != 0"):
        result.check()


@pytest.mark.parametrize(
    ("integrand", "proposal", "domain"),
    [
        (ONE, distributions.UniformBox([0.0], [1.0]), "interval"),
        (ONE, distributions.UniformSphere(), "sphere"),
        (ONE, distributions.PiecewiseConstant1D([1.0, 0.5, 1.0, 2.0]), "interval"),
        (lambda x: jnp.sum(x**2), distributions.Normal(jnp.zeros(3)), (np.zeros(3), np.ones(3))),
        # pdf = 0 on the lower hemisphere, but so is f: nothing is missed.
        (lambda x: jnp.maximum(x[2], 0.0), distributions.CosineHemisphere(), "sphere"),
        # A zero bin where f vanishes is fine too.
        (
            lambda x: jnp.where((x >= 0.25) & (x < 0.5), 0.0, 1.0),
            distributions.PiecewiseConstant1D([1.0, 0.0, 1.0, 1.0]),
            "interval",
        ),
    ],
    ids=["box", "sphere", "piecewise", "normal_on_cube", "cosine_clamped", "piecewise_zero_f"],
)
def test_covering_proposals_pass(integrand, proposal, domain):
    result = testing.support_coverage(integrand, proposal, domain).check()
    assert result.num_witnesses == 0 and result.num_nonfinite == 0
    assert float(np.max(np.abs(result.uncovered_integral))) == 0.0


def test_cosine_clamped_reports_the_uncovered_half_of_the_sphere():
    """The uncovered measure is reported even when f vanishes there (it passes)."""
    result = testing.support_coverage(
        lambda x: jnp.maximum(x[2], 0.0), distributions.CosineHemisphere(), "sphere"
    )
    assert result.passed
    assert abs(result.uncovered_measure - 2.0 * math.pi) <= 5.0 * result.uncovered_measure_error


def test_channels_and_hemisphere_domain():
    """Vector integrands give per-channel missed integrals; the hemisphere has measure 2 pi."""
    result = testing.support_coverage(
        lambda x: jnp.stack([jnp.ones(()), x[2]]),
        distributions.UniformCone(math.cos(0.5)),
        "hemisphere",
    )
    assert not result.passed and result.uncovered_integral.shape == (2,)
    assert result.domain_measure == pytest.approx(2.0 * math.pi)
    # Outside the cone of half-angle 0.5: solid angle 2 pi cos(0.5); integral of z: pi cos^2(0.5).
    exact = np.array([2.0 * math.pi * math.cos(0.5), math.pi * math.cos(0.5) ** 2])
    assert np.all(
        np.abs(result.uncovered_integral - exact) <= 5.0 * result.uncovered_integral_error
    )


def test_nonfinite_values_fail():
    result = testing.support_coverage(
        lambda x: jnp.where(x < 0.5, jnp.nan, 1.0),
        distributions.PiecewiseConstant1D([1.0, 1.0]),
        "interval",
    )
    assert not result.passed and result.num_nonfinite > 0
    assert "NaN or infinite" in result.message


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="samples have shape"):
        testing.support_coverage(ONE, distributions.UniformBox([0.0], [1.0]), "square")
    with pytest.raises(ValueError, match="unknown domain"):
        testing.support_coverage(ONE, distributions.UniformSphere(), "cube")
    with pytest.raises(ValueError, match="num_points"):
        testing.support_coverage(ONE, distributions.UniformSphere(), "sphere", num_points=1)
