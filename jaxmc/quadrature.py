"""Deterministic quadrature: the baselines the lecture compares Monte Carlo against.

A quadrature rule estimates I(f) = integral of f over a domain as sum_i w_i f(x_i) with nodes
x_i placed deterministically by the rule (not at random: these are not Monte Carlo methods).
All measures are Lebesgue (length on an interval, volume on a box).

Naming:
    * `*_rule(num_points, low, high, dtype) -> (nodes, weights)` builds a 1-D rule:
      `rectangle_rule` (left endpoints, error O(N^-1), the lecture's first rule),
      `midpoint_rule`, `trapezoid_rule` (error O(N^-2)), `simpson_rule` (O(N^-4), N odd),
      `gauss_legendre_rule` (exact up to degree 2N - 1).
    * `integrate_*(integrand, num_points, low, high)` applies the rule of the same name to a
      function of one scalar point; `integrate_rule(integrand, nodes, weights)` applies any
      rule.
    * `tensor_rule(rule, n, s, low, high)` and `integrate_tensor(integrand, rule, n, s, low,
      high)` form products over a box in s dimensions, where N = n^s points give
      O(N^(-r/s)); `points_per_axis_for_budget(N, s)` picks n for an equal budget N.

Sizes (`num_points`, `dimension`, ...) are static Python ints; bad sizes and concrete bounds
with low >= high raise ValueError at trace time.
"""

from ._quadrature._one_dimensional import DEFAULT_CHUNK_SIZE as DEFAULT_CHUNK_SIZE
from ._quadrature._one_dimensional import gauss_legendre_rule as gauss_legendre_rule
from ._quadrature._one_dimensional import integrate_gauss_legendre as integrate_gauss_legendre
from ._quadrature._one_dimensional import integrate_midpoint as integrate_midpoint
from ._quadrature._one_dimensional import integrate_rectangle as integrate_rectangle
from ._quadrature._one_dimensional import integrate_rule as integrate_rule
from ._quadrature._one_dimensional import integrate_simpson as integrate_simpson
from ._quadrature._one_dimensional import integrate_trapezoid as integrate_trapezoid
from ._quadrature._one_dimensional import midpoint_rule as midpoint_rule
from ._quadrature._one_dimensional import rectangle_rule as rectangle_rule
from ._quadrature._one_dimensional import simpson_rule as simpson_rule
from ._quadrature._one_dimensional import trapezoid_rule as trapezoid_rule
from ._quadrature._tensor import MAX_STREAMED_POINTS as MAX_STREAMED_POINTS
from ._quadrature._tensor import MAX_TENSOR_RULE_POINTS as MAX_TENSOR_RULE_POINTS
from ._quadrature._tensor import integrate_tensor as integrate_tensor
from ._quadrature._tensor import points_per_axis_for_budget as points_per_axis_for_budget
from ._quadrature._tensor import tensor_rule as tensor_rule

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "MAX_STREAMED_POINTS",
    "MAX_TENSOR_RULE_POINTS",
    "gauss_legendre_rule",
    "integrate_gauss_legendre",
    "integrate_midpoint",
    "integrate_rectangle",
    "integrate_rule",
    "integrate_simpson",
    "integrate_tensor",
    "integrate_trapezoid",
    "midpoint_rule",
    "points_per_axis_for_budget",
    "rectangle_rule",
    "simpson_rule",
    "tensor_rule",
    "trapezoid_rule",
]
