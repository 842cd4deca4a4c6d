"""The abstract distribution every sampler in jaxmc implements."""

import abc
from collections.abc import Sequence
from typing import Any, TypeAlias

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

MEASURES = ("lebesgue", "area", "solid_angle", "counting")

# Constructors also accept (nested) Python sequences such as [0.5, 1.0].
ArrayOrSequence: TypeAlias = ArrayLike | Sequence


class AbstractDistribution(eqx.Module):
    """A distribution sampled by warping uniforms from the primary sample space.

    Concrete subclasses are final (`typing.final`); they hold their parameters as fields, so
    `jax.grad` and `optimistix.minimise` act on the distribution itself.

    Attributes:
        dimension: how many uniforms one sample consumes (a static Python int).
        measure: the measure `pdf` is a density with respect to: `"lebesgue"`, `"area"`,
            `"solid_angle"` or `"counting"` (a probability mass function).

    One sample in, one sample out: batch with `jax.vmap`. Distributions with a cheap inverse
    also provide `inverse(x)`, mapping a sample back to the uniforms that produce it.

    Sample shapes (one convention, tested for every public distribution): a distribution of
    one real or integer variable by construction (`Exponential`, `InverseCDF`,
    `PiecewiseConstant1D`, `Discrete`, `AliasTable`) returns a scalar, shape `()`, and its
    `pdf` takes one; a distribution of a point returns `(k,)` with k its coordinates: `(d,)`
    for the d-dimensional families `Normal` and `UniformBox` (also when d = 1: the shape never
    depends on a value), `(2,)` for `PiecewiseConstant2D` and `UniformDisk`, `(2,)` or `(3,)`
    for triangles and parallelograms, `(3,)` for directions. `Product` concatenates its
    components' samples into `(k,)`; `Mixture` keeps its components' (common) shape. `u` is
    always `(dimension,)`.
    """

    dimension: eqx.AbstractClassVar[int]
    measure: eqx.AbstractClassVar[str]

    @abc.abstractmethod
    def sample(self, u: Float[Array, " dimension"]) -> Array:
        """Maps uniforms `u` of shape `(dimension,)` in [0, 1) to one sample."""

    @abc.abstractmethod
    def pdf(self, x: Array) -> Float[Array, ""]:
        """Density of `x` with respect to `measure`; 0 outside the support. Shape `()`."""

    def log_pdf(self, x: Array) -> Float[Array, ""]:
        """Natural log of `pdf(x)`; `-inf` outside the support (gradients stay finite there).

        Parametric families of `jaxmc.learn` override it with a log-space computation that
        neither underflows nor overflows in float32.
        """
        return safe_log(self.pdf(x))

    def sample_and_pdf(self, u: Float[Array, " dimension"]) -> tuple[Array, Float[Array, ""]]:
        """One sample from uniforms `u` (shape `(dimension,)`) and its density `pdf(sample)`."""
        x = self.sample(u)
        return x, self.pdf(x)


def is_concrete(*values: Any) -> bool:
    """True when no value is a tracer, so host-side (numpy) validation is possible."""
    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(values))


def as_float_array(value: ArrayOrSequence, name: str, dtype=None) -> Float[Array, "..."]:
    """Converts to a floating JAX array, keeping an existing float dtype (float32 / float64)."""
    array = jnp.asarray(value)
    if not jnp.issubdtype(array.dtype, jnp.floating):
        array = array.astype(dtype if dtype is not None else jnp.zeros(()).dtype)
    elif dtype is not None:
        array = array.astype(dtype)
    if not is_concrete(array):
        return array
    if np.iscomplexobj(np.asarray(array)):
        raise ValueError(f"{name} must be real, got complex values.")
    return array


def check_uniforms(u: Array, dimension: int, name: str) -> None:
    """Raises ValueError at trace time if `u` does not have shape `(dimension,)`."""
    if jnp.shape(u) != (dimension,):
        raise ValueError(
            f"{name}.sample expects uniforms of shape ({dimension},), got {jnp.shape(u)}."
        )


def safe_log(value: Array) -> Array:
    """log(value) where value > 0, else -inf; gradients stay finite (no log(0) in the graph)."""
    positive = value > 0
    safe = jnp.where(positive, value, jnp.ones_like(value))
    return jnp.where(positive, jnp.log(safe), jnp.full_like(value, -jnp.inf))


def safe_divide(numerator: Array, denominator: Array) -> Array:
    """numerator / denominator where denominator != 0, else 0; gradients stay finite."""
    nonzero = denominator != 0
    safe_denominator = jnp.where(nonzero, denominator, jnp.ones_like(denominator))
    return jnp.where(nonzero, numerator / safe_denominator, jnp.zeros_like(numerator))
