"""Quadrature in one dimension: I(f) = integral of f over [low, high] ~= sum_i w_i f(x_i).

In the lecture's notation a rule of order n places n nodes x_i deterministically in the domain
and weights the integrand samples f(x_i) by w_i; the rules below differ only in that choice.
Nodes and weights are computed once per `num_points` in float64 NumPy on the reference interval
[0, 1] (at trace time, cached), then cast to the requested dtype and mapped affinely to
[low, high], so float32 rules are as accurate as float32 allows.
"""

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float, Inexact, Real
from jaxtyping import ArrayLike as _ArrayLike

from ._validation import check_count, check_interval, resolve_dtype

# Points evaluated together by one `vmap` before the next chunk starts (see `integrate_rule`).
DEFAULT_CHUNK_SIZE = 8192
"""Quadrature points evaluated together by one `vmap` (the default `chunk_size`)."""

_Reference = tuple[np.ndarray, np.ndarray, np.ndarray]
# Bounds are checked (shape, finiteness, order) by `check_interval`, which raises ValueError;
# the annotation leaves the shape open so that check is the one that reports it.
_Bound = Real[_ArrayLike, "..."]


def _read_only(*arrays: np.ndarray) -> _Reference:
    for array in arrays:
        array.flags.writeable = False  # cached: callers must not be able to corrupt the cache
    return arrays  # type: ignore[return-value]


# Each reference rule returns (t, 1 - t, w) on [0, 1]. Keeping 1 - t exact lets
# `(1 - t) * low + t * high` hit both endpoints exactly in any dtype.


@functools.lru_cache(maxsize=256)
def _rectangle_reference(num_points: int) -> _Reference:
    steps = np.arange(num_points, dtype=np.float64)
    weights = np.full(num_points, 1.0 / num_points)
    return _read_only(steps / num_points, (num_points - steps) / num_points, weights)


@functools.lru_cache(maxsize=256)
def _midpoint_reference(num_points: int) -> _Reference:
    odd = 2.0 * np.arange(num_points, dtype=np.float64) + 1.0
    denominator = 2.0 * num_points
    weights = np.full(num_points, 1.0 / num_points)
    return _read_only(odd / denominator, odd[::-1] / denominator, weights)


@functools.lru_cache(maxsize=256)
def _trapezoid_reference(num_points: int) -> _Reference:
    steps = np.arange(num_points, dtype=np.float64)
    intervals = num_points - 1
    weights = np.full(num_points, 1.0 / intervals)
    weights[[0, -1]] = 0.5 / intervals
    return _read_only(steps / intervals, steps[::-1] / intervals, weights)


@functools.lru_cache(maxsize=256)
def _simpson_reference(num_points: int) -> _Reference:
    steps = np.arange(num_points, dtype=np.float64)
    intervals = num_points - 1
    pattern = np.where(steps % 2 == 1, 4.0, 2.0)
    pattern[[0, -1]] = 1.0
    return _read_only(steps / intervals, steps[::-1] / intervals, pattern / (3.0 * intervals))


@functools.lru_cache(maxsize=256)
def _gauss_legendre_reference(num_points: int) -> _Reference:
    # leggauss works on [-1, 1] via a dense eigenvalue solve, O(num_points**3) but paid once
    # per size (here about 0.1 s at 400 nodes, 1.5 s at 1000, 18 s at 2000, on a loaded CPU).
    nodes, weights = np.polynomial.legendre.leggauss(num_points)
    return _read_only((1.0 + nodes) / 2.0, (1.0 - nodes) / 2.0, weights / 2.0)


def _map_to_interval(reference: _Reference, low, high, dtype) -> tuple[Array, Array]:
    check_interval(low, high)
    dtype = resolve_dtype(dtype)
    low, high = jnp.asarray(low, dtype), jnp.asarray(high, dtype)
    t, one_minus_t, weights = (jnp.asarray(array, dtype) for array in reference)
    return one_minus_t * low + t * high, (high - low) * weights


def rectangle_rule(
    num_points, low: _Bound = 0.0, high: _Bound = 1.0, dtype=None
) -> tuple[Float[Array, " num_points"], Float[Array, " num_points"]]:
    """Composite left-endpoint rectangle rule (left Riemann sum) on `[low, high]`.

    The interval is cut into `num_points` cells of width h = (high - low) / num_points; node i
    is the cell's left end `low + i h` (so `low` is a node and `high` is not) and every weight
    is h. This is the lecture's first rule ("obdélníková metoda"). Measure: Lebesgue on the
    interval. Exact only for constants; for smooth f the error is
    integral - estimate = (high - low) h f'(xi) / 2, i.e. O(N^-1) in the number of points N
    (for f(x) = x on [0, 1] exactly 1 / (2N)), and O(N^(-1/s)) for an s-dimensional product.
    The leading term is h (f(high) - f(low)) / 2, so on integrands with f(low) = f(high) (e.g.
    periodic ones) the rule coincides with the trapezoid rule and converges faster.

    Args:
        num_points: number of nodes N, a static Python int >= 1.
        low: lower end of the interval, a scalar; low < high (checked when concrete).
        high: upper end of the interval, a scalar.
        dtype: floating dtype of the result; None means the default float.

    Returns:
        `(nodes, weights)`, each of shape `(num_points,)`; nodes increase.
    """
    num_points = check_count(num_points, "num_points", minimum=1)
    return _map_to_interval(_rectangle_reference(num_points), low, high, dtype)


def midpoint_rule(
    num_points, low: _Bound = 0.0, high: _Bound = 1.0, dtype=None
) -> tuple[Float[Array, " num_points"], Float[Array, " num_points"]]:
    """Composite midpoint rule on `[low, high]` (a rectangle rule sampled at cell centres).

    The interval is cut into `num_points` cells of width h = (high - low) / num_points; node i
    is the centre `low + (i + 1/2) h` and every weight is h. Measure: Lebesgue on the interval.
    Exact for polynomials of degree <= 1; for smooth f the error is
    (high - low) h^2 f''(xi) / 24, i.e. O(N^-2) in the number of points N.

    Args:
        num_points: number of nodes N, a static Python int >= 1.
        low: lower end of the interval, a scalar; low < high (checked when concrete).
        high: upper end of the interval, a scalar.
        dtype: floating dtype of the result; None means the default float.

    Returns:
        `(nodes, weights)`, each of shape `(num_points,)`; nodes increase.
    """
    num_points = check_count(num_points, "num_points", minimum=1)
    return _map_to_interval(_midpoint_reference(num_points), low, high, dtype)


def trapezoid_rule(
    num_points, low: _Bound = 0.0, high: _Bound = 1.0, dtype=None
) -> tuple[Float[Array, " num_points"], Float[Array, " num_points"]]:
    """Composite trapezoid rule on `[low, high]`.

    Nodes are `num_points` equally spaced points including both ends, spacing
    h = (high - low) / (num_points - 1); weights are h, halved at the two ends.
    Measure: Lebesgue on the interval. Exact for polynomials of degree <= 1; for smooth f the
    error is -(high - low) h^2 f''(xi) / 12, i.e. O(N^-2).

    Args:
        num_points: number of nodes N, a static Python int >= 2.
        low: lower end of the interval, a scalar; low < high (checked when concrete).
        high: upper end of the interval, a scalar.
        dtype: floating dtype of the result; None means the default float.

    Returns:
        `(nodes, weights)`, each of shape `(num_points,)`; nodes increase.
    """
    num_points = check_count(num_points, "num_points", minimum=2)
    return _map_to_interval(_trapezoid_reference(num_points), low, high, dtype)


def simpson_rule(
    num_points, low: _Bound = 0.0, high: _Bound = 1.0, dtype=None
) -> tuple[Float[Array, " num_points"], Float[Array, " num_points"]]:
    """Composite Simpson rule on `[low, high]`.

    Nodes are `num_points` equally spaced points including both ends, spacing
    h = (high - low) / (num_points - 1), grouped in (num_points - 1) / 2 panels of two
    intervals; weights are h/3 * (1, 4, 2, 4, ..., 2, 4, 1). Measure: Lebesgue on the interval.
    Exact for polynomials of degree <= 3; for smooth f the error is
    -(high - low) h^4 f''''(xi) / 180, i.e. O(N^-4).

    Args:
        num_points: number of nodes N, a static odd Python int >= 3 (an even count cannot be
            split into whole panels and raises ValueError).
        low: lower end of the interval, a scalar; low < high (checked when concrete).
        high: upper end of the interval, a scalar.
        dtype: floating dtype of the result; None means the default float.

    Returns:
        `(nodes, weights)`, each of shape `(num_points,)`; nodes increase.
    """
    num_points = check_count(num_points, "num_points", minimum=3)
    if num_points % 2 == 0:
        raise ValueError(f"Simpson's rule needs an odd num_points >= 3, got {num_points}.")
    return _map_to_interval(_simpson_reference(num_points), low, high, dtype)


def gauss_legendre_rule(
    num_points, low: _Bound = 0.0, high: _Bound = 1.0, dtype=None
) -> tuple[Float[Array, " num_points"], Float[Array, " num_points"]]:
    """Gauss–Legendre rule on `[low, high]`.

    Nodes are the roots of the Legendre polynomial P_N mapped to the interval, weights the
    matching Christoffel numbers (from `numpy.polynomial.legendre.leggauss` in float64, cached
    per N, then cast; that dense eigenvalue solve costs O(N^3) once per N, i.e. seconds beyond
    about a thousand nodes, where a composite rule is the better tool anyway).
    Measure: Lebesgue on the interval. Exact for polynomials of degree
    <= 2N - 1; for smooth f the error is proportional to f^(2N)(xi) / (2N)!, so for analytic f
    it falls faster than any power of N (geometrically).

    Args:
        num_points: number of nodes N, a static Python int >= 1.
        low: lower end of the interval, a scalar; low < high (checked when concrete).
        high: upper end of the interval, a scalar.
        dtype: floating dtype of the result; None means the default float.

    Returns:
        `(nodes, weights)`, each of shape `(num_points,)`; nodes increase.
    """
    num_points = check_count(num_points, "num_points", minimum=1)
    return _map_to_interval(_gauss_legendre_reference(num_points), low, high, dtype)


def _cast_values(values: Array, dtype) -> Array:
    # Strict promotion refuses to mix an integrand's dtype with the rule's, so the values are
    # cast explicitly: real ones to the rule's dtype, complex ones to the matching complex dtype.
    values = jnp.asarray(values)
    if jnp.issubdtype(values.dtype, jnp.complexfloating):
        return values.astype(np.result_type(dtype, np.complex64))
    return values.astype(dtype)


def sum_over_points(
    integrand: Callable,
    locate: Callable[[Array], tuple[Array, Array]],
    total: int,
    chunk_size: int,
    dtype,
) -> Array:
    """sum_k w_k f(x_k) over k < total, evaluated `chunk_size` points at a time.

    `locate(indices)` returns the points `(chunk, ...)` and weights `(chunk,)` for int32 flat
    indices, so the full set of nodes need never exist in memory. Each chunk is summed on its
    own and the chunk sums are added at the end: a two-level sum whose rounding error grows
    like chunk_size + total / chunk_size rather than total.
    """
    chunk_size = check_count(chunk_size, "chunk_size", minimum=1)
    size = min(chunk_size, total)

    def chunk_sum(start):
        indices = start + jnp.arange(size, dtype=jnp.int32)
        valid = indices < total
        points, weights = locate(jnp.where(valid, indices, 0))
        values = _cast_values(jax.vmap(integrand)(points), dtype)
        mask = valid.reshape((size,) + (1,) * (values.ndim - 1))
        weights = weights.reshape(mask.shape).astype(values.dtype)
        # Padding points repeat node 0 and are dropped here, not weighted by zero, so an
        # infinite value there cannot turn into 0 * inf = NaN.
        return jnp.where(mask, weights * values, 0).sum(0)

    if total <= chunk_size:
        return chunk_sum(jnp.asarray(0, jnp.int32))
    num_chunks = -(-total // chunk_size)
    starts = jnp.arange(num_chunks, dtype=jnp.int32) * jnp.int32(chunk_size)
    return lax.map(chunk_sum, starts).sum(0)


def integrate_rule(
    integrand: Callable,
    nodes: Float[Array, " num_points *point_shape"],
    weights: Float[Array, " num_weights"],
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> Inexact[Array, "*channels"]:
    """Apply a quadrature rule: sum_i weights[i] * integrand(nodes[i]).

    This is the kernel behind the `integrate_*` functions; use it with nodes from any `*_rule`
    (or `tensor_rule`). The measure is whatever the weights carry (Lebesgue for all rules here).
    Points are evaluated `chunk_size` at a time with `vmap` inside `lax.map`, so memory stays
    bounded for any number of nodes.

    Args:
        integrand: maps one node, shape `point_shape` (`()` in 1-D, `(s,)` for a tensor rule),
            to a value of shape `(*channels)`. Real values are cast to the weights' dtype,
            complex ones to the matching complex dtype.
        nodes: shape `(num_points, *point_shape)`.
        weights: shape `(num_points,)`.
        chunk_size: static number of points evaluated together.

    Returns:
        The estimate, shape `(*channels)`.
    """
    num_points = nodes.shape[0]
    if weights.shape != (num_points,):
        raise ValueError(
            f"weights must have shape ({num_points},) to match nodes {nodes.shape}, "
            f"got {weights.shape}."
        )
    if num_points == 0:
        raise ValueError("A quadrature rule needs at least one node.")
    if nodes.dtype != weights.dtype:
        raise ValueError(f"nodes ({nodes.dtype}) and weights ({weights.dtype}) dtypes differ.")
    return sum_over_points(
        integrand,
        lambda indices: (nodes[indices], weights[indices]),
        num_points,
        chunk_size,
        weights.dtype,
    )


def integrate_rectangle(
    integrand: Callable,
    num_points,
    low: _Bound = 0.0,
    high: _Bound = 1.0,
    dtype=None,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> Inexact[Array, "*channels"]:
    """Integral of `integrand` over `[low, high]` by `rectangle_rule` (left Riemann sum).

    Measure: Lebesgue on the interval. Exact for constants only; error O(N^-1) for smooth f.

    Args:
        integrand: maps one scalar point x (shape `()`) to a value of shape `(*channels)`;
            it is batched internally with `vmap`, `chunk_size` points at a time.
        num_points: number of nodes N, a static Python int (>= 1).
        low: lower end of the interval, a scalar; low < high (checked when concrete;
            traced bounds are allowed, e.g. to differentiate with respect to them).
        high: upper end of the interval, a scalar (may be traced, as `low`).
        dtype: floating dtype of the rule; None means the default float.
        chunk_size: static number of points evaluated together.

    Returns:
        The estimate sum_i w_i f(x_i), shape `(*channels)`.
    """
    nodes, weights = rectangle_rule(num_points, low, high, dtype)
    return integrate_rule(integrand, nodes, weights, chunk_size=chunk_size)


def integrate_midpoint(
    integrand: Callable,
    num_points,
    low: _Bound = 0.0,
    high: _Bound = 1.0,
    dtype=None,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> Inexact[Array, "*channels"]:
    """Integral of `integrand` over `[low, high]` by `midpoint_rule` (composite midpoint).

    Measure: Lebesgue on the interval. Exact for degree <= 1; error O(N^-2) for smooth f.

    Args:
        integrand: maps one scalar point x (shape `()`) to a value of shape `(*channels)`;
            it is batched internally with `vmap`, `chunk_size` points at a time.
        num_points: number of nodes N, a static Python int (>= 1).
        low: lower end of the interval, a scalar; low < high (checked when concrete;
            traced bounds are allowed, e.g. to differentiate with respect to them).
        high: upper end of the interval, a scalar (may be traced, as `low`).
        dtype: floating dtype of the rule; None means the default float.
        chunk_size: static number of points evaluated together.

    Returns:
        The estimate sum_i w_i f(x_i), shape `(*channels)`.
    """
    nodes, weights = midpoint_rule(num_points, low, high, dtype)
    return integrate_rule(integrand, nodes, weights, chunk_size=chunk_size)


def integrate_trapezoid(
    integrand: Callable,
    num_points,
    low: _Bound = 0.0,
    high: _Bound = 1.0,
    dtype=None,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> Inexact[Array, "*channels"]:
    """Integral of `integrand` over `[low, high]` by `trapezoid_rule` (composite trapezoid).

    Measure: Lebesgue on the interval. Exact for degree <= 1; error O(N^-2) for smooth f.

    Args:
        integrand: maps one scalar point x (shape `()`) to a value of shape `(*channels)`;
            it is batched internally with `vmap`, `chunk_size` points at a time.
        num_points: number of nodes N, a static Python int (>= 2).
        low: lower end of the interval, a scalar; low < high (checked when concrete;
            traced bounds are allowed, e.g. to differentiate with respect to them).
        high: upper end of the interval, a scalar (may be traced, as `low`).
        dtype: floating dtype of the rule; None means the default float.
        chunk_size: static number of points evaluated together.

    Returns:
        The estimate sum_i w_i f(x_i), shape `(*channels)`.
    """
    nodes, weights = trapezoid_rule(num_points, low, high, dtype)
    return integrate_rule(integrand, nodes, weights, chunk_size=chunk_size)


def integrate_simpson(
    integrand: Callable,
    num_points,
    low: _Bound = 0.0,
    high: _Bound = 1.0,
    dtype=None,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> Inexact[Array, "*channels"]:
    """Integral of `integrand` over `[low, high]` by `simpson_rule` (composite Simpson).

    Measure: Lebesgue on the interval. Exact for degree <= 3; error O(N^-4) for smooth f.

    Args:
        integrand: maps one scalar point x (shape `()`) to a value of shape `(*channels)`;
            it is batched internally with `vmap`, `chunk_size` points at a time.
        num_points: number of nodes N, a static Python int (odd, >= 3).
        low: lower end of the interval, a scalar; low < high (checked when concrete;
            traced bounds are allowed, e.g. to differentiate with respect to them).
        high: upper end of the interval, a scalar (may be traced, as `low`).
        dtype: floating dtype of the rule; None means the default float.
        chunk_size: static number of points evaluated together.

    Returns:
        The estimate sum_i w_i f(x_i), shape `(*channels)`.
    """
    nodes, weights = simpson_rule(num_points, low, high, dtype)
    return integrate_rule(integrand, nodes, weights, chunk_size=chunk_size)


def integrate_gauss_legendre(
    integrand: Callable,
    num_points,
    low: _Bound = 0.0,
    high: _Bound = 1.0,
    dtype=None,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> Inexact[Array, "*channels"]:
    """Integral of `integrand` over `[low, high]` by `gauss_legendre_rule` (Gauss–Legendre).

    Measure: Lebesgue on the interval. Exact for degree <= 2N - 1; error falls geometrically
    in N for analytic f.

    Args:
        integrand: maps one scalar point x (shape `()`) to a value of shape `(*channels)`;
            it is batched internally with `vmap`, `chunk_size` points at a time.
        num_points: number of nodes N, a static Python int (>= 1).
        low: lower end of the interval, a scalar; low < high (checked when concrete;
            traced bounds are allowed, e.g. to differentiate with respect to them).
        high: upper end of the interval, a scalar (may be traced, as `low`).
        dtype: floating dtype of the rule; None means the default float.
        chunk_size: static number of points evaluated together.

    Returns:
        The estimate sum_i w_i f(x_i), shape `(*channels)`.
    """
    nodes, weights = gauss_legendre_rule(num_points, low, high, dtype)
    return integrate_rule(integrand, nodes, weights, chunk_size=chunk_size)
