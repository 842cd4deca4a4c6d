"""Support coverage: does a proposal's pdf vanish where the integrand does not?

An importance-sampling estimate f(X)/p(X) never visits the region where p = 0, so when f is
nonzero there the estimate converges, with a confident error bar, to the integral over the
proposal's support only. The proposal's own samples cannot show it; uniform points of the
integration domain can.
"""

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._result import CheckResult

DEFAULT_POINTS = 1 << 16
_SPHERES = {"sphere": 4.0 * np.pi, "hemisphere": 2.0 * np.pi}
_BOXES = {"interval": ((0.0,), (1.0,)), "square": ((0.0, 0.0), (1.0, 1.0))}


@dataclasses.dataclass(frozen=True, eq=False)
class SupportResult(CheckResult):
    """Outcome of `support_coverage`.

    Errors are standard errors of the uniform-point estimates (in the domain's measure: length,
    area, volume or solid angle).

    Attributes:
        passed: no domain point had pdf = 0 with f != 0, and f and the pdf were finite there.
        message: one line with the uncovered measure and integral (± standard errors).
        num_points: uniform points of the domain evaluated.
        domain_measure: the domain's total measure (e.g. 1 for [0, 1], 4 pi for the sphere).
        uncovered_fraction: fraction of the domain where pdf = 0, and `uncovered_fraction_error`.
        uncovered_measure: domain_measure * uncovered_fraction, and `uncovered_measure_error`.
        uncovered_integral: integral of f over {pdf = 0}, and `uncovered_integral_error`: what
            an importance-sampling estimate with this proposal misses.
        num_witnesses: points with pdf = 0 and f != 0 (any one proves the support is missed).
        num_nonfinite: points where f or the pdf is NaN or infinite.
    """

    passed: bool
    message: str
    num_points: int
    domain_measure: float
    uncovered_fraction: float
    uncovered_fraction_error: float
    uncovered_measure: float
    uncovered_measure_error: float
    uncovered_integral: np.ndarray
    uncovered_integral_error: np.ndarray
    num_witnesses: int
    num_nonfinite: int


def _domain_points(domain, count: int, key, dtype) -> tuple[jnp.ndarray, float, str]:
    """(count, k) uniform points of `domain`, its measure and a name for messages."""
    if isinstance(domain, str):
        if domain in _SPHERES:
            # Normalized Gaussians are uniform on the sphere; |z| folds them onto z >= 0.
            directions = jax.random.normal(key, (count, 3), dtype)
            directions = directions / jnp.linalg.norm(directions, axis=1, keepdims=True)
            if domain == "hemisphere":
                directions = directions.at[:, 2].set(jnp.abs(directions[:, 2]))
            return directions, _SPHERES[domain], domain
        if domain not in _BOXES:
            raise ValueError(
                f"unknown domain {domain!r}; use one of {sorted(_SPHERES) + sorted(_BOXES)} "
                "or a box (low, high)."
            )
        domain = _BOXES[domain]
    try:
        low, high = domain
        low = np.atleast_1d(np.asarray(low, np.float64))
        high = np.atleast_1d(np.asarray(high, np.float64))
    except (TypeError, ValueError) as error:
        raise ValueError(f"cannot interpret {domain!r} as a domain.") from error
    if low.ndim != 1 or low.shape != high.shape:
        raise ValueError(f"box corners must be 1-D of equal length, got {low}, {high}.")
    if not (np.all(np.isfinite(low) & np.isfinite(high)) and np.all(high > low)):
        raise ValueError(f"box must be finite with high > low, got {low}, {high}.")
    u = jax.random.uniform(key, (count, low.size), dtype)
    points = jnp.asarray(low, dtype)[None, :] + u * jnp.asarray(high - low, dtype)[None, :]
    name = "box " + " x ".join(f"[{a:g}, {b:g}]" for a, b in zip(low, high))
    return points, float(np.prod(high - low)), name


def support_coverage(
    integrand: Callable,
    proposal,
    domain,
    *,
    num_points: int = DEFAULT_POINTS,
    key=None,
) -> SupportResult:
    """Check that `proposal`'s pdf is nonzero wherever `integrand` is, on uniform domain points.

    Draws `num_points` uniform points of the integration domain, evaluates `proposal.pdf` and
    `integrand` there, and estimates (plain Monte Carlo, with standard errors) the fraction and
    measure of the domain where pdf = 0 and the integral of f over it: the part of the integral
    an importance-sampling estimate with this proposal can never see. It fails when some point
    has pdf = 0 and f != 0 (or f or the pdf is not finite); regions smaller than about
    1 / `num_points` of the domain may be missed. Cost: `num_points` evaluations of f and the
    pdf, vmapped and jitted.

    Args:
        integrand: f(x) of one point, as `importance_sampling` calls it; output shape
            `(*channels)`.
        proposal: a distribution with `pdf` (and `sample` and `dimension`, used to find the
            shape of a point: domain points are reshaped to it, e.g. a scalar for
            `PiecewiseConstant1D`, `(1,)` for a 1-D `UniformBox`).
        domain: where f is integrated, in the proposal's measure: "sphere" or "hemisphere"
            (z >= 0; unit directions, solid angle), "interval" ([0, 1]), "square" ([0, 1]^2) or a
            box `(low, high)` of any dimension (Lebesgue measure), e.g. `(np.zeros(d),
            np.ones(d))` for the unit cube.
        num_points: uniform points to evaluate.
        key: PRNG key (default `jax.random.key(0)`, so the check is reproducible).

    Returns:
        A `SupportResult` (truthy when passed; `.check()` raises `AssertionError` with the
        numbers).
    """
    if not isinstance(num_points, int | np.integer) or num_points < 2:
        raise ValueError(f"num_points must be an int >= 2, got {num_points!r}.")
    if not callable(getattr(proposal, "pdf", None)):
        raise ValueError(f"the proposal must have a pdf, got {proposal!r}.")
    key = jax.random.key(0) if key is None else key
    dtype = jnp.zeros(()).dtype
    points, measure, name = _domain_points(domain, int(num_points), key, dtype)
    sample_shape = jax.eval_shape(proposal.sample, jnp.zeros((proposal.dimension,), dtype)).shape
    if int(np.prod(sample_shape)) != points.shape[1]:
        raise ValueError(
            f"{type(proposal).__name__} samples have shape {sample_shape}, but points of the "
            f"{name} have {points.shape[1]} coordinates."
        )
    points = points.reshape((points.shape[0], *sample_shape))

    @jax.jit
    @jax.vmap
    def evaluate(x):
        return jnp.asarray(proposal.pdf(x)), jnp.asarray(integrand(x))

    density, values = (np.asarray(array, np.float64) for array in evaluate(points))
    if density.shape != (points.shape[0],):
        raise ValueError(f"the proposal's pdf must be a scalar per point, got {density.shape[1:]}.")
    n = float(points.shape[0])
    channel_axes = tuple(range(1, values.ndim))
    nonfinite = ~np.isfinite(density) | ~np.all(np.isfinite(values), axis=channel_axes)
    uncovered = density == 0.0
    witnesses = uncovered & np.any(np.nan_to_num(values) != 0.0, axis=channel_axes)
    fraction = float(np.mean(uncovered))
    fraction_error = float(np.sqrt(fraction * (1.0 - fraction) / (n - 1.0)))
    mask = uncovered.reshape((-1,) + (1,) * len(channel_axes))
    missed = measure * np.where(mask, np.nan_to_num(values), 0.0)
    integral = np.asarray(missed.mean(axis=0))
    integral_error = np.asarray(missed.std(axis=0, ddof=1) / np.sqrt(n))

    summary = (
        f"pdf = 0 on {fraction:.4g} ± {fraction_error:.2g} of the {name} (measure "
        f"{measure * fraction:.4g} ± {measure * fraction_error:.2g} of {measure:.4g}); the "
        f"integrand's integral there is {_text(integral, '.4g')} ± {_text(integral_error, '.2g')}"
    )
    problems = []
    if np.any(witnesses):
        problems.append(
            f"{int(witnesses.sum())} of {int(n)} uniform points have pdf = 0 and f != 0: the "
            "proposal misses part of the integrand's support, so importance sampling converges "
            "to the wrong value (use a proposal covering the domain, or a mixture with a "
            "uniform one)"
        )
    if np.any(nonfinite):
        problems.append(f"f or the pdf is NaN or infinite at {int(nonfinite.sum())} points")
    passed = not problems
    message = ("passed: " if passed else "FAILED: ") + "; ".join([summary, *problems])
    return SupportResult(
        passed=passed,
        message=message,
        num_points=int(n),
        domain_measure=measure,
        uncovered_fraction=fraction,
        uncovered_fraction_error=fraction_error,
        uncovered_measure=measure * fraction,
        uncovered_measure_error=measure * fraction_error,
        uncovered_integral=np.asarray(integral),
        uncovered_integral_error=np.asarray(integral_error),
        num_witnesses=int(witnesses.sum()),
        num_nonfinite=int(nonfinite.sum()),
    )


def _text(values: np.ndarray, spec: str) -> str:
    flat = np.ravel(values)
    return (
        format(flat[0], spec)
        if flat.size == 1
        else "[" + ", ".join(format(v, spec) for v in flat) + "]"
    )
