"""Sobol' points (Joe–Kuo direction numbers) with digital-shift or Owen scrambling."""

import functools
import warnings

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
from ._hash import laine_karras_permutation, reverse_bits, triple32
from ._sobol_table import direction_numbers, reversed_direction_numbers

_SCRAMBLES = ("none", "shift", "owen")
_SALT = 5


def _digital_net(index, table, num_bits: int):
    """XOR of the direction numbers selected by the bits of the Gray code of each index.

    Gray-code order is SciPy's order, and any prefix of 2**m points is still the full net.
    """
    gray = index ^ (index >> 1)
    table = jnp.asarray(table)
    points = jnp.zeros((index.shape[0], table.shape[0]), jnp.uint32)
    for bit in range(num_bits):
        select = jnp.uint32(0) - ((gray >> bit) & jnp.uint32(1))  # all ones where the bit is set
        points = points ^ (select[:, None] & table[None, :, bit])
    return points


def _digital_net_numpy(count: int, table: np.ndarray) -> np.ndarray:
    """`_digital_net` of the indices `0, ..., count - 1` at trace time, shape `(count, d)`."""
    gray = np.arange(count, dtype=np.uint32)
    gray ^= gray >> np.uint32(1)
    points = np.zeros((count, table.shape[0]), np.uint32)
    for bit in range(table.shape[1]):
        select = ((gray >> np.uint32(bit)) & np.uint32(1)).astype(bool)
        points[select] ^= table[None, :, bit]
    return points


@mark(independent_samples=False)
def sobol(
    key, num_points, dimension, *, start=0, scramble: str = "owen", dtype=None
) -> Float[Array, "{num_points} {dimension}"]:
    """Sobol' low-discrepancy points on [0, 1)^dimension (Joe–Kuo 6.21201, up to 21201 dimensions).

    Rows are the points with indices `start, ..., start + num_points - 1` of the Sobol' sequence in
    Gray-code order (as `scipy.stats.qmc.Sobol`), computed directly from each index, so chunks of
    one sequence line up and every aligned block of 2**m points is a (t, m, d)-net in base 2.
    Randomised points are uniform on the cube (Lebesgue measure) and keep the net property.

    Args:
        key: a typed or legacy key (ignored when `scramble="none"`).
        num_points: rows (static); `start + num_points <= 2**32`.
        dimension: coordinates (static), at most 21201.
        start: index of the first row; may be a traced integer scalar.
        scramble: `"owen"` (nested uniform scrambling by the Laine–Karras/Burley hash, default),
            `"shift"` (random digital shift: XOR with one random word per coordinate) or `"none"`.
        dtype: float32 (top 24 bits) or float64 (all 32 bits); default the canonical float.

    Returns:
        Points of shape `(num_points, dimension)` in [0, 1).
    """
    num_points = check_count("num_points", num_points, maximum=MAX_POINTS)
    dimension = check_count("dimension", dimension)
    dtype = resolve_dtype(dtype)
    if scramble not in _SCRAMBLES:
        raise ValueError(f"scramble must be one of {_SCRAMBLES}, got {scramble!r}.")
    first, start_value = resolve_start(start, num_points)
    if start_value == 0 and num_points & (num_points - 1):
        warnings.warn(
            "The balance properties of Sobol' points require num_points to be a power of 2.",
            UserWarning,
            stacklevel=2,
        )
    # With a static start only the bits that the largest index uses need to be visited.
    num_bits = 32 if start_value is None else max(1, (start_value + num_points - 1).bit_length())
    # With a static start the offset inside a block is static too (a cheaper slice); only the
    # offset, not the start, is a compile-time constant, so chunk loops do not recompile.
    static_offset = (
        None if start_value is None else start_value % 2 ** _low_bits(num_points, num_bits)
    )
    return _sobol(key, first, static_offset, num_points, dimension, scramble, num_bits, dtype)


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5, 6, 7))
def _sobol(
    key, first, static_offset, num_points: int, dimension: int, scramble: str, num_bits: int, dtype
):
    table = (
        reversed_direction_numbers(dimension)
        if scramble == "owen"
        else direction_numbers(dimension)
    )
    # Owen scrambling works on bit-reversed words throughout: reversal commutes with XOR, so the
    # reversed net comes straight from reversed direction numbers, leaving one reversal to do.
    small, assemble = _blocked_digital_net(static_offset, num_points, table, num_bits)
    if scramble == "owen":
        seeds = key_seeds(key, _SALT)
    elif scramble == "shift":
        seeds = key_seeds(key, _SALT + 1)
    else:
        seeds = jnp.zeros((2,), jnp.uint32)

    def columns(seeds):
        """One word per coordinate: the Owen-scramble seed or the digital shift."""
        coordinate = jnp.arange(dimension, dtype=jnp.uint32)
        if scramble == "owen":
            return triple32(triple32(coordinate * jnp.uint32(0x9E3779B9) + seeds[0]) ^ seeds[1])
        return triple32(coordinate + seeds[0]) ^ seeds[1]

    def parts(first, seeds):
        return small(first), (None if scramble == "none" else columns(seeds))

    # The per-block and per-coordinate words are small, but fused into the final loop XLA
    # recomputes them (bit loop, key hashing) for every output element, which dominates at small
    # counts. Control flow keeps them materialised on CPU (whose pipeline drops
    # `optimization_barrier`), under a data dependence that XLA cannot fold away: a conditional
    # on the start (both branches the same function), which survives unless the start is a
    # compile-time constant, around a loop of one pass (two if the key word is 0; the body gives
    # the same result each pass) on the key, which stays a loop even under `vmap` over keys.
    def inner(first, seeds):
        passes = jnp.uint32(1) + (seeds[0] == jnp.uint32(0)).astype(jnp.uint32)
        shapes = jax.eval_shape(parts, first, seeds)
        empty = jax.tree.map(lambda shape: jnp.zeros(shape.shape, shape.dtype), shapes)
        state = (jnp.uint32(0), empty)
        state = jax.lax.while_loop(
            lambda state: state[0] < passes,
            lambda state: (state[0] + jnp.uint32(1), parts(first, seeds)),
            state,
        )
        return state[1]

    block_words, column = jax.lax.cond(first != jnp.uint32(0xFFFFFFFF), inner, inner, first, seeds)
    net = assemble(first, *block_words)
    if scramble == "owen":
        net = reverse_bits(laine_karras_permutation(net, column[None, :]))
    elif scramble == "shift":
        net = net ^ column[None, :]
    return bits_to_unit(net, dtype)


def _low_bits(num_points: int, num_bits: int) -> int:
    """log2 of the block length used by `_blocked_digital_net` (about sqrt(num_points))."""
    return max(1, min(num_bits, (num_points.bit_length() + 1) // 2))


# Largest within-block net (words) built at trace time and embedded as a constant.
_MAX_CONSTANT_WORDS = 2**16


def _blocked_digital_net(static_offset, num_points: int, table, num_bits: int):
    """The net for indices `first + arange(num_points)`, by blocks of 2**L consecutive indices.

    For i = h 2**L + l the Gray code splits as gray(i) = gray(h) 2**L ^ gray(l) ^ (h & 1) 2**(L-1),
    so each row is (one word per block) ^ (one word per position in a block): the bit-by-bit XOR
    runs on about 2 sqrt(num_points) indices, and the rest is one XOR per output.

    Returns two functions: `small(first)`, the tuple of small arrays (words per block and, when
    it is not a constant, within a block), and `assemble(first, *small(first))`, the
    `(num_points, d)` net, so that the caller can keep the small parts materialised.
    """
    low_bits = _low_bits(num_points, num_bits)
    if num_points < 64 or low_bits >= num_bits:

        def whole(first):
            return (_digital_net(indices(first, num_points), table, num_bits),)

        return whole, lambda first, net: net
    block = 2**low_bits
    if static_offset is None:
        num_blocks = (num_points + block - 1) // block + 1
    else:
        num_blocks = (static_offset + num_points + block - 1) // block
    # The within-block net depends on the table only: a trace-time constant unless it is large.
    constant = block * table.shape[0] <= _MAX_CONSTANT_WORDS
    if constant:
        within_constant = _digital_net_numpy(block, table[:, :low_bits])

    def small(first):
        blocks = (first >> low_bits) + jnp.arange(num_blocks, dtype=jnp.uint32)
        per_block = _digital_net(blocks, table[:, low_bits:], num_bits - low_bits)
        parity = jnp.uint32(0) - (blocks & jnp.uint32(1))
        per_block = per_block ^ (parity[:, None] & jnp.asarray(table[:, low_bits - 1])[None, :])
        if constant:
            return (per_block,)
        within = _digital_net(jnp.arange(block, dtype=jnp.uint32), table[:, :low_bits], low_bits)
        return (per_block, within)

    def assemble(first, per_block, within=None):
        within = jnp.asarray(within_constant) if within is None else within
        rows = (per_block[:, None, :] ^ within[None, :, :]).reshape(num_blocks * block, -1)
        if static_offset is not None:
            return rows[static_offset : static_offset + num_points]
        offset = first & jnp.uint32(block - 1)
        return jax.lax.dynamic_slice_in_dim(rows, offset.astype(jnp.int32), num_points)

    return small, assemble
