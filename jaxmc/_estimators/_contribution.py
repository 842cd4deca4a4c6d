"""Contributions: estimators as pure functions of primary-sample-space uniforms `u`."""

from __future__ import annotations

import operator
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ._estimate import Estimate, from_contributions, from_replicates


class Contribution(eqx.Module):
    """A primary estimator: a function of `dimension` uniforms whose expectation is the integral.

    Calling it on one `u` of shape `(dimension,)` gives one contribution of shape `(*channels)`;
    every estimator in `jaxmc.estimators` takes contributions and returns a new one, so they
    compose (antithetic of an importance-sampled integrand, Russian roulette of a MIS estimate).
    `jaxmc.integrate` and `estimate` average them over point sets.

    Attributes:
        function: `u (dimension,) -> value (*channels)`.
        dimension: uniforms consumed per contribution (static).
        evaluations: integrand evaluations per contribution (static; 2 for antithetic pairs,
            the number of strata for `stratify`, ...), so reports can count cost honestly.
    """

    function: Callable[[Array], Array]
    # NumPy and other integer-like counts become Python ints; the rest is left for the check.
    dimension: int = eqx.field(static=True, converter=lambda value: _index_or_same(value))
    evaluations: int = eqx.field(
        static=True, default=1, converter=lambda value: _index_or_same(value)
    )

    def __check_init__(self):
        if (
            not isinstance(self.dimension, int)
            or isinstance(self.dimension, bool)
            or self.dimension < 1
        ):
            raise ValueError(f"dimension must be a positive int, got {self.dimension!r}")
        if (
            not isinstance(self.evaluations, int)
            or isinstance(self.evaluations, bool)
            or self.evaluations < 1
        ):
            raise ValueError(f"evaluations must be a positive int, got {self.evaluations!r}")

    # A plain `Array`: the check below names the expected shape, a type-check error would not.
    def __call__(self, u: Array) -> Array:
        if jnp.shape(u) != (self.dimension,) or not jnp.issubdtype(
            jnp.result_type(u), jnp.floating
        ):
            raise ValueError(
                f"a contribution of dimension {self.dimension} takes floating-point u of shape "
                f"({self.dimension},), got {jnp.result_type(u)}{list(jnp.shape(u))}"
            )
        return jnp.asarray(self.function(u))


def _index_or_same(value):
    """`operator.index(value)` for integer-like values except bool, else `value` unchanged."""
    if isinstance(value, bool) or not hasattr(type(value), "__index__"):
        return value
    try:
        return operator.index(value)
    except TypeError:
        return value


def as_contribution(integrand: Any, dimension: int | np.integer | None = None) -> Contribution:
    """Wrap `integrand(u)` on the unit cube [0,1)^dimension (Lebesgue measure) as a `Contribution`.

    A `Contribution` passes through unchanged (its own dimension must agree if one is given).
    `dimension` may be any integer-like value (a NumPy integer); bool and floats are rejected.
    """
    if dimension is not None:
        dimension = _index_or_same(dimension)
    if isinstance(integrand, Contribution):
        if dimension is not None and dimension != integrand.dimension:
            raise ValueError(
                f"dimension={dimension} disagrees with the contribution's {integrand.dimension}"
            )
        return integrand
    if dimension is None:
        raise ValueError("a plain integrand needs `dimension` (uniforms per sample)")
    return Contribution(integrand, dimension)


def _safe_ratio(value: Array, density: Array) -> Array:
    """value / density with the double-where idiom.

    NaN (counted as invalid) where density <= 0 but value != 0.
    """
    positive = density > 0
    safe_density = jnp.where(positive, density, jnp.ones_like(density))
    density_b = jnp.reshape(positive, positive.shape + (1,) * (value.ndim - positive.ndim))
    safe_b = jnp.reshape(safe_density, density_b.shape)
    ratio = jnp.where(density_b, value / safe_b, jnp.zeros_like(value))
    # A zero pdf where f != 0 is a bias, not a zero: mark it so `Estimate.num_invalid` shows it.
    bias = (~density_b) & (value != 0)
    return jnp.where(bias, jnp.full_like(value, jnp.nan), ratio)


def importance_sampling(
    integrand: Callable[[Any], Array], distribution: Any, *, checks: bool = False
) -> Contribution:
    """The primary estimator f(X)/p(X) with X drawn from `distribution`.

    `distribution` is any object with `dimension` and `sample_and_pdf(u) -> (x, pdf)` (every
    `jaxmc.distributions` class); the integral is over the distribution's measure (Lebesgue, area,
    solid angle). Where `pdf <= 0` (negative and NaN included) and `f != 0` the contribution is
    invalid (NaN, counted by `Estimate.num_invalid`, entering as 0): such a sampler cannot be
    unbiased for this integrand. Gradients stay finite through the double-`where` guard.

    Support: where the distribution never samples (pdf = 0 on a region where f != 0) nothing is
    invalid and the estimate is confidently wrong (it misses that region's integral); check a
    proposal with `jaxmc.testing.support_coverage(f, distribution, domain)`.

    Args:
        integrand: `f(x)`, output shape `(*channels)`.
        distribution: the sampler; its pdf must be a scalar (shape `()`) per sample.
        checks: if True, a negative, NaN or infinite pdf raises at run time (`eqx.error_if`)
            instead of being counted; combine with `checked` to also check `u`.
    """
    _check_distribution(distribution)

    def contribution(u):
        x, density = distribution.sample_and_pdf(u)
        density = jnp.asarray(density)
        if density.shape != ():
            raise ValueError(
                f"{type(distribution).__name__}.sample_and_pdf must return a scalar pdf, got "
                f"shape {density.shape}"
            )
        if checks:
            density = eqx.error_if(
                density,
                ~((density >= 0) & jnp.isfinite(density)),
                "jaxmc importance_sampling (checks=True): the distribution returned a negative, "
                "NaN or infinite pdf",
            )
        return _safe_ratio(jnp.asarray(integrand(x)), density)

    return Contribution(contribution, int(distribution.dimension))


def _check_distribution(distribution: Any) -> None:
    if not (
        hasattr(distribution, "dimension")
        and callable(getattr(distribution, "sample_and_pdf", None))
    ):
        raise TypeError(
            "distribution must have `dimension` and `sample_and_pdf(u) -> (x, pdf)` (e.g. a "
            f"jaxmc.distributions class), got {type(distribution).__name__}"
        )


def checked(contribution: Contribution, *, finite_values: bool = False) -> Contribution:
    """The same contribution, with run-time checks of its input (opt-in debugging mode).

    Warps and contributions are unchecked pure maps: a `u` outside [0, 1)^d or a NaN `u` (from a
    hand-made point set, or a bug in a composed estimator) gives finite garbage or NaN silently.
    The wrapped contribution raises through `equinox.error_if` (under `jit`, `vmap`, `scan`, at
    run time, as a `RuntimeError` whose message contains "jaxmc checked") when `u` is not
    finite or not in [0, 1)^d, and, with `finite_values=True`, when the contribution itself is NaN
    or inf (which `Estimate.num_invalid` would otherwise count). Values are unchanged where the
    checks pass; the cost is one reduction and a branch per sample. For pdf checks build the
    contribution with `importance_sampling(..., checks=True)`; `integrate(..., checks=True)`
    does both.

    Args:
        contribution: a `Contribution` of dimension d.
        finite_values: also raise on a non-finite contribution.

    Returns:
        A `Contribution` with the same `dimension` and `evaluations`.
    """
    contribution = as_contribution(contribution)

    def function(u):
        u = eqx.error_if(u, ~jnp.all(jnp.isfinite(u)), "jaxmc checked: u is not finite (NaN/inf)")
        u = eqx.error_if(u, ~jnp.all((u >= 0) & (u < 1)), "jaxmc checked: u lies outside [0, 1)^d")
        value = contribution(u)
        if finite_values:
            value = eqx.error_if(
                value,
                ~jnp.all(jnp.isfinite(value)),
                "jaxmc checked: the contribution is NaN or inf (NaN/inf integrand, or pdf <= 0 "
                "where the integrand is not 0)",
            )
        return value

    return Contribution(function, contribution.dimension, contribution.evaluations)


def _check_points(points: Any, ndim: int, dimension: int, expected: str) -> None:
    if (
        jnp.ndim(points) != ndim
        or jnp.shape(points)[-1] != dimension
        or not jnp.issubdtype(jnp.result_type(points), jnp.floating)
    ):
        raise ValueError(
            f"points must be floats of shape {expected}, got "
            f"{jnp.result_type(points)}{list(jnp.shape(points))}"
        )


# `points` is a plain `Array`: the check inside names the expected shape and dimension.
def estimate(contribution: Contribution, points: Array) -> Estimate:
    """The secondary estimator: mean of a contribution over iid points, with its standard error.

    Args:
        contribution: a `Contribution` (or use `as_contribution` first).
        points: `(num, dimension)` uniforms; they must be independent for the error to be honest
            (for QMC points use `estimate_replicates`).
    """
    contribution = as_contribution(contribution)
    _check_points(points, 2, contribution.dimension, f"(num, {contribution.dimension})")
    return from_contributions(
        jax.vmap(contribution)(points), samples_per_contribution=contribution.evaluations
    )


def estimate_replicates(contribution: Contribution, points: Array) -> Estimate:
    """Randomised-QMC estimate: average within each randomised replicate, error across replicates.

    Args:
        points: `(num_replicates, num, dimension)` — e.g. `jaxmc.points.replicates(...)`. Each
            replicate must be an independent randomisation; within one, points may be correlated.
    """
    contribution = as_contribution(contribution)
    _check_points(
        points, 3, contribution.dimension, f"(num_replicates, num, {contribution.dimension})"
    )
    if points.shape[0] < 2:
        raise ValueError("randomised QMC needs at least 2 replicates for an error estimate")

    def replicate_estimate(replicate_points):
        return from_contributions(
            jax.vmap(contribution)(replicate_points),
            samples_per_contribution=contribution.evaluations,
        )

    return from_replicates(jax.vmap(replicate_estimate)(points))
