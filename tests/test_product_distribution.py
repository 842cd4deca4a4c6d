"""`distributions.Product`: independent coordinates, concatenated samples, product densities."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmc import distributions, estimators, points, testing


def _grid(dtype):
    return distributions.Product(
        [
            distributions.PiecewiseConstant1D(jnp.asarray([1.0, 3.0, 0.5, 2.0], dtype)),
            distributions.UniformBox(jnp.zeros(2, dtype), jnp.asarray([1.0, 2.0], dtype)),
            distributions.PiecewiseConstant1D(jnp.asarray([0.0, 1.0], dtype)),
        ]
    )


def test_shapes_dimension_and_measure(dtype):
    product = _grid(dtype)
    assert product.dimension == 4 and product.measure == "lebesgue"
    x, density = product.sample_and_pdf(jnp.asarray([0.3, 0.6, 0.2, 0.9], dtype))
    assert x.shape == (4,) and x.dtype == dtype
    np.testing.assert_allclose(density, product.pdf(x), rtol=1e-6)


def test_pdf_is_the_product_of_the_factors(dtype):
    product = _grid(dtype)
    x = jnp.asarray([0.3, 0.5, 1.5, 0.75], dtype)
    first, box, last = product.components
    expected = first.pdf(x[0]) * box.pdf(x[1:3]) * last.pdf(x[3])
    np.testing.assert_allclose(product.pdf(x), expected, rtol=1e-6)
    # 1/sum-normalised: 3 / (6.5/4), box 1/2, last 1 / (1/2)
    np.testing.assert_allclose(expected, 3 / 6.5 * 4 * 0.5 * 2, rtol=1e-6)
    # A zero factor (the last component's empty first bin) makes the density 0.
    assert float(product.pdf(x.at[3].set(0.25))) == 0.0


def test_inverse_round_trip(key):
    product = distributions.Product(
        [distributions.PiecewiseConstant1D(jnp.asarray([1.0, 2.0, 3.0])) for _ in range(3)]
    )
    u = points.independent(key, 256, 3)
    x = jax.vmap(product.sample)(u)
    np.testing.assert_allclose(jax.vmap(product.inverse)(x), u, atol=2e-6)


def test_normalised_and_unbiased_for_importance_sampling(key):
    # f(x) = prod_i g(x_i) sampled from the product of the g's tabulated on bins: an unbiased
    # estimate within 5 standard errors of the exact integral.
    bins = 32
    midpoints = (jnp.arange(bins, dtype=jnp.float32) + 0.5) / bins
    factor = lambda t: 1.0 / (0.05 + (t - 0.3) ** 2)  # noqa: E731
    product = distributions.Product(
        [distributions.PiecewiseConstant1D(factor(midpoints)) for _ in range(3)]
    )
    exact = (np.arctan(0.7 / np.sqrt(0.05)) + np.arctan(0.3 / np.sqrt(0.05))) / np.sqrt(0.05)
    contribution = estimators.importance_sampling(lambda x: jnp.prod(factor(x)), product)
    result = estimators.estimate(contribution, points.independent(key, 2**16, 3))
    assert abs(float(result.mean) - exact**3) < 5 * float(result.standard_error)
    # Its variance is far below uniform sampling's (the point of a separable density).
    uniform = estimators.estimate(
        estimators.as_contribution(lambda u: jnp.prod(factor(u)), 3),
        points.independent(key, 2**16, 3),
    )
    assert float(result.standard_error) < 0.1 * float(uniform.standard_error)


def test_normalisation_by_quadrature():
    product = distributions.Product(
        [
            distributions.PiecewiseConstant1D(jnp.asarray([1.0, 5.0, 2.0])),
            distributions.PiecewiseConstant1D(jnp.asarray([0.5, 0.0, 3.0, 1.0])),
        ]
    )
    testing.pdf_normalization(product.pdf, testing.BoxDomain((0.0, 0.0), (1.0, 1.0))).check()


def test_bad_components():
    with pytest.raises(ValueError, match="at least one"):
        distributions.Product([])
    with pytest.raises(ValueError, match="must be distributions"):
        distributions.Product([1.0])
    with pytest.raises(ValueError, match="Lebesgue"):
        distributions.Product(
            [distributions.UniformBox([0.0], [1.0]), distributions.UniformSphere()]
        )
    with pytest.raises(ValueError, match="uniforms of shape"):
        _grid(jnp.float32).sample(jnp.zeros(3))
    with pytest.raises(ValueError, match="expects shape"):
        _grid(jnp.float32).pdf(jnp.zeros(3))
