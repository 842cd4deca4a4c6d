"""Sampling a 1-D density whose CDF has no closed-form inverse, with `optimistix.root_find`."""

from collections.abc import Callable
from typing import ClassVar, Literal, final

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Float

from ._base import (
    AbstractDistribution,
    ArrayOrSequence,
    as_float_array,
    check_uniforms,
    is_concrete,
    safe_divide,
)

_RESIDUAL_SLACK = 16.0


class _BracketedNewtonState(eqx.Module):
    lower: Float[Array, ""]
    upper: Float[Array, ""]
    residual: Float[Array, ""]
    step_size: Float[Array, ""]
    previous_step_size: Float[Array, ""]


class _BracketedNewton(optx.AbstractRootFinder):
    """Newton's method safeguarded by bisection (Numerical Recipes' `rtsafe`), for scalar
    `fn` nondecreasing on the bracket `[options["lower"], options["upper"]]`, which must hold a
    root (`fn(lower) <= 0 <= fn(upper)`; no check, no flip).

    Each step evaluates `fn` and its derivative (one `jax.jvp`) at the iterate, shrinks the
    bracket by the sign of `fn` (`fn < 0`: new lower end, else new upper end), then takes the
    Newton step if the derivative is positive, the step stays in the bracket and it is at most
    half the step before last; otherwise it bisects. So it never leaves the bracket, moves where
    the derivative vanishes (a flat stretch of a CDF), replaces slow Newton progress by
    bisection's sure halving of the bracket, and converges quadratically near a simple root.
    Both branches are cheap arithmetic on the same evaluation, so under `vmap` no lane pays for
    a second solver.

    Stops when the last step (the Newton step, or half the bracket for bisection) is below
    `atol + rtol * |y|` and `|fn| < atol` at the point it started from.
    """

    rtol: float
    atol: float | Float[Array, ""]  # traced: `solve` sets it per sample
    norm: ClassVar[Callable] = jnp.abs

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        del fn, args, aux_struct, tags
        if jnp.shape(y) != () or f_struct.shape != ():
            raise ValueError("InverseCDF: the bracketed Newton solver needs a scalar function.")
        lower = jnp.asarray(options["lower"], f_struct.dtype)
        upper = jnp.asarray(options["upper"], f_struct.dtype)
        width = upper - lower
        return _BracketedNewtonState(
            lower=lower,
            upper=upper,
            residual=jnp.array(jnp.inf, f_struct.dtype),
            step_size=width,
            previous_step_size=width,
        )

    def step(self, fn, y, args, options, state, tags):
        del options, tags
        residual, slope, aux = jax.jvp(
            lambda point: fn(point, args), (y,), (jnp.ones_like(y),), has_aux=True
        )
        below = residual < 0
        lower = jnp.where(below, y, state.lower)
        upper = jnp.where(below, state.upper, y)
        newton_step = safe_divide(residual, slope)
        newton_y = y - newton_step
        # The rtsafe test: a Newton step that leaves the bracket, or that is not at most half
        # the step before last (slow progress, e.g. far from a simple root), is replaced by
        # bisection. At residual == 0, y is a root and the (zero) Newton step is kept.
        use_newton = (residual == 0) | (
            (slope > 0)
            & (newton_y >= lower)
            & (newton_y <= upper)
            & (2 * jnp.abs(newton_step) <= state.previous_step_size)
        )
        half_width = 0.5 * (upper - lower)
        new_y = jnp.where(use_newton, newton_y, lower + half_width)
        step_size = jnp.where(use_newton, jnp.abs(newton_step), half_width)
        new_state = _BracketedNewtonState(
            lower=lower,
            upper=upper,
            residual=residual,
            step_size=step_size,
            previous_step_size=state.step_size,
        )
        return new_y, new_state, aux

    def terminate(self, fn, y, args, options, state, tags):
        del fn, args, options, tags
        small_step = state.step_size < self.atol + self.rtol * jnp.abs(y)
        small_residual = jnp.abs(state.residual) < self.atol
        return small_step & small_residual, optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        del fn, args, options, state, tags, result
        return y, aux, {}


@final
class InverseCDF(AbstractDistribution):
    """Samples the density `pdf` on [low, high] by solving `cdf(x) = u` with optimistix.

    The CDF is renormalised to [low, high], `(cdf(x) - cdf(low)) / (cdf(high) - cdf(low))`, so
    passing an untruncated CDF with finite `low`, `high` gives the truncated distribution; the
    density is renormalised by the same mass. Measure: Lebesgue (per unit length).

    At construction the CDF is tabulated on `num_table` equally spaced points. For each `u` the
    table gives a bracket `[x_k, x_{k+1}]` that contains the root and an initial guess by linear
    interpolation of the inverse. Then:

    - `method="bisection"`: `optx.Bisection` on that bracket with `flip=False`. The residual
      `cdf(x) - u` increases with `x`, so no flip is needed; `flip="detect"` would evaluate both
      ends twice more and wrongly reject `u` that equals the CDF at a bracket end exactly.
    - `method="newton"`: Newton from the interpolated guess, safeguarded by bisection on the
      same bracket (a custom `optx.AbstractRootFinder`, Numerical Recipes' `rtsafe`): a Newton
      step is taken only when the derivative (by `jax.jvp` of the CDF) is positive and the step
      stays inside the bracket, which shrinks by the sign of `cdf(x) - u` at every iterate;
      otherwise the step bisects. So Newton also works where the density vanishes (a flat
      stretch of the CDF, where plain Newton cannot move) and never leaves the bracket; on
      smooth CDFs it needs 2-3 steps against bisection's ~log2(1/eps). Both branches reuse one
      evaluation, so under `vmap` no lane runs a second solver.

    Where the density vanishes on an interval the CDF is flat there; for u off that flat level
    the root is unique and lies outside the interval. At u exactly equal to the level every x of
    the interval is a root and either method returns one of them (which one depends on the table
    bracket), a choice that a continuous u meets with probability 0.

    The residual `cdf(x) - u` is divided by the bracket's mean density, a per-sample positive
    constant that leaves root and sign alone and puts it in x units. The default absolute
    tolerance is then `8 * eps * (u / mean_density + max(|low|, |high|))`: x is only defined up
    to the rounding of u and F (eps * u / density, large in the upper tail) and of x itself, so
    both steep and flat stretches of the CDF can meet it in float32. The residual test
    `|residual| < atol` is 16 times looser than the step test, because library CDFs (e.g.
    `betainc`) carry rounding noise of tens of eps; the step test sets the accuracy of x.

    Failures are never hidden: `sample` checks `solution.result` with `eqx.error_if` (the same
    mechanism as optimistix's `throw=True`, with a message naming this class), so a failed
    solve (e.g. the step budget exhausted) raises at run time; under `vmap`, if any sample
    fails. Samples are never returned from a failed solve.
    `solve(u)` returns the `optx.Solution` without throwing, so callers can inspect
    `solution.result` themselves. Samples are differentiable in parameters the `cdf` closes
    over as pytree leaves (e.g. an `eqx.Module`), by the implicit function theorem.

    Args:
        cdf: nondecreasing function `x -> F(x)` (scalar to scalar), jax-traceable.
        pdf: its derivative `x -> F'(x)` (scalar to scalar), up to the same constant factor.
        low: finite lower support bound, below `high`.
        high: finite upper support bound.
        method: `"bisection"` or `"newton"`.
        rtol: relative tolerance on x; default `8 * eps` of the dtype of `low`.
        atol: absolute tolerance on x (and on the x-scaled residual); default per sample, above.
        max_steps: solver step budget.
        num_table: number of tabulation points (at least 2).
    """

    cumulative: Callable[[Array], Array]
    density: Callable[[Array], Array]
    low: Float[Array, ""]
    high: Float[Array, ""]
    grid: Float[Array, " table"]
    table: Float[Array, " table"]
    method: Literal["bisection", "newton"] = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float | None = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)
    dimension: ClassVar[int] = 1
    measure: ClassVar[str] = "lebesgue"

    def __init__(
        self,
        cdf: Callable[[Array], Array],
        pdf: Callable[[Array], Array],
        low: ArrayOrSequence,
        high: ArrayOrSequence,
        *,
        method: str = "bisection",
        rtol: float | None = None,
        atol: float | None = None,
        max_steps: int = 128,
        num_table: int = 256,
    ):
        if method not in ("bisection", "newton"):
            raise ValueError(f"InverseCDF: method must be 'bisection' or 'newton', got {method!r}.")
        if num_table < 2:
            raise ValueError(f"InverseCDF: num_table must be at least 2, got {num_table}.")
        self.low = as_float_array(low, "InverseCDF low")
        self.high = as_float_array(high, "InverseCDF high", self.low.dtype)
        if self.low.shape != () or self.high.shape != ():
            raise ValueError("InverseCDF: low and high must be scalars.")
        self.cumulative = cdf
        self.density = pdf
        self.grid = jnp.linspace(self.low, self.high, num_table)
        raw = jax.vmap(cdf)(self.grid)
        if raw.shape != (num_table,):
            raise ValueError("InverseCDF: cdf must map a scalar to a scalar.")
        self.table = (raw - raw[0]) / (raw[-1] - raw[0])
        if is_concrete(self.low, self.high, self.table):
            if not bool(jnp.isfinite(self.low) & jnp.isfinite(self.high) & (self.low < self.high)):
                raise ValueError(f"InverseCDF: need finite low < high, got {low}, {high}.")
            if not bool(jnp.all(jnp.isfinite(self.table))) or not bool(raw[-1] > raw[0]):
                raise ValueError("InverseCDF: cdf must be finite with cdf(high) > cdf(low).")
            if not bool(jnp.all(jnp.diff(raw) >= 0)):
                raise ValueError("InverseCDF: cdf must be nondecreasing on [low, high].")
        else:
            self.table = eqx.error_if(
                self.table,
                ~jnp.all(jnp.isfinite(self.table)) | jnp.any(jnp.diff(raw) < 0),
                "InverseCDF: cdf must be finite and nondecreasing with cdf(high) > cdf(low).",
            )
        eps = float(jnp.finfo(self.low.dtype).eps)
        self.method = method
        self.rtol = 8 * eps if rtol is None else float(rtol)
        self.atol = None if atol is None else float(atol)
        self.max_steps = int(max_steps)

    def normalized_cdf(self, x: Float[Array, ""]) -> Float[Array, ""]:
        """The CDF renormalised to [low, high] (0 below `low`, 1 above `high`). Shape `()`."""
        clipped = jnp.clip(x, self.low, self.high)
        cdf_low, cdf_high = self.cumulative(self.low), self.cumulative(self.high)
        return jnp.clip((self.cumulative(clipped) - cdf_low) / (cdf_high - cdf_low), 0.0, 1.0)

    def solve(self, u: Float[Array, " 1"]) -> optx.Solution:
        """Solves `normalized_cdf(x) = u[0]` without throwing; check `solution.result`."""
        check_uniforms(u, 1, "InverseCDF")
        target = u[0]
        count = self.grid.shape[0]
        upper_index = jnp.clip(jnp.searchsorted(self.table, target, side="right"), 1, count - 1)
        lower, upper = self.grid[upper_index - 1], self.grid[upper_index]
        table_low, table_high = self.table[upper_index - 1], self.table[upper_index]
        guess = lower + safe_divide(target - table_low, table_high - table_low) * (upper - lower)
        guess = jnp.clip(guess, lower, upper)
        # Residual in x units: (F(x) - u) / (mean density of the bracket). The constant
        # factor leaves root and sign alone, and makes one `atol` fit both stopping tests.
        mean_density = jax.lax.stop_gradient(safe_divide(table_high - table_low, upper - lower))
        inverse_density = safe_divide(jnp.ones_like(mean_density), mean_density)
        if self.atol is None:
            # x is only determined up to the rounding of u and F (about eps * u, so
            # eps * u / density in x) and of x itself (eps * |x|).
            eps = jnp.finfo(target.dtype).eps
            scale = jnp.maximum(jnp.abs(self.low), jnp.abs(self.high))
            atol = jax.lax.stop_gradient(8 * eps * (target * inverse_density + scale))
        else:
            atol = self.atol

        def residual(x, args):
            del args
            # Dividing by _RESIDUAL_SLACK loosens only the |residual| < atol test, not the
            # step test: CDFs such as betainc carry rounding noise of tens of eps.
            return (self.normalized_cdf(x) - target) * inverse_density / _RESIDUAL_SLACK

        options = dict(lower=lower, upper=upper)
        if self.method == "bisection":
            solver = optx.Bisection(rtol=self.rtol, atol=atol, flip=False)
        else:
            solver = _BracketedNewton(rtol=self.rtol, atol=atol)
        return optx.root_find(
            residual, solver, guess, options=options, max_steps=self.max_steps, throw=False
        )

    def sample(self, u: Float[Array, " 1"]) -> Float[Array, ""]:
        """A point in [low, high] (shape `()`) with CDF `u[0]`; raises if the solve fails."""
        solution = self.solve(u)
        return eqx.error_if(
            solution.value,
            solution.result != optx.RESULTS.successful,
            f"InverseCDF: the {self.method} root find of cdf(x) = u failed "
            "(raise max_steps or atol, or use float64).",
        )

    def pdf(self, x: Float[Array, ""]) -> Float[Array, ""]:
        """Density per unit length at `x`, renormalised to [low, high]; 0 outside."""
        inside = (x >= self.low) & (x <= self.high)
        safe_x = jnp.where(inside, x, self.low)
        mass = self.cumulative(self.high) - self.cumulative(self.low)
        return jnp.where(inside, self.density(safe_x) / mass, 0.0)

    def inverse(self, x: Float[Array, ""]) -> Float[Array, " 1"]:
        """The uniform `(1,)` that `sample` maps to `x`: the renormalised CDF at `x`."""
        return self.normalized_cdf(x)[None]
