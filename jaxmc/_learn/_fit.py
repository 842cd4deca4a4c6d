"""`fit`: learn an importance distribution for an integrand, then validate it on fresh samples."""

import functools
import math
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array

from .._compile import ProgramCache, hoist_constants
from .._distributions._base import AbstractDistribution
from .._estimators._estimate import Estimate, from_contributions
from .._points._common import check_key
from ._closed_form import closed_form_update
from ._families import Defensive
from ._losses import importance_weights, resolve_loss

MODES = ("deterministic", "stochastic", "closed_form")
"""The values of `fit`'s `mode`."""


class FitResult(eqx.Module):
    """What `fit` learned and how well it does on fresh samples.

    Attributes:
        distribution: the fitted `Defensive` mixture (family plus prior); sample from it.
        loss_history: deterministic and closed-form modes: the loss at the end of each round on
            that round's survey, `(rounds,)`; stochastic mode: the loss of every step,
            `(num_steps,)` (a noisy on-policy estimate).
        initial_loss: deterministic mode: the loss at the start of each round, `(rounds,)`
            (the round's survey, before minimising); otherwise the first entry of the history.
        steps: BFGS/LBFGS steps of the chosen start per round `(rounds,)` (deterministic), or
            optimiser steps taken (stochastic), or closed-form updates (closed form).
        success: deterministic mode: every round's chosen start met the solver's stopping rule
            (`optimistix.RESULTS.successful`; that is *not* a guarantee of a good fit: read the
            validation fields). Stochastic mode: no step was skipped for non-finite gradients.
        skipped_steps: stochastic mode: steps whose gradient was not finite and were not applied.
        estimate: the integral estimated from the validation samples of the fitted distribution
            (an honest `Estimate`: these samples took no part in training).
        relative_variance: variance of one weight f/q over I^2, on the validation samples;
            `inf` when no validation sample had f != 0 (too few samples to judge).
        baseline_relative_variance: the same for the prior (plain Monte Carlo when uniform), on
            as many fresh prior samples.
        variance_reduction: baseline_relative_variance / relative_variance (0 when the latter
            is inf, inf when it is 0).
        efficiency: unweighting efficiency mean(w) / max(w) of the validation weights w = |f|/q
            (1 for a perfect sampler).
        num_evaluations: integrand evaluations spent on training (surveys or steps).
        num_validation_evaluations: evaluations spent on validation (fitted plus baseline).
        num_invalid_evaluations: integrand values (training and validation) that were NaN or
            infinite. An eager `fit` raises when it is not 0; under `jit`/`vmap` it cannot, so
            these values enter the fit and its statistics as 0, `success` is False, and the
            count says why.
    """

    distribution: Defensive
    loss_history: Array
    initial_loss: Array
    steps: Array
    success: Array
    skipped_steps: Array
    estimate: Estimate
    relative_variance: Array
    baseline_relative_variance: Array
    variance_reduction: Array
    efficiency: Array
    num_evaluations: Array
    num_validation_evaluations: Array
    num_invalid_evaluations: Array


def _evaluate(integrand: Callable, x: Array) -> tuple[Array, Array]:
    values = jax.vmap(integrand)(x)
    values = jnp.asarray(values)
    if values.shape != x.shape[:1]:
        raise ValueError(
            f"fit: the integrand must return one real scalar per sample, got {values.shape[1:]}."
        )
    if not jnp.issubdtype(values.dtype, jnp.floating):
        values = values.astype(x.dtype if jnp.issubdtype(x.dtype, jnp.floating) else float)
    # Not `eqx.error_if`: a host callback keeps JAX from writing the program to its persistent
    # compilation cache. Non-finite values are counted (and zeroed so that the fit carries on
    # with finite numbers); `fit` raises on a non-zero count when it returns concretely.
    finite = jnp.isfinite(values)
    return jnp.where(finite, values, 0), jnp.sum(~finite, dtype=jnp.int32)


def _rbg_keys(key, count: int) -> Array:
    """`count` independent `rbg` keys from a key that passed `check_key` (typed or legacy).

    XLA's RngBitGenerator compiles in about a tenth of threefry's time on CPU (0.11 s vs
    0.63 s for 8192 x 4 uniforms), and compile time is most of a small fit's wall time. All
    the keys of a fit come from this one threefry split: splitting an rbg key runs threefry
    too, and every split is a loop that XLA:CPU compiles as a kernel of its own (0.05-0.1 s
    each at LLVM's default level), so the fit splits once instead of at every stage.
    """
    if not jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.wrap_key_data(key)
    # Two split keys per rbg key: 4 words from threefry's 2 + 2 (an rbg key has 4 of its own).
    words = jax.random.key_data(jax.random.split(key, 2 * count)).reshape(count, -1)[:, :4]
    return jax.random.wrap_key_data(words, impl="rbg")


def _iid_uniform(key, n: int, dimension: int, *, dtype):
    return jax.random.uniform(key, (n, dimension), dtype)


def _draw(model: AbstractDistribution, points: Callable, key, n: int, dtype):
    u = points(key, n, model.dimension, dtype=dtype)
    x = jax.vmap(model.sample)(u)
    return x, jax.vmap(model.log_pdf)(x)


def _relative_variance(f_values: Array, log_pdf: Array) -> tuple[Array, Array, Estimate]:
    weight = importance_weights(jnp.abs(f_values), log_pdf)
    estimate = from_contributions(jnp.sign(f_values) * weight)
    mean = jnp.mean(weight)
    seen = mean > 0
    # No sample saw f != 0: the spread is unknown, which is reported as infinite, not NaN.
    relative = jnp.where(seen, jnp.var(weight, ddof=1) / jnp.where(seen, mean, 1) ** 2, jnp.inf)
    efficiency = jnp.where(seen, mean / jnp.where(seen, jnp.max(weight), 1), 0)
    return relative, efficiency, estimate


def _ratio_of_variances(baseline: Array, fitted: Array) -> Array:
    # 0 when the fit's spread is unknown (inf), inf for a zero-variance fit; never NaN.
    safe = jnp.where((fitted > 0) & jnp.isfinite(fitted), fitted, 1)
    ratio = jnp.where(fitted > 0, baseline / safe, jnp.inf)
    return jnp.where(jnp.isfinite(fitted), ratio, 0)


def _dtype_of(tree) -> Any:
    leaves = [leaf for leaf in jax.tree.leaves(tree) if eqx.is_inexact_array(leaf)]
    if not leaves:
        raise ValueError("fit: the family has no floating-point parameters to learn.")
    return leaves[0].dtype


def fit(
    integrand: Callable[[Array], Array],
    family: AbstractDistribution,
    *,
    key: Any,
    num_samples: int = 4096,
    mode: str = "deterministic",
    loss: str | Callable = "chi2",
    defensive: float = 0.1,
    prior: AbstractDistribution | None = None,
    rounds: int = 3,
    starts: int = 1,
    start_noise: float = 0.5,
    solver: Any = None,
    max_steps: int = 100,
    closed_form_steps: int | None = None,
    optimizer: Any = None,
    num_steps: int = 300,
    num_validation: int | None = None,
    points: Callable | None = None,
) -> FitResult:
    """Fits `family` so that |f|/q is as flat as possible, then validates on fresh samples.

    The model sampled from is `Defensive(family, prior, defensive)`: with the default weight
    0.1 on the uniform prior every weight f/q is at most 10 f/p0, so no fit can make the
    variance infinite. Modes:

    - `"deterministic"`: each of `rounds` rounds draws `num_samples` survey samples from the
      current model (common random numbers), evaluates f once, and minimises the loss, now a
      fixed smooth function of the parameters, with `optimistix.minimise` (default BFGS; rtol =
      atol = 1e-6 in float64, 1e-4 in float32; `throw=False`, the result is reported). With
      `starts > 1` the minimisation runs from that many starts at once (`vmap`): the given
      parameters and copies perturbed by `start_noise` standard normals (raw parameters are
      unconstrained, so every start is valid); the best final loss wins. Then the next round
      re-surveys from the fitted model. Use float64 (`jax.enable_x64`) for tight tolerances.
      `closed_form_steps` rebin / EM steps pre-train on each survey before the minimiser.
    - `"stochastic"`: `num_steps` steps, each on `num_samples` fresh samples from the current
      model with stop-gradient weights (on-policy: the gradient of the loss estimate is an
      unbiased estimate of the loss gradient), updated by an optax `optimizer` (default
      `optax.adam(0.02)`), all inside one `lax.scan`.
    - `"closed_form"`: `rounds` rounds of survey then `closed_form_steps` (default 5) closed-form
      updates (`rebin` for a `PiecewiseGrid`, `refine_map` for a `VegasMap`, `em_step` for
      mixtures): the VEGAS / EM baseline.

    Everything is traceable; `fit` under `jax.jit` (integrand and family structure fixed)
    compiles once. The integrand is integrated over the family's measure (Lebesgue on the unit
    cube, solid angle on the sphere); its values must be real scalars, NaN or infinity raises
    (under `jit`: see `FitResult.num_invalid_evaluations`).

    Args:
        integrand: `f(x)` for one sample `x` of the family's shape; returns a scalar.
        family: the initial distribution (`jaxmc.learn` family, or any distribution whose
            floating array fields are unconstrained parameters and which has `log_pdf`).
        key: a JAX key; surveys, starts, steps and validation use independent subkeys.
        num_samples: survey size per round (deterministic, closed form) or batch per step.
        mode: `"deterministic"`, `"stochastic"` or `"closed_form"`.
        loss: a name in `jaxmc.learn.LOSSES` or a function `(model, f_values, x, sampling_pdf)`.
        defensive: the prior's weight in the defensive mixture, in [0, 1].
        prior: defensive prior (default: uniform on the family's domain).
        rounds: survey-and-refit rounds (deterministic, closed form).
        starts: multi-start count (deterministic).
        start_noise: standard deviation of the perturbation of the extra starts' raw parameters.
        solver: an `optimistix` minimiser (default `optimistix.BFGS`).
        max_steps: solver steps per round.
        closed_form_steps: closed-form updates per round (pre-training in deterministic mode).
        optimizer: an optax `GradientTransformation` (stochastic mode).
        num_steps: optimiser steps (stochastic mode).
        num_validation: fresh samples for validation (default `num_samples`), drawn iid from the
            fitted model and as many again from the prior for the baseline.
        points: point-set function `(key, n, dimension, dtype=)` for surveys and steps (default:
            iid uniforms from `jax.random.uniform`); validation is always iid.

    Returns:
        A `FitResult`.
    """
    if mode not in MODES:
        raise ValueError(f"fit: mode must be one of {MODES}, got {mode!r}.")
    if not isinstance(family, AbstractDistribution):
        raise ValueError(f"fit: family must be a distribution, got {family!r}.")
    for name, value in (("num_samples", num_samples), ("rounds", rounds), ("starts", starts)):
        if int(value) != value or value < 1:
            raise ValueError(f"fit: {name} must be a positive integer, got {value}.")
    if num_samples < 2:
        raise ValueError("fit: num_samples must be at least 2.")
    key = check_key(key)
    loss_fn = resolve_loss(loss)
    # `jax.random.uniform` on an rbg key, not `points.independent`: with XLA's classic CPU
    # emitters (jaxmc/_xla.py) the fused integer hash of `independent` feeding a Defensive
    # sampler took minutes to compile.
    points = _iid_uniform if points is None else points
    if closed_form_steps is None:
        closed_form_steps = 5 if mode == "closed_form" else 0
    if mode == "closed_form" and closed_form_steps < 1:
        raise ValueError("fit: closed_form mode needs closed_form_steps >= 1.")
    num_validation = num_samples if num_validation is None else int(num_validation)
    if num_validation < 2:
        raise ValueError("fit: num_validation must be at least 2.")
    dtype = _dtype_of(family)
    prior_model = Defensive(family, prior, defensive).prior
    params0, static = eqx.partition(family, eqx.is_inexact_array)
    # The integrand traced once, its captured arrays and float literals lifted out: a loop that
    # fits a new closure per parameter value reuses one compiled fit (the constants are dynamic
    # arguments; the function standing for a structure is the first one seen with it).
    example = jax.ShapeDtypeStruct((Defensive(family, prior, defensive).dimension,), dtype)
    sample_shape = jax.eval_shape(family.sample, example)
    hoisted = hoist_constants(integrand, sample_shape)
    concrete = not any(
        isinstance(leaf, jax.core.Tracer)
        for leaf in jax.tree.leaves((params0, key, hoisted.constants))
    )
    # An eager fit is never differentiated: `custom_jvp` rules may be left out of the key.
    structure = hoisted.forward_key if concrete else hoisted.key
    evaluate = _INTEGRANDS.get(structure, lambda: hoisted.evaluate)
    settings = dict(
        integrand=evaluate,
        constants=hoisted.constants,
        loss_fn=loss_fn,
        points=points,
        num_samples=num_samples,
        mode=mode,
        rounds=rounds,
        starts=starts,
        start_noise=start_noise,
        solver=solver,
        max_steps=max_steps,
        closed_form_steps=closed_form_steps,
        optimizer=optimizer,
        num_steps=num_steps,
        num_validation=num_validation,
        dtype=dtype,
        prior_model=prior_model,
        defensive=defensive,
        static=static,
    )
    # One compiled program for the whole fit (rounds, starts, validation), cached on the
    # integrand and the settings; under an outer `jit` it is inlined.
    result = _fit_jit(params0, key, **settings)
    invalid = result.num_invalid_evaluations
    if not isinstance(invalid, jax.core.Tracer) and int(invalid) > 0:
        raise ValueError(
            f"jaxmc.learn.fit: the integrand returned NaN or infinity at {int(invalid)} of "
            f"{int(result.num_evaluations + result.num_validation_evaluations)} samples; "
            "make it finite on the whole domain (e.g. jnp.where around a singularity)."
        )
    return result


def _fit(
    params0,
    key,
    *,
    integrand,
    constants,
    loss_fn,
    points,
    num_samples,
    mode,
    rounds,
    starts,
    start_noise,
    solver,
    max_steps,
    closed_form_steps,
    optimizer,
    num_steps,
    num_validation,
    dtype,
    prior_model,
    defensive,
    static,
) -> FitResult:
    def build(params) -> Defensive:
        return Defensive(eqx.combine(params, static), prior_model, defensive)

    integrand = functools.partial(integrand, constants)

    # Training keys: per round (survey, starts) in deterministic mode, per round or step else.
    train_shape = {"deterministic": (rounds, 2), "closed_form": (rounds,)}.get(mode, (num_steps,))
    keys = _rbg_keys(key, math.prod(train_shape) + 1)
    train_keys, validation_key = keys[:-1].reshape(train_shape), keys[-1]
    common = (build, params0, integrand, loss_fn, points, train_keys, num_samples, dtype)
    if mode == "deterministic":
        trained = _deterministic(
            *common,
            rounds=rounds,
            starts=starts,
            start_noise=start_noise,
            solver=solver,
            max_steps=max_steps,
            closed_form_steps=closed_form_steps,
            static=static,
        )
    elif mode == "stochastic":
        trained = _stochastic(*common, optimizer=optimizer, num_steps=num_steps)
    else:
        trained = _closed_form(*common, rounds=rounds, steps=closed_form_steps, static=static)
    params, history, initial, steps_taken, success, skipped, evaluations, invalid = trained
    model = build(params)

    # One block of uniforms for the fitted and the baseline samples, and one evaluation of the
    # integrand for both: one copy of the generator and of the integrand in the program.
    u = _iid_uniform(validation_key, 2 * num_validation, model.dimension, dtype=dtype)
    x = jax.vmap(model.sample)(u[:num_validation])
    log_q = jax.vmap(model.log_pdf)(x)
    x0 = jax.vmap(prior_model.sample)(u[num_validation:, : prior_model.dimension])
    log_p0 = jax.vmap(prior_model.log_pdf)(x0)
    f_both, invalid_validation = _evaluate(integrand, jnp.concatenate([x, x0]))
    invalid = invalid + invalid_validation
    # Both sets of statistics in one batched pass: each reduction over the samples appears once
    # in the program (XLA:CPU compiles every large float reduction into its own kernels).
    relatives, efficiencies, estimates = jax.vmap(_relative_variance)(
        f_both.reshape(2, num_validation), jnp.stack([log_q, log_p0])
    )
    relative, baseline, efficiency = relatives[0], relatives[1], efficiencies[0]
    estimate = jax.tree.map(lambda leaf: leaf[0], estimates)
    return FitResult(
        distribution=model,
        loss_history=history,
        initial_loss=initial,
        steps=steps_taken,
        success=success & (invalid == 0),
        skipped_steps=skipped,
        estimate=estimate,
        relative_variance=relative,
        baseline_relative_variance=baseline,
        variance_reduction=_ratio_of_variances(baseline, relative),
        efficiency=efficiency,
        num_evaluations=jnp.asarray(evaluations, dtype),
        num_validation_evaluations=jnp.asarray(2 * num_validation, dtype),
        num_invalid_evaluations=invalid,
    )


_fit_jit = eqx.filter_jit(_fit)
# Integrand functions by structure (`jaxmc._compile.ProgramCache`), so that `_fit_jit`'s cache,
# keyed on the function object, sees one function per structure.
_INTEGRANDS = ProgramCache()


def _survey(build, params, integrand, points, key, n, dtype):
    """Samples, integrand values (non-finite ones zeroed), sampling pdf and the non-finite count."""
    model = build(params)
    x, log_p = _draw(model, points, key, n, dtype)
    values, invalid = _evaluate(integrand, x)
    return x, values, jnp.exp(log_p), invalid


def _default_solver(dtype):
    tolerance = 1e-6 if jnp.dtype(dtype) == jnp.float64 else 1e-4
    return optx.BFGS(rtol=tolerance, atol=tolerance)


def _pretrain(params, static, x, f_values, p, steps):
    if steps == 0:
        return params

    def update(_, params):
        family = closed_form_update(eqx.combine(params, static), x, f_values, p)
        return eqx.filter(family, eqx.is_inexact_array)

    # A loop, not unrolled: compile time stays that of one update.
    return jax.lax.fori_loop(0, steps, update, params)


def _deterministic(
    build,
    params0,
    integrand,
    loss_fn,
    points,
    key,
    n,
    dtype,
    *,
    rounds,
    starts,
    start_noise,
    solver,
    max_steps,
    closed_form_steps,
    static,
):
    solver = _default_solver(dtype) if solver is None else solver

    def objective(params, args):
        x, f_values, p = args
        value = loss_fn(build(params), f_values, x, p)
        # BFGS's line search must see a non-finite loss as "worse", never as NaN.
        return jnp.where(jnp.isfinite(value), value, jnp.inf)

    def one_start(params, args):
        # The solver works on one flat vector, not on the family's pytree of arrays: BFGS's
        # inverse Hessian is then one dense matrix instead of a block operator with a block per
        # pair of leaves, and its updates compile to a few ops rather than a few per block.
        flat, unravel = jax.flatten_util.ravel_pytree(params)
        solution = optx.minimise(
            lambda vector, args: objective(unravel(vector), args),
            solver,
            flat,
            args=args,
            max_steps=max_steps,
            throw=False,
        )
        return (
            unravel(solution.value),
            solution.stats["num_steps"],
            solution.result == optx.RESULTS.successful,
        )

    def round_(params, round_keys):
        survey_key, start_key = round_keys[0], round_keys[1]
        x, f_values, p, invalid = _survey(build, params, integrand, points, survey_key, n, dtype)
        params = _pretrain(params, static, x, f_values, p, closed_form_steps)
        args = (x, f_values, p)
        if starts == 1:
            # One start: no perturbation and no `vmap` of the solver's loop (a batched loop
            # runs both branches of each of its conditionals and compiles a larger program).
            value, steps, ok = one_start(params, args)
            values, steps, ok = jax.tree.map(lambda leaf: leaf[None], (value, steps, ok))
        else:
            # Start 0 is the round's point; the others add start_noise standard normals to
            # every raw parameter (one draw for the flat parameter vector: no key splits).
            flat, unravel = jax.flatten_util.ravel_pytree(params)
            scale = jnp.where(jnp.arange(starts) == 0, 0.0, start_noise).astype(flat.dtype)
            noise = jax.random.normal(start_key, (starts, flat.size), flat.dtype)
            stacked = jax.vmap(unravel)(flat[None] + scale[:, None] * noise)
            values, steps, ok = jax.vmap(one_start, in_axes=(0, None))(stacked, args)
        # The loss at the round's starting point and at every start's solution in one batched
        # evaluation: one copy of the loss in the compiled program, not two.
        candidates = jax.tree.map(
            lambda old, new: jnp.concatenate([old[None], new]), params, values
        )
        all_losses = jax.vmap(objective, in_axes=(0, None))(candidates, args)
        initial, losses = all_losses[0], all_losses[1:]
        best = jnp.argmin(losses)
        # Keep the round's starting point if no start improved on it (e.g. all diverged).
        improved = losses[best] <= initial
        chosen = jax.tree.map(
            lambda stack, old: jnp.where(improved, stack[best], old), values, params
        )
        final = jnp.where(improved, losses[best], initial)
        return chosen, (final, initial, steps[best], ok[best] & improved, invalid)

    params, (history, initial, steps, ok, invalid) = jax.lax.scan(round_, params0, key)
    no_steps = jnp.zeros((), jnp.int32)
    return (
        params,
        history,
        initial,
        steps,
        jnp.all(ok),
        no_steps,
        rounds * n,
        jnp.sum(invalid, dtype=jnp.int32),
    )


def _closed_form(
    build, params0, integrand, loss_fn, points, key, n, dtype, *, rounds, steps, static
):
    def round_(params, round_key):
        x, f_values, p, invalid = _survey(build, params, integrand, points, round_key, n, dtype)
        updated = _pretrain(params, static, x, f_values, p, steps)
        # Before and after in one batched evaluation: one copy of the loss.
        both = jax.tree.map(lambda old, new: jnp.stack([old, new]), params, updated)
        initial, final = jax.vmap(lambda q: loss_fn(build(q), f_values, x, p))(both)
        return updated, (final, initial, invalid)

    params, (history, initial, invalid) = jax.lax.scan(round_, params0, key)
    steps_taken = jnp.full((rounds,), steps, jnp.int32)
    ok = jnp.all(jnp.isfinite(history))
    no_steps = jnp.zeros((), jnp.int32)
    return (
        params,
        history,
        initial,
        steps_taken,
        ok,
        no_steps,
        rounds * n,
        jnp.sum(invalid, dtype=jnp.int32),
    )


def _stochastic(build, params0, integrand, loss_fn, points, key, n, dtype, *, optimizer, num_steps):
    try:
        import optax
    except ImportError as error:  # pragma: no cover - optax is a dependency
        raise ImportError("fit(mode='stochastic') needs optax (pip install optax).") from error
    optimizer = optax.adam(0.02) if optimizer is None else optimizer
    with jax.numpy_dtype_promotion("standard"):
        state0 = optimizer.init(params0)

    def step(carry, step_key):
        params, state, skipped = carry
        frozen = jax.lax.stop_gradient(params)
        x, f_values, p, invalid = _survey(build, frozen, integrand, points, step_key, n, dtype)

        def objective(params):
            return loss_fn(build(params), f_values, jax.lax.stop_gradient(x), p)

        value, grads = jax.value_and_grad(objective)(params)
        finite = jnp.isfinite(value) & jnp.all(
            jnp.stack([jnp.all(jnp.isfinite(g)) for g in jax.tree.leaves(grads)])
        )
        # optax mixes its int32 step count with floats; keep it working under a user's strict
        # dtype-promotion setting.
        with jax.numpy_dtype_promotion("standard"):
            updates, new_state = optimizer.update(grads, state, params)
            new_params = optax.apply_updates(params, updates)
        params = jax.tree.map(lambda new, old: jnp.where(finite, new, old), new_params, params)
        state = jax.tree.map(lambda new, old: jnp.where(finite, new, old), new_state, state)
        return (params, state, skipped + (~finite).astype(jnp.int32)), (value, invalid)

    (params, _, skipped), (history, invalid) = jax.lax.scan(
        step, (params0, state0, jnp.zeros((), jnp.int32)), key
    )
    return (
        params,
        history,
        history[:1],
        jnp.asarray(num_steps, jnp.int32),
        skipped == 0,
        skipped,
        num_steps * n,
        jnp.sum(invalid, dtype=jnp.int32),
    )
