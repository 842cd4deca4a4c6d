"""Jittered (stratified) sampling on a regular grid."""

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._common import (
    below_one,
    check_count,
    indices,
    key_seeds,
    mark,
    resolve_dtype,
    resolve_start,
    two_words_to_unit,
)
from ._hash import uniform_bits

_SALT = 2


def resolve_total(total, start_value, num_points: int) -> int:
    """The size of the whole finite design; by default the design ends with this chunk."""
    if total is None:
        if start_value is None:
            raise ValueError("total is required when start is traced.")
        return start_value + num_points
    total = check_count("total", total, maximum=2**32)
    if start_value is not None and start_value + num_points > total:
        raise ValueError(
            f"rows {start_value}:{start_value + num_points} lie outside a design of total={total}."
        )
    return total


def integer_root(total: int, dimension: int) -> int | None:
    if dimension == 0:
        return 1 if total == 1 else None
    root = round(total ** (1.0 / dimension))
    for candidate in (root - 1, root, root + 1):
        if candidate >= 1 and candidate**dimension == total:
            return candidate
    return None


def jitter(key, salt: int, index, dimension: int, dtype):
    seeds = key_seeds(key, salt)
    high = uniform_bits(seeds, index, dimension)
    low = high if dtype == jnp.dtype(jnp.float32) else uniform_bits(seeds, index, dimension, 1)
    return two_words_to_unit(high, low, dtype)


@mark(independent_samples=False)
def stratified(
    key, num_points, dimension, *, start=0, total=None, dtype=None
) -> Float[Array, "{num_points} {dimension}"]:
    """Jittered grid on [0, 1)^dimension: one uniform point in each of m^dimension cubic cells.

    Every point is uniform on the unit cube (Lebesgue measure) and the whole design has exactly one
    point per cell of side 1/m. Row `i` of the design lies in the cell whose integer coordinates are
    the base-m digits of `i`, most significant first (row-major order), so chunks with `start`
    line up.

    Args:
        key: a typed or legacy key.
        num_points: rows in this chunk (static).
        dimension: coordinates per point (static).
        start: design index of the first row (may be traced if `total` is given).
        total: size of the whole design, which must be m^dimension for an integer m; default
            `start + num_points`.
        dtype: float32 or float64; default the canonical float.

    Returns:
        Points of shape `(num_points, dimension)` in [0, 1).
    """
    num_points = check_count("num_points", num_points)
    dimension = check_count("dimension", dimension)
    dtype = resolve_dtype(dtype)
    first, start_value = resolve_start(start, num_points)
    total = resolve_total(total, start_value, num_points)
    if total == 0:
        return jnp.zeros((num_points, dimension), dtype)
    strata = integer_root(total, dimension)
    if strata is None:
        raise ValueError(
            f"stratified needs total = m**dimension for an integer m; total={total} is not a "
            f"{dimension}-th power. Use latin_hypercube for any number of points."
        )
    return _stratified(key, first, num_points, dimension, strata, dtype)


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5))
def _stratified(key, first, num_points: int, dimension: int, strata: int, dtype):
    index = indices(first, num_points)
    weights = jnp.asarray(
        [strata ** (dimension - 1 - axis) for axis in range(dimension)], jnp.uint32
    )
    cell = (index[:, None] // weights[None, :]) % jnp.uint32(strata)
    offsets = jitter(key, _SALT, index, dimension, dtype)
    points = (cell.astype(dtype) + offsets) / jnp.asarray(strata, dtype)
    return below_one(points)
