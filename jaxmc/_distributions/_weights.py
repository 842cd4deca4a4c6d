"""Shared machinery for non-negative weight vectors: validation and CDF inversion."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._base import is_concrete, safe_divide


def validate_weights(weights: Float[Array, "..."], name: str) -> Float[Array, "..."]:
    """Checks that weights are finite, non-negative and not all zero.

    Concrete weights raise `ValueError` immediately (numpy check on the host). Traced weights
    (under `jit`, `vmap`, `grad`) get an `eqx.error_if` check instead, which raises at run time
    when the weights are used; the returned array carries that check, so callers must keep it.
    """
    if weights.ndim < 1 or weights.shape[-1] == 0:
        raise ValueError(f"{name}: weights must be a non-empty array, got shape {weights.shape}.")
    if is_concrete(weights):
        values = np.asarray(weights)
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{name}: weights must be finite (no NaN or infinity).")
        if np.any(values < 0):
            raise ValueError(f"{name}: weights must be non-negative.")
        if np.sum(values) <= 0:
            raise ValueError(f"{name}: weights must not all be zero.")
        return weights
    bad = ~jnp.all(jnp.isfinite(weights)) | jnp.any(weights < 0) | ~(jnp.sum(weights) > 0)
    return eqx.error_if(
        weights, bad, f"{name}: weights must be finite, non-negative and not all zero."
    )


_COMPARE_ALL_MAX = 64
"""Up to this many weights `sample_reuse_from_weights` compares with every CDF entry."""


def sample_reuse_from_weights(
    weights: Float[Array, " n"], u: Float[Array, ""]
) -> tuple[Int[Array, ""], Float[Array, ""]]:
    """Inverts the discrete CDF of `weights` at `u` and rescales `u` within the chosen entry.

    Returns the index `i` (int32) with `cdf[i-1] <= u * total < cdf[i]` and the remapped
    uniform `(u * total - cdf[i-1]) / weights[i]` in [0, 1), which is independent of `i` and
    uniform, so one uniform can drive a further decision. Zero-weight entries are never
    chosen: rounding that would select past the last positive entry is clamped to it.
    """
    n = weights.shape[0]
    cdf = jnp.cumsum(weights)
    total = cdf[-1]
    target = u * total
    # For a few entries one comparison per entry beats a binary search: the same index (the
    # count of cdf entries <= target), and no while loop in the compiled program (a mixture's
    # sampler is compiled into every program that draws from it).
    method = "compare_all" if n <= _COMPARE_ALL_MAX else "scan"
    index = jnp.searchsorted(cdf, target, side="right", method=method).astype(jnp.int32)
    positions = jnp.arange(n, dtype=jnp.int32)
    last_positive = jnp.max(jnp.where(weights > 0, positions, jnp.zeros_like(positions)))
    index = jnp.minimum(index, last_positive)
    below = jnp.where(index > 0, cdf[jnp.maximum(index - 1, 0)], jnp.zeros_like(total))
    width = cdf[index] - below
    remapped = safe_divide(target - below, width)
    one_below = jnp.asarray(1.0, remapped.dtype) - jnp.finfo(remapped.dtype).epsneg
    remapped = jnp.clip(remapped, 0.0, one_below)
    return index, remapped
