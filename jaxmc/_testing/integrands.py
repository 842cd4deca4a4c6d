"""The six Genz test-integrand families on the unit cube, with their exact integrals.

Genz (1984, "Testing multidimensional integration routines") defined six parametric families on
[0, 1)^d, each stressing one feature an integrator may handle badly. With c_i >= 0 the "effective"
parameters (their sum sets the difficulty) and w_i in [0, 1] the "shift" parameters, in the form
used by Cuba's test suite (T. Hahn) and the Virtual Library of Simulation Experiments:

| family          | f(x)                                               |
| --------------- | -------------------------------------------------- |
| `oscillatory`   | cos(2 pi w_1 + sum_i c_i x_i)                      |
| `product_peak`  | prod_i (c_i^-2 + (x_i - w_i)^2)^-1                 |
| `corner_peak`   | (1 + sum_i c_i x_i)^-(d + 1)                       |
| `gaussian`      | exp(-sum_i c_i^2 (x_i - w_i)^2)                    |
| `continuous`    | exp(-sum_i c_i abs(x_i - w_i))                     |
| `discontinuous` | 0 if x_1 > w_1 or x_2 > w_2, else exp(sum_i c_i x_i) |

Every integral is with respect to Lebesgue measure on the unit cube and is known in closed form
in any dimension (`genz_integral`, float64 on the host); see `docs/integrands.md`.

`genz_instance` draws one random member by Cuba's protocol (c and w uniform in [0, 1), then c
rescaled so that sum_i c_i equals the family's difficulty) and `genz_suite` draws a whole test
suite. The result is a `GenzIntegrand`: an `equinox.Module` that evaluates one point (jit / vmap /
grad, float32 or float64) and carries its exact `integral`.
"""

from __future__ import annotations

import decimal
import math
from collections.abc import Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = [
    "CORNER_PEAK_EXACT_MAX_DIMENSION",
    "CUBA_DIFFICULTY",
    "DEFAULT_DIFFICULTY",
    "GENZ_FAMILIES",
    "GenzIntegrand",
    "NOVAK_RITTER_DIFFICULTY",
    "genz_instance",
    "genz_integral",
    "genz_suite",
]

# Genz's numbering: family k is GENZ_FAMILIES[k - 1].
GENZ_FAMILIES = (
    "oscillatory",
    "product_peak",
    "corner_peak",
    "gaussian",
    "continuous",
    "discontinuous",
)

# The difficulties (target sum_i c_i) that Cuba's test suite uses: T. Hahn's Mathematica script
# `testsuite.m` in the Cuba distribution, `difficulty[fam_] := {6.0, 18.0, 2.2, 15.2, 16.1, 16.4}`
# (the same values are quoted as "Cuba Test Suite (T. Hahn)" in mppmu/qmc,
# examples/1000_genz_demo.cpp). They are the same for every dimension.
CUBA_DIFFICULTY = dict(zip(GENZ_FAMILIES, (6.0, 18.0, 2.2, 15.2, 16.1, 16.4), strict=True))

# The difficulties of Novak and Ritter (also Barthelmann, Novak and Ritter 2000), which are the
# d = 10 values of Genz's dimension-scaled difficulties h_k / d^e_k. Cuba's script lists them in a
# comment (with 2.04 for the continuous family; most reproductions, and the dimension-scaled
# table 2040 / 10^2, give 20.4, which is used here).
NOVAK_RITTER_DIFFICULTY = dict(zip(GENZ_FAMILIES, (9.0, 7.25, 1.85, 7.03, 20.4, 4.3), strict=True))

DEFAULT_DIFFICULTY = CUBA_DIFFICULTY

# Up to this dimension the corner peak's integral is the exact inclusion-exclusion sum over the
# 2^d vertices, evaluated in decimal arithmetic with enough digits to absorb the cancellation
# (d = 16: ~0.05 s, d = 20: ~1 s on one core). Above it, the one-dimensional Laplace form (see
# `_corner_peak_laplace`), which has no cancellation at all; the two agree to ~1e-15 relative
# where both apply (tests/test_integrands.py).
CORNER_PEAK_EXACT_MAX_DIMENSION = 16


def _check_family(family) -> str:
    if not isinstance(family, str) or family not in GENZ_FAMILIES:
        raise ValueError(f"family must be one of {GENZ_FAMILIES}, got {family!r}.")
    return family


def _check_dimension(family: str, dimension) -> int:
    if isinstance(dimension, bool) or not isinstance(dimension, (int, np.integer)):
        raise ValueError(f"dimension must be a Python int, got {dimension!r}.")
    dimension = int(dimension)
    if dimension < 1:
        raise ValueError(f"dimension must be at least 1, got {dimension}.")
    if family == "discontinuous" and dimension < 2:
        # Genz's discontinuous family cuts the cube along x_1 and x_2; there is no x_2 in 1-D.
        raise ValueError(
            "the discontinuous family needs dimension >= 2 (it is cut along x_1 and x_2), "
            f"got {dimension}."
        )
    return dimension


def _check_parameters(family: str, c, w) -> tuple[np.ndarray, np.ndarray]:
    try:
        c = np.array(c, dtype=np.float64)
        w = np.array(w, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"c and w must be real arrays: {error}") from None
    if c.ndim != 1 or w.shape != c.shape:
        raise ValueError(f"c and w must have the same shape (d,), got {c.shape} and {w.shape}.")
    _check_dimension(family, c.shape[0])
    if not (np.all(np.isfinite(c)) and np.all(c >= 0.0)):
        raise ValueError(f"c must be finite and non-negative, got {c}.")
    if not (np.all(np.isfinite(w)) and np.all((w >= 0.0) & (w <= 1.0))):
        raise ValueError(f"w must lie in [0, 1], got {w}.")
    c.setflags(write=False)
    w.setflags(write=False)
    return c, w


# ---------------------------------------------------------------------------------------------
# Closed forms (float64, host). Each one-dimensional factor is written so that no two terms of
# similar size are subtracted: expm1 instead of exp(.) - 1, sums of non-negative terms.


def _ratio_or_limit(numerator: float, c: float, limit: float) -> float:
    return limit if c == 0.0 else numerator / c


def _oscillatory(c: np.ndarray, w: np.ndarray) -> float:
    # Real part of exp(2 pi i w_1) prod_i (exp(i c_i) - 1) / (i c_i).
    phase = 2.0 * math.pi * float(w[0]) + math.fsum(c.tolist()) / 2.0
    factors = [_ratio_or_limit(2.0 * math.sin(ci / 2.0), ci, 1.0) for ci in c.tolist()]
    return math.cos(phase) * math.prod(factors)


def _product_peak(c: np.ndarray, w: np.ndarray) -> float:
    # int_0^1 c^2 / (1 + c^2 (x - w)^2) dx = c (atan(c (1 - w)) + atan(c w)).
    return math.prod(
        ci * (math.atan(ci * (1.0 - wi)) + math.atan(ci * wi))
        for ci, wi in zip(c.tolist(), w.tolist(), strict=True)
    )


def _gaussian(c: np.ndarray, w: np.ndarray) -> float:
    # int_0^1 exp(-c^2 (x - w)^2) dx = sqrt(pi) / (2 c) (erf(c (1 - w)) + erf(c w)); w in [0, 1]
    # makes both erf arguments non-negative, so the sum never cancels.
    return math.prod(
        _ratio_or_limit(
            math.sqrt(math.pi) / 2.0 * (math.erf(ci * (1.0 - wi)) + math.erf(ci * wi)), ci, 1.0
        )
        for ci, wi in zip(c.tolist(), w.tolist(), strict=True)
    )


def _continuous(c: np.ndarray, w: np.ndarray) -> float:
    # int_0^1 exp(-c |x - w|) dx = (2 - exp(-c w) - exp(-c (1 - w))) / c.
    return math.prod(
        _ratio_or_limit(-math.expm1(-ci * wi) - math.expm1(-ci * (1.0 - wi)), ci, 1.0)
        for ci, wi in zip(c.tolist(), w.tolist(), strict=True)
    )


def _discontinuous(c: np.ndarray, w: np.ndarray) -> float:
    # prod_{i <= 2} (exp(c_i w_i) - 1) / c_i  *  prod_{i > 2} (exp(c_i) - 1) / c_i.
    cut = [_ratio_or_limit(math.expm1(ci * wi), ci, wi) for ci, wi in zip(c[:2], w[:2])]
    free = [_ratio_or_limit(math.expm1(ci), ci, 1.0) for ci in c[2:].tolist()]
    return math.prod(cut) * math.prod(free)


def _log_h(v: np.ndarray) -> np.ndarray:
    """log h(v) = log((1 - exp(-v)) / v) for v >= 0 (0 at v = 0), to ~1e-16 absolute.

    log(-expm1(-v)) - log(v) subtracts two nearly equal logarithms for small v (an absolute error
    ~ eps |log v| per coordinate, which the corner peak's sum over d coordinates would add up):
    below v = 1/4 the series of -v/2 + log(sinh(v/2) / (v/2)) is used instead.
    """
    v2 = v * v
    series = -v / 2.0 + v2 * (
        1 / 24 - v2 * (1 / 2880 - v2 * (1 / 181440 - v2 * (1 / 9676800 - v2 / 479001600)))
    )
    large = v >= 0.25
    safe = np.where(large, v, 1.0)
    return np.where(large, np.log(-np.expm1(-safe)) - np.log(safe), series)


# B_2k / (2k (2k - 1)) of Stirling's series for log Gamma.
_STIRLING = (
    1 / 12,
    -1 / 360,
    1 / 1260,
    -1 / 1680,
    1 / 1188,
    -691 / 360360,
    1 / 156,
    -3617 / 122400,
)


def _log_gamma_mode_offset(z: float) -> float:
    """z log z - z - lgamma(z), without the cancellation of the three large terms for large z."""
    if z < 10.0:
        return z * math.log(z) - z - math.lgamma(z)
    # Stirling: lgamma(z) = (z - 1/2) log z - z + log(2 pi) / 2 + sum_k S_k z^(1 - 2k); the
    # omitted terms are below 1e-17 for z >= 10.
    series = math.fsum(coefficient * z ** (1 - 2 * k) for k, coefficient in enumerate(_STIRLING, 1))
    return 0.5 * math.log(z) - 0.5 * math.log(2.0 * math.pi) - series


def _corner_peak_log_laplace(c: np.ndarray) -> float:
    """log of the corner-peak integral, as log E[prod_i h(c_i T)], T ~ Gamma(d + 1, 1).

    Here h(v) = (1 - e^-v) / v: from (1 + a)^-(d+1) = (1/d!) int_0^inf t^d e^-(1+a) t dt and
    int_0^1 e^-c t x dx = h(c t). The integrand t^d e^-t / d! prod_i h(c_i t) is positive, so
    nothing cancels in any dimension. In u = log(t / (d + 1)) its log is
    C + (d + 1) (u - expm1(u)) + sum_i log h(c_i (d + 1) e^u) with the constant
    C = (d + 1) log(d + 1) - (d + 1) - lgamma(d + 1) kept apart, so the terms that vary are small
    near the peak and carry little rounding. The trapezoid rule in u (geometrically convergent for
    this analytic integrand with decaying ends) runs over a range widened until both ends are e^-60
    below the peak, with the step halved until two steps agree to 1e-14 (plus the rounding of
    the log-integrand, ~ eps |log I|) in the log.
    """
    dimension = c.shape[0]
    size = dimension + 1.0
    constant = _log_gamma_mode_offset(size)

    def log_integrand(u: np.ndarray) -> np.ndarray:
        t = size * np.exp(u)
        return size * (u - np.expm1(u)) + _log_h(np.outer(t, c)).sum(axis=1)

    lower, upper = -2.0 - math.log(size), 2.0
    for _ in range(200):
        peak = log_integrand(np.linspace(lower, upper, 513)).max()
        ends = log_integrand(np.array([lower, upper]))
        if ends[0] < peak - 60.0 and ends[1] < peak - 60.0:
            break
        if ends[0] >= peak - 60.0:
            lower -= 4.0
        if ends[1] >= peak - 60.0:
            upper += 1.0
    else:  # pragma: no cover - the integrand decays like t^(d+1) and e^-t at the two ends
        raise RuntimeError("corner-peak quadrature range did not converge")
    # The Gamma bulk has width ~ 1/sqrt(d + 1) in u: the step must resolve it.
    step = min(0.125, 0.5 / math.sqrt(size))
    previous = None
    for _ in range(8):
        values = log_integrand(np.arange(lower, upper + step, step))
        top = values.max()
        current = top + math.log(step * math.fsum(np.exp(values - top).tolist()))
        # Each log-integrand value carries a rounding error ~ eps |log value|: the tolerance too.
        tolerance = 1e-14 + 8.0 * np.finfo(np.float64).eps * abs(current)
        if previous is not None and abs(current - previous) <= tolerance:
            return constant + current
        previous, step = current, step / 2.0
    raise RuntimeError("corner-peak quadrature did not converge")  # pragma: no cover


def _corner_peak_laplace(c: np.ndarray) -> float:
    """Corner-peak integral from its cancellation-free Laplace form (any dimension)."""
    return math.exp(_corner_peak_log_laplace(c))


def _corner_peak_inclusion_exclusion(c: np.ndarray) -> float:
    """Corner-peak integral by the exact vertex sum, in decimal arithmetic.

    With m non-zero c_i and q = d + 1 - m, integrating one coordinate at a time gives
    (q - 1)! / (d! prod_{c_i > 0} c_i) * sum_S (-1)^|S| (1 + sum_{i in S} c_i)^-q over the 2^m
    subsets S of the non-zero coordinates (q = 1 and the usual formula when no c_i is zero). The
    float64 c_i are exact dyadic rationals: subset sums are exact integers, and the terms are
    summed with enough decimal digits that the cancellation (up to 2^m terms of size <= 1 for a
    sum of size d! prod c_i I / (q - 1)!) leaves ~20 correct digits.
    """
    dimension = c.shape[0]
    nonzero = [value for value in c.tolist() if value > 0.0]
    count = len(nonzero)
    power = dimension + 1 - count
    if count == 0:
        return 1.0
    log10_sum = (
        _corner_peak_log_laplace(c) / math.log(10.0)
        + math.fsum(math.log10(value) for value in nonzero)
        + (math.lgamma(dimension + 1) - math.lgamma(power)) / math.log(10.0)
    )
    digits = 25 + math.ceil(count * math.log10(2.0) + max(0.0, -log10_sum))
    # c_i = numerator_i / 2^exponent_i exactly; bring all to the common denominator 2^bits.
    ratios = [value.as_integer_ratio() for value in nonzero]
    bits = max(denominator.bit_length() - 1 for _, denominator in ratios)
    integers = [
        numerator << (bits - denominator.bit_length() + 1) for numerator, denominator in ratios
    ]
    one = 1 << bits
    with decimal.localcontext(decimal.Context(prec=digits)):
        scale = decimal.Decimal(one)
        total = decimal.Decimal(1)
        subset_sum, gray, sign = 0, 0, 1
        # Gray-code order: each step adds or removes one coordinate, so |S| flips parity.
        for step in range(1, 1 << count):
            bit = (step & -step).bit_length() - 1
            subset_sum += -integers[bit] if (gray >> bit) & 1 else integers[bit]
            gray ^= 1 << bit
            sign = -sign
            term = (scale / decimal.Decimal(one + subset_sum)) ** power
            total = total + term if sign > 0 else total - term
        denominator = decimal.Decimal(math.factorial(dimension))
        for value in nonzero:
            denominator *= decimal.Decimal(value)
        return float(total * decimal.Decimal(math.factorial(power - 1)) / denominator)


def _corner_peak(c: np.ndarray, w: np.ndarray) -> float:
    del w  # the corner peak has no shift
    if c.shape[0] <= CORNER_PEAK_EXACT_MAX_DIMENSION:
        return _corner_peak_inclusion_exclusion(c)
    return _corner_peak_laplace(c)


_INTEGRALS = {
    "oscillatory": _oscillatory,
    "product_peak": _product_peak,
    "corner_peak": _corner_peak,
    "gaussian": _gaussian,
    "continuous": _continuous,
    "discontinuous": _discontinuous,
}


def genz_integral(family, c, w) -> float:
    """Exact integral of a Genz integrand over [0, 1]^d (Lebesgue measure), as a float64.

    Closed forms (products over i = 1..d of one-dimensional integrals, except the corner peak):

    - oscillatory: cos(2 pi w_1 + sum_i c_i / 2) prod_i 2 sin(c_i / 2) / c_i;
    - product peak: prod_i c_i (atan(c_i (1 - w_i)) + atan(c_i w_i));
    - corner peak: sum over subsets S of {1..d} of (-1)^|S| / (d! prod_i c_i (1 + sum_S c_i)),
      exact (decimal arithmetic) for d <= `CORNER_PEAK_EXACT_MAX_DIMENSION`, beyond that the
      equal, cancellation-free E[prod_i (1 - exp(-c_i T)) / (c_i T)] with T ~ Gamma(d + 1, 1)
      by a converged quadrature (relative error ~1e-15);
    - gaussian: prod_i sqrt(pi) / (2 c_i) (erf(c_i (1 - w_i)) + erf(c_i w_i));
    - continuous: prod_i (2 - exp(-c_i w_i) - exp(-c_i (1 - w_i))) / c_i;
    - discontinuous: prod_{i <= 2} (exp(c_i w_i) - 1) / c_i prod_{i > 2} (exp(c_i) - 1) / c_i.
    Each factor is evaluated without cancellation (expm1, sums of non-negative terms) and takes
    its limit at c_i = 0. The result is accurate to a few float64 ulps times d.

    Args:
        family: one of `GENZ_FAMILIES`.
        c: effective parameters, shape `(d,)`, finite and >= 0.
        w: shift parameters, shape `(d,)`, in [0, 1] (unused by the corner peak; only w_1 by the
            oscillatory family).

    Returns:
        The integral as a Python float.

    Raises:
        ValueError: unknown family, shapes other than `(d,)` and `(d,)`, d < 1, d < 2 for the
            discontinuous family, negative or non-finite c, w outside [0, 1].
    """
    family = _check_family(family)
    c, w = _check_parameters(family, c, w)
    return float(_INTEGRALS[family](c, w))


def _evaluate(family: str, c: Array, w: Array, x: Array) -> Array:
    if family == "oscillatory":
        return jnp.cos(2.0 * math.pi * w[0] + jnp.sum(c * x))
    if family == "product_peak":
        # c^2 / (1 + (c (x - w))^2) equals (c^-2 + (x - w)^2)^-1 and stays finite at c = 0.
        return jnp.prod(c**2 / (1.0 + (c * (x - w)) ** 2))
    if family == "corner_peak":
        return jnp.exp(-(x.shape[0] + 1.0) * jnp.log1p(jnp.sum(c * x)))
    if family == "gaussian":
        return jnp.exp(-jnp.sum((c * (x - w)) ** 2))
    if family == "continuous":
        return jnp.exp(-jnp.sum(c * jnp.abs(x - w)))
    inside = (x[0] <= w[0]) & (x[1] <= w[1])
    return jnp.where(inside, jnp.exp(jnp.sum(c * x)), 0.0)


class GenzIntegrand(eqx.Module):
    """One Genz test integrand on [0, 1)^d with its exact integral (Lebesgue measure).

    Call it on one point `x` of shape `(d,)` (float32 or float64; the parameters are cast to
    `x.dtype`); batch with `jax.vmap`. It vmaps and differentiates like any function. It is an
    `equinox.Module` whose array leaves are `c`, `w` and the integral (`family` is static): jit it
    with `eqx.filter_jit(integrand)` or `jax.jit(lambda x: integrand(x))` (plain
    `jax.jit(integrand)` would hash the arrays and fails), or pass it through `jax.jit` /
    `eqx.filter_jit` as an argument, so that every instance of one family and dimension shares
    one compilation.

    Attributes:
        family: one of `GENZ_FAMILIES` (static).
        c: effective parameters, float64 `(d,)`, >= 0; sum(c) is the difficulty.
        w: shift parameters, float64 `(d,)`, in [0, 1].
        integral: the exact integral over [0, 1]^d (`genz_integral`), a Python float (a
            property; read it outside `jit`).

    The integral is stored as a float64 0-d array leaf rather than a static float, so that a
    new instance does not force a new compilation.
    """

    family: str = eqx.field(static=True)
    c: Float[np.ndarray, " dimension"]
    w: Float[np.ndarray, " dimension"]
    _integral: Float[np.ndarray, ""]

    def __init__(self, family, c, w):
        """Check the parameters and compute the exact integral (host, float64).

        Args:
            family: one of `GENZ_FAMILIES`.
            c: shape `(d,)`, finite, >= 0.
            w: shape `(d,)`, in [0, 1].

        Raises:
            ValueError: as `genz_integral`.
        """
        self.family = _check_family(family)
        self.c, self.w = _check_parameters(self.family, c, w)
        integral = np.array(_INTEGRALS[self.family](self.c, self.w), dtype=np.float64)
        integral.setflags(write=False)
        self._integral = integral

    @property
    def integral(self) -> float:
        """The exact integral over [0, 1]^d (Lebesgue measure), float64."""
        return float(self._integral)

    @property
    def dimension(self) -> int:
        """d, the number of coordinates of a point."""
        return self.c.shape[-1]

    @property
    def difficulty(self) -> float:
        """sum_i c_i, the quantity Genz's difficulty protocol prescribes."""
        return math.fsum(np.asarray(self.c, np.float64).tolist())

    # The shape is checked by hand (not in the annotation) so a wrong one is a ValueError.
    def __call__(self, x: Float[Array, ...]) -> Float[Array, ""]:
        """f(x) at one point `x` of shape `(d,)` in [0, 1)^d, in `x.dtype`."""
        x = jnp.asarray(x)
        if x.shape != (self.dimension,):
            raise ValueError(
                f"x must have shape ({self.dimension},) (one point); got {x.shape}. "
                "Batch with jax.vmap."
            )
        c = jnp.asarray(self.c, x.dtype)
        w = jnp.asarray(self.w, x.dtype)
        return _evaluate(self.family, c, w, x)


def _uniform_float64(key, dimension: int) -> np.ndarray:
    # 53-bit uniforms in [0, 1) built from 32-bit words on the host, so an instance does not
    # depend on whether x64 is enabled.
    words = np.asarray(jax.random.bits(key, (2, dimension), jnp.uint32)).astype(np.uint64)
    return ((words[0] >> 5) * 2.0**26 + (words[1] >> 6)) / 2.0**53


# `family`, `dimension` and `difficulty` are checked by hand rather than annotated, so that a
# wrong type is the documented `ValueError` under runtime type checking too.
def genz_instance(family, dimension, *, key, difficulty=None) -> GenzIntegrand:
    """A random Genz integrand drawn by Cuba's difficulty protocol.

    w and r are drawn uniform in [0, 1)^d from `key` (`c_key, w_key = jax.random.split(key)`,
    53-bit floats formed on the host: the same instance with or without x64), and
    c = difficulty * r / sum(r), so that sum_i c_i equals the difficulty. The default difficulty
    is `DEFAULT_DIFFICULTY[family]` (= `CUBA_DIFFICULTY`, the values of Cuba's test suite,
    independent of d); `NOVAK_RITTER_DIFFICULTY` holds Novak and Ritter's (d = 10) values.
    Larger difficulties make sharper peaks, faster oscillation and larger ranges.

    Not traceable (it checks and computes the exact integral on the host).

    Args:
        family: one of `GENZ_FAMILIES`.
        dimension: d >= 1 (>= 2 for `discontinuous`).
        key: a typed `jax.random.key(seed)` or a legacy raw key.
        difficulty: target sum_i c_i (finite, > 0); default the family's Cuba difficulty.

    Returns:
        A `GenzIntegrand` with `c`, `w` of shape `(d,)` and its exact `integral`.

    Raises:
        ValueError: unknown family, d < 1 (or < 2 for `discontinuous`), difficulty not finite
            and positive.
    """
    from .._points._common import check_key  # late: the testing kit sits above points

    family = _check_family(family)
    dimension = _check_dimension(family, dimension)
    key = check_key(key)
    if difficulty is None:
        difficulty = DEFAULT_DIFFICULTY[family]
    if isinstance(difficulty, bool) or not (
        isinstance(difficulty, (int, float)) and math.isfinite(difficulty) and difficulty > 0
    ):
        raise ValueError(f"difficulty must be a finite positive number, got {difficulty!r}.")
    c_key, w_key = jax.random.split(key)
    raw = _uniform_float64(c_key, dimension)
    total = math.fsum(raw.tolist())
    if total == 0.0:  # pragma: no cover - probability 2^-53d
        raise ValueError("every drawn c_i is zero; use another key.")
    c = raw * (float(difficulty) / total)
    return GenzIntegrand(family, c, _uniform_float64(w_key, dimension))


def genz_suite(
    dimension,
    *,
    key,
    num_instances,
    families: Sequence[str] = GENZ_FAMILIES,
    difficulty: Mapping[str, float] | None = None,
) -> list[GenzIntegrand]:
    """`num_instances` random integrands of each family (Cuba's protocol, `genz_instance`).

    Args:
        dimension: d for every instance (>= 2 while `discontinuous` is among the families).
        key: a typed or legacy key; family k uses the k-th of `jax.random.split(key, len(families))`
            and its instance j the j-th of a further split (with JAX's default partitionable
            threefry keys, asking for more instances keeps the first ones).
        num_instances: instances per family, >= 1.
        families: which families, in order (default all six, in Genz's order).
        difficulty: per-family difficulties overriding `DEFAULT_DIFFICULTY` (a mapping from family
            name to target sum_i c_i; missing families keep their default).

    Returns:
        A list of `len(families) * num_instances` `GenzIntegrand`s, family-major.

    Raises:
        ValueError: as `genz_instance`; `num_instances` < 1; an empty or unknown family list, or
            difficulty keys that are not family names.
    """
    from .._points._common import check_key

    key = check_key(key)
    if isinstance(num_instances, bool) or not isinstance(num_instances, int) or num_instances < 1:
        raise ValueError(f"num_instances must be a positive int, got {num_instances!r}.")
    families = tuple(_check_family(family) for family in families)
    if not families:
        raise ValueError("families must name at least one Genz family.")
    difficulty = {} if difficulty is None else dict(difficulty)
    unknown = set(difficulty) - set(GENZ_FAMILIES)
    if unknown:
        raise ValueError(f"difficulty names unknown families {sorted(unknown)}.")
    for family in families:
        _check_dimension(family, dimension)
    suite = []
    for family, family_key in zip(families, jax.random.split(key, len(families)), strict=True):
        for instance_key in jax.random.split(family_key, num_instances):
            suite.append(
                genz_instance(
                    family, dimension, key=instance_key, difficulty=difficulty.get(family)
                )
            )
    return suite
