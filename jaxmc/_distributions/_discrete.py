"""Distributions over the indices 0..n-1: CDF inversion and Vose's alias table."""

from typing import ClassVar, final

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._base import (
    AbstractDistribution,
    ArrayOrSequence,
    as_float_array,
    check_uniforms,
    is_concrete,
    safe_divide,
)
from ._weights import sample_reuse_from_weights, validate_weights


def _pmf_at(pmf_numerator: Array, total: Array, index: Array) -> Float[Array, ""]:
    n = pmf_numerator.shape[0]
    index = jnp.asarray(index)
    inside = (index >= 0) & (index < n)
    safe_index = jnp.where(inside, index, jnp.zeros_like(index))
    return jnp.where(inside, safe_divide(pmf_numerator[safe_index], total), 0.0)


def _check_index(index: Array, name: str) -> None:
    if jnp.shape(index) != () or not jnp.issubdtype(jnp.asarray(index).dtype, jnp.integer):
        raise ValueError(f"{name}.pdf expects one integer index (shape ()), got {index!r}.")


@final
class Discrete(AbstractDistribution):
    """Index `i` in 0..n-1 with probability `weights[i] / sum(weights)` (counting measure).

    Samples by inverting the cumulative sum with `jnp.searchsorted` (O(log n) per sample; the
    cumulative sum does not depend on `u`, so under `vmap` it is computed once per batch). The
    pmf is a differentiable function of `weights`, which is the only field, so optimisers that
    move `weights` never leave a stale table behind.

    Zero-weight entries are never sampled. Negative, NaN or all-zero weights raise `ValueError`
    at construction when concrete; when traced they raise at run time (`eqx.error_if`).

    Args:
        weights: non-negative, unnormalised weights, shape `(n,)`.
        check: False skips the run-time check of traced weights, for callers that guarantee
            valid weights: the check is a host callback, and a program with one is never
            written to JAX's persistent compilation cache. Concrete weights are always checked.
    """

    weights: Float[Array, " n"]
    dimension: ClassVar[int] = 1
    measure: ClassVar[str] = "counting"

    def __init__(self, weights: ArrayOrSequence, *, check: bool = True):
        weights = as_float_array(weights, "Discrete")
        if weights.ndim != 1:
            raise ValueError(f"Discrete: weights must have shape (n,), got {weights.shape}.")
        if check or is_concrete(weights):
            weights = validate_weights(weights, "Discrete")
        self.weights = weights

    def sample(self, u: Float[Array, " 1"]) -> Int[Array, ""]:
        """Index (int32, shape `()`) chosen by `u[0]`; `u` has shape `(1,)`."""
        check_uniforms(u, 1, "Discrete")
        return sample_reuse_from_weights(self.weights, u[0])[0]

    def sample_reuse(self, u: Float[Array, ""]) -> tuple[Int[Array, ""], Float[Array, ""]]:
        """Index chosen by the scalar uniform `u`, and `u` remapped to [0, 1) within that entry.

        The remapped uniform is uniform and independent of the index (PBRT's / Mitsuba's
        `sample_reuse`), so it can drive a further decision without a fresh dimension.
        Shapes: `u` `()` -> (`()` int32, `()` float).
        """
        if jnp.shape(u) != ():
            raise ValueError(f"Discrete.sample_reuse expects a scalar uniform, got {jnp.shape(u)}.")
        return sample_reuse_from_weights(self.weights, u)

    def pdf(self, x: Array) -> Float[Array, ""]:
        """Probability mass of index `x` (counting measure); 0 for indices outside 0..n-1."""
        _check_index(x, "Discrete")
        return _pmf_at(self.weights, jnp.sum(self.weights), x)

    @property
    def probabilities(self) -> Float[Array, " n"]:
        """The normalised pmf, shape `(n,)`."""
        return self.weights / jnp.sum(self.weights)


def _vose_alias_table(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = weights.shape[0]
    scaled = weights.astype(np.float64) * (n / np.sum(weights, dtype=np.float64))
    probability = np.zeros(n, np.float64)
    alias = np.arange(n, dtype=np.int32)
    small = [i for i in range(n) if scaled[i] < 1.0]
    large = [i for i in range(n) if scaled[i] >= 1.0]
    while small and large:
        less, more = small.pop(), large.pop()
        probability[less] = scaled[less]
        alias[less] = more
        scaled[more] = (scaled[more] + scaled[less]) - 1.0
        (small if scaled[more] < 1.0 else large).append(more)
    # Leftovers are 1 up to rounding; a zero-weight leftover must still never be returned.
    heaviest = int(np.argmax(weights))
    for leftover in large + small:
        if weights[leftover] > 0:
            probability[leftover] = 1.0
        else:
            probability[leftover] = 0.0
            alias[leftover] = heaviest
    return probability, alias


@final
class AliasTable(AbstractDistribution):
    """Index `i` with probability `weights[i] / sum(weights)` in O(1) from one uniform.

    Vose's alias method, built at construction with numpy on the host (float64): the weights
    must be concrete, so an `AliasTable` cannot be built under `jit`/`vmap`/`grad` and its pmf
    is not differentiable in the weights (use `Discrete` for that). Sampling is jit-able.
    `u[0] * n` picks a column, its fractional part decides between the column and its alias,
    so in float32 the resolution of that decision is about `2**-24 * n`.

    Args:
        weights: non-negative, finite, not-all-zero weights, shape `(n,)`.
    """

    probability: Float[Array, " n"]
    alias: Int[Array, " n"]
    probabilities: Float[Array, " n"]
    dimension: ClassVar[int] = 1
    measure: ClassVar[str] = "counting"

    def __init__(self, weights: ArrayOrSequence):
        if not is_concrete(weights):
            raise ValueError(
                "AliasTable is built on the host with numpy and needs concrete weights; "
                "use Discrete for traced (jit/vmap/grad) weights."
            )
        weights = as_float_array(weights, "AliasTable")
        if weights.ndim != 1:
            raise ValueError(f"AliasTable: weights must have shape (n,), got {weights.shape}.")
        validate_weights(weights, "AliasTable")
        host = np.asarray(weights, dtype=np.float64)
        probability, alias = _vose_alias_table(host)
        self.probability = jnp.asarray(probability, weights.dtype)
        self.alias = jnp.asarray(alias, jnp.int32)
        self.probabilities = jnp.asarray(host / np.sum(host), weights.dtype)

    def sample(self, u: Float[Array, " 1"]) -> Int[Array, ""]:
        """Index (int32, shape `()`) chosen in O(1) by `u[0]`; `u` has shape `(1,)`."""
        check_uniforms(u, 1, "AliasTable")
        n = self.probability.shape[0]
        scaled = u[0] * n
        column = jnp.clip(jnp.floor(scaled).astype(jnp.int32), 0, n - 1)
        fraction = scaled - column.astype(scaled.dtype)
        return jnp.where(fraction < self.probability[column], column, self.alias[column])

    def pdf(self, x: Array) -> Float[Array, ""]:
        """Probability mass of index `x` (counting measure); 0 outside 0..n-1."""
        _check_index(x, "AliasTable")
        return _pmf_at(self.probabilities, jnp.ones((), self.probabilities.dtype), x)
