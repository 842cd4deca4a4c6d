"""Tensor products of 1-D rules on a box in s dimensions.

A product rule with n nodes per axis uses N = n^s points. If the 1-D rule has error O(n^-r),
the product has error O(n^-r) = O(N^(-r/s)) (the lecture's O(N^(-1/s)) for r = 1, the
rectangle rule): doubling the accuracy of a 3-D integral with the midpoint rule (r = 2) costs
2^(3/2) ~ 2.8 times the points, with a first-order rule 2^3 = 8 times. This "curse of
dimensionality" is why Monte Carlo, at O(N^-1/2) in any dimension, wins asymptotically once
s > 2r: from three dimensions on against the rectangle rule, from five against the midpoint
rule (examples/curse_of_dimensionality.py measures where the curves actually cross).
"""

import math
from collections.abc import Callable, Sequence

import jax.numpy as jnp
from jaxtyping import Array, Float, Inexact, Real
from jaxtyping import ArrayLike as _ArrayLike

from ._one_dimensional import DEFAULT_CHUNK_SIZE, sum_over_points
from ._validation import check_count, check_interval, resolve_dtype

# `tensor_rule` materialises (N, s) nodes; above this N it refuses (use `integrate_tensor`,
# which streams). 2**22 points are 128 MiB of float64 nodes in 4 dimensions.
MAX_TENSOR_RULE_POINTS = 2**22
"""The most points `tensor_rule` materialises (default `max_points`); stream more with
`integrate_tensor`."""
# `integrate_tensor` numbers the points with int32 flat indices.
MAX_STREAMED_POINTS = 2**31 - 1
"""The most points `integrate_tensor` evaluates, chunk padding included (int32 indices)."""


def points_per_axis_for_budget(total, dimension, *, odd: bool = False) -> int:
    """Largest n with n^dimension <= total: the per-axis count of a product rule at budget N.

    The lecture compares methods at an equal number N of integrand evaluations; a product rule
    in s dimensions can only use N = n^s, so it gets n = floor(total^(1/s)) (computed in exact
    integer arithmetic, so e.g. 1000 in 3-D gives 10, not 9).

    Args:
        total: the evaluation budget N, a Python int >= 1.
        dimension: s, a Python int >= 1.
        odd: return the largest odd such n (for `simpson_rule`).

    Returns:
        n, a Python int >= 1. With `odd=True` and total < 3^dimension this is 1, which
        `simpson_rule` refuses: the budget is too small for a Simpson product.
    """
    total = check_count(total, "total", minimum=1)
    dimension = check_count(dimension, "dimension", minimum=1)
    count = max(1, int(round(total ** (1.0 / dimension))))
    while count**dimension > total:
        count -= 1
    while (count + 1) ** dimension <= total:
        count += 1
    if odd and count % 2 == 0:
        count -= 1
    return count


def _per_axis_counts(num_points_per_axis, dimension: int) -> tuple[int, ...]:
    if isinstance(num_points_per_axis, Sequence):
        if len(num_points_per_axis) != dimension:
            raise ValueError(
                f"num_points_per_axis has {len(num_points_per_axis)} entries for "
                f"dimension {dimension}."
            )
        return tuple(check_count(n, "num_points_per_axis") for n in num_points_per_axis)
    return (check_count(num_points_per_axis, "num_points_per_axis"),) * dimension


def _axis_rules(rule, num_points_per_axis, dimension, low, high, dtype):
    if not callable(rule):
        raise ValueError(f"rule must be a callable such as midpoint_rule, got {rule!r}.")
    dimension = check_count(dimension, "dimension")
    counts = _per_axis_counts(num_points_per_axis, dimension)
    check_interval(low, high, dimension)
    dtype = resolve_dtype(dtype)
    low = jnp.broadcast_to(jnp.asarray(low, dtype), (dimension,))
    high = jnp.broadcast_to(jnp.asarray(high, dtype), (dimension,))
    axes = [rule(count, low[axis], high[axis], dtype) for axis, count in enumerate(counts)]
    return counts, axes, dtype


def _locator(counts: tuple[int, ...], axes) -> Callable:
    # Flat index k -> one digit per axis in mixed radix, axis 0 most significant, so the order
    # matches `jnp.meshgrid(..., indexing="ij")` flattened in C order.
    strides = [math.prod(counts[axis + 1 :]) for axis in range(len(counts))]

    def locate(indices):
        digits = [(indices // stride) % count for stride, count in zip(strides, counts)]
        points = jnp.stack([nodes[digit] for (nodes, _), digit in zip(axes, digits)], axis=-1)
        weights = math.prod(weights[digit] for (_, weights), digit in zip(axes, digits))
        return points, weights

    return locate


def tensor_rule(
    rule,
    num_points_per_axis,
    dimension,
    low: Real[_ArrayLike, "..."] = 0.0,
    high: Real[_ArrayLike, "..."] = 1.0,
    dtype=None,
    *,
    max_points: int = MAX_TENSOR_RULE_POINTS,
) -> tuple[Float[Array, "total dimension"], Float[Array, " total"]]:
    """Product of a 1-D rule over the box `[low_1, high_1] x ... x [low_s, high_s]`.

    Node k is `(x_1[i_1], ..., x_s[i_s])` with weight `w_1[i_1] * ... * w_s[i_s]`, where
    `(i_1, ..., i_s)` are the digits of k in C order (axis 0 slowest). Measure: Lebesgue on the
    box. With N = n^s points the error is O(N^(-r/s)) for a 1-D rule of order r (rectangle
    r = 1, midpoint and trapezoid r = 2, Simpson r = 4); exact for products of polynomials the
    1-D rule integrates exactly.

    Args:
        rule: a 1-D rule `rule(num_points, low, high, dtype) -> (nodes, weights)`, e.g.
            `midpoint_rule`.
        num_points_per_axis: n, a static Python int, or a sequence of `dimension` ints.
        dimension: s, a static Python int >= 1.
        low: lower box corner, a scalar or shape `(dimension,)`; low < high on every axis
            (checked when concrete).
        high: upper box corner, a scalar or shape `(dimension,)`.
        dtype: floating dtype; None means the default float.
        max_points: refuse (ValueError) to materialise more points than this; for larger
            products use `integrate_tensor`, which never stores them.

    Returns:
        `(nodes, weights)` of shapes `(N, dimension)` and `(N,)`, N = prod(num_points_per_axis).
    """
    dimension = check_count(dimension, "dimension")
    counts = _per_axis_counts(num_points_per_axis, dimension)
    total = math.prod(counts)
    if total > max_points:
        raise ValueError(
            f"tensor_rule would materialise {total} points (> max_points={max_points}); "
            "use integrate_tensor, which evaluates them in chunks without storing them."
        )
    counts, axes, _ = _axis_rules(rule, counts, dimension, low, high, dtype)
    return _locator(counts, axes)(jnp.arange(total, dtype=jnp.int32))


def integrate_tensor(
    integrand: Callable,
    rule,
    num_points_per_axis,
    dimension,
    low: Real[_ArrayLike, "..."] = 0.0,
    high: Real[_ArrayLike, "..."] = 1.0,
    dtype=None,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> Inexact[Array, "*channels"]:
    """Integral of `integrand` over a box by the tensor product of a 1-D rule.

    Same rule as `tensor_rule`, but the N = n^s nodes are generated from their flat index
    `chunk_size` at a time inside `lax.map`, so memory stays O(chunk_size * s + n * s) at any N.
    Measure: Lebesgue on the box. Error O(N^(-r/s)) for a 1-D rule of order r.

    Args:
        integrand: maps one point of shape `(dimension,)` to a value of shape `(*channels)`.
        rule: a 1-D rule such as `midpoint_rule` (see `tensor_rule`).
        num_points_per_axis: n, a static Python int, or a sequence of `dimension` ints.
        dimension: s, a static Python int >= 1.
        low: lower box corner, a scalar or shape `(dimension,)`; low < high on every axis
            (checked when concrete).
        high: upper box corner, a scalar or shape `(dimension,)`.
        dtype: floating dtype; None means the default float.
        chunk_size: static number of points evaluated together.

    Returns:
        The estimate, shape `(*channels)`.

    Raises:
        ValueError: on bad sizes or bounds, or when N (rounded up to whole chunks) exceeds
            2^31 - 1, the reach of the int32 point numbering.
    """
    chunk_size = check_count(chunk_size, "chunk_size")
    dimension = check_count(dimension, "dimension")
    counts = _per_axis_counts(num_points_per_axis, dimension)
    total = math.prod(counts)
    padded = -(-total // chunk_size) * chunk_size if total > chunk_size else total
    if padded > MAX_STREAMED_POINTS:
        raise ValueError(
            f"integrate_tensor with {total} points exceeds the int32 point numbering "
            f"(at most {MAX_STREAMED_POINTS} including chunk padding)."
        )
    counts, axes, dtype = _axis_rules(rule, counts, dimension, low, high, dtype)
    return sum_over_points(integrand, _locator(counts, axes), total, chunk_size, dtype)
