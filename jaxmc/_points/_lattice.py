"""Embedded rank-1 lattice points in radical-inverse order, with a random shift."""

import functools
import importlib.resources

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._common import (
    MAX_POINTS,
    bits_to_unit,
    check_count,
    indices,
    key_seeds,
    mark,
    resolve_dtype,
    resolve_start,
)
from ._hash import reverse_bits, triple32

_SALT = 9


@functools.cache
def default_generating_vector() -> np.ndarray:
    """Cools–Kuo–Nuyens embedded lattice for 2^10..2^20 points, 250 dimensions (jaxmc/_data)."""
    text = (
        importlib.resources.files("jaxmc")
        .joinpath("_data/lattice_ckn_order2_m20_250.txt")
        .read_text()
    )
    values = [int(line) for line in text.splitlines() if line and not line.startswith("#")]
    vector = np.array(values, np.uint64)
    vector.setflags(write=False)
    return vector


@mark(independent_samples=False)
def lattice(
    key,
    num_points,
    dimension,
    *,
    start=0,
    shift: bool = True,
    generating_vector=None,
    dtype=None,
) -> Float[Array, "{num_points} {dimension}"]:
    """Rank-1 lattice points x_i = frac(phi(i) z + Delta) on [0, 1)^dimension.

    `phi` is the base-2 radical inverse, so the first 2^m points (and any aligned block of 2^m)
    form the full lattice {k z / 2^m mod 1}. Arithmetic is exact: `phi(i) z mod 1` is the
    wrapped uint32 product `reverse_bits(i) * z`, and the random shift `Delta` (one per coordinate,
    uniform on the 2^-32 grid, i.e. Cranley–Patterson rotation) is a wrapped uint32 addition.
    With `shift=True` each point is uniform on the cube (Lebesgue measure).

    Args:
        key: a typed or legacy key (ignored when `shift=False`).
        num_points: rows (static).
        dimension: coordinates (static); at most 250 with the default vector.
        start: index of the first row; may be a traced integer scalar.
        shift: apply the random shift (default) or return the plain lattice.
        generating_vector: integer sequence of length >= `dimension` (default: Cools, Kuo and
            Nuyens' embedded vector, good for 2^10 to 2^20 points; it stays a lattice beyond).
        dtype: float32 or float64; default the canonical float.

    Returns:
        Points of shape `(num_points, dimension)` in [0, 1).
    """
    num_points = check_count("num_points", num_points, maximum=MAX_POINTS)
    dimension = check_count("dimension", dimension)
    dtype = resolve_dtype(dtype)
    first, _ = resolve_start(start, num_points)
    if generating_vector is None:
        vector = default_generating_vector()
        source = "the default generating vector"
    else:
        vector = np.asarray(generating_vector)
        if vector.ndim != 1 or not np.issubdtype(vector.dtype, np.integer):
            raise ValueError("generating_vector must be a one-dimensional integer sequence.")
        source = "generating_vector"
    if dimension > vector.shape[0]:
        raise ValueError(
            f"{source} has {vector.shape[0]} coordinates; dimension={dimension} needs more."
        )
    z = (vector[:dimension].astype(np.int64) % 2**32).astype(np.uint32)
    return _lattice(key, first, z, num_points, shift, dtype)


@functools.partial(jax.jit, static_argnums=(3, 4, 5))
def _lattice(key, first, z, num_points: int, shift: bool, dtype):
    dimension = z.shape[0]
    points = reverse_bits(indices(first, num_points))[:, None] * z[None, :]
    if shift:
        seeds = key_seeds(key, _SALT)
        offset = triple32(jnp.arange(dimension, dtype=jnp.uint32) + seeds[0]) ^ seeds[1]
        points = points + offset[None, :]
    return bits_to_unit(points, dtype)
