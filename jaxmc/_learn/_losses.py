"""Losses for fitting an importance density q to |f|, estimated from samples of a survey pdf p.

Every loss has the signature `loss(model, f_values, x, sampling_pdf) -> scalar`: `model` is the
distribution being fitted (its `log_pdf` is evaluated at the samples), `x` are samples drawn
from the survey density `p` (shape `(n, ...)`), `f_values` are `f(x)` (shape `(n,)`) and
`sampling_pdf` is `p(x)` (shape `(n,)`, same measure as `model`). With a fixed survey (common
random numbers) the loss is a deterministic function of the model's parameters; with `p = q`
(on-policy, stop-gradient) its gradient is an unbiased estimate of the exact gradient.

All work in log space: `f^2 / (q p)` is `exp(2 log|f| - log q - log p)`, so a density far
below float32's range does not make the ratio overflow before it is needed, and samples with
`f = 0` contribute exactly 0 with finite gradients (the double-`where` guard).
"""

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._distributions._base import safe_log


def importance_weights(f_abs: Array, log_p: Array) -> Array:
    """|f| / p from log p, exactly 0 where f = 0 (finite gradients); shape of `f_abs`."""
    nonzero = f_abs > 0
    log_w = jnp.where(nonzero, safe_log(f_abs) - jnp.where(nonzero, log_p, 0), 0)
    return jnp.where(nonzero, jnp.exp(log_w), 0)


def _prepare(model, f_values, x, sampling_pdf):
    f_values = jnp.abs(jnp.asarray(f_values))
    sampling_pdf = jnp.asarray(sampling_pdf)
    n = f_values.shape[0] if f_values.ndim else 0
    if f_values.ndim != 1 or sampling_pdf.shape != f_values.shape or jnp.shape(x)[0] != n:
        raise ValueError(
            "losses take f_values (n,), x (n, ...) and sampling_pdf (n,); got shapes "
            f"{jnp.shape(f_values)}, {jnp.shape(x)}, {jnp.shape(sampling_pdf)}."
        )
    log_q = jax.vmap(model.log_pdf)(x)
    nonzero = f_values > 0
    log_f = safe_log(f_values)
    log_p = safe_log(sampling_pdf)
    # Importance weights of the survey, f / p (0 where f = 0); their mean estimates I.
    return nonzero, log_f, log_p, log_q, importance_weights(f_values, log_p)


def _ratio(nonzero, log_numerator):
    """exp(log_numerator) where f != 0, else exactly 0 (gradients finite either way)."""
    safe = jnp.where(nonzero, log_numerator, 0)
    return jnp.where(nonzero, jnp.exp(safe), 0)


def second_moment(model, f_values, x, sampling_pdf) -> Float[Array, ""]:
    """Estimate of E_q[(f/q)^2] = integral of f^2 / q: (1/n) sum f^2 / (q p).

    Minimising it minimises the variance of the estimator f(X)/q(X) (the variance is this
    minus I^2, and I does not depend on q). It carries the integrand's scale squared.
    """
    nonzero, log_f, log_p, log_q, _ = _prepare(model, f_values, x, sampling_pdf)
    return jnp.mean(_ratio(nonzero, 2 * log_f - log_q - log_p))


def variance(model, f_values, x, sampling_pdf) -> Float[Array, ""]:
    """Estimate of Var_q[f/q] = integral f^2/q - I^2, with I = mean(f/p) from the same samples."""
    nonzero, log_f, log_p, log_q, weight = _prepare(model, f_values, x, sampling_pdf)
    integral = jax.lax.stop_gradient(jnp.mean(weight))
    return jnp.mean(_ratio(nonzero, 2 * log_f - log_q - log_p)) - integral**2


def pearson_chi2(model, f_values, x, sampling_pdf) -> Float[Array, ""]:
    """Pearson chi^2 divergence from pi = |f|/I to q: integral f^2 / (I^2 q) - 1.

    It equals the relative variance Var_q[f/q] / I^2 (the squared relative error of one
    sample), so it is the variance criterion made scale-free: optimiser tolerances mean the
    same for any integrand. The default loss of `fit`.
    """
    nonzero, log_f, log_p, log_q, weight = _prepare(model, f_values, x, sampling_pdf)
    log_integral = jax.lax.stop_gradient(jnp.log(jnp.mean(weight)))
    return jnp.mean(_ratio(nonzero, 2 * log_f - log_q - log_p - 2 * log_integral)) - 1


def forward_kl(model, f_values, x, sampling_pdf) -> Float[Array, ""]:
    """KL(pi || q) for pi = |f|/I: the weighted log-likelihood, self-normalised.

    sum w (log f - log I - log q) / sum w with w = f/p. Mass-covering (it punishes q = 0 where
    f > 0); its minimiser over a family matches moments (EM does it in closed form).
    """
    nonzero, log_f, log_p, log_q, weight = _prepare(model, f_values, x, sampling_pdf)
    total = jnp.sum(weight)
    log_integral = jax.lax.stop_gradient(jnp.log(jnp.mean(weight)))
    log_ratio = jnp.where(nonzero, log_f - log_integral - jnp.where(nonzero, log_q, 0), 0)
    return jnp.sum(weight * log_ratio) / total


def reverse_kl(model, f_values, x, sampling_pdf) -> Float[Array, ""]:
    """KL(q || pi) for pi = |f|/I: (1/n) sum (q/p) (log q - log f) + log I.

    Mode-seeking: it may ignore a peak of f. It is infinite if q has mass where f = 0, and a
    defensive mixture always has, so use it for integrands that are positive on the domain;
    a sample with f = 0 where q > 0 makes the value `+inf` (not NaN).
    """
    nonzero, log_f, log_p, log_q, weight = _prepare(model, f_values, x, sampling_pdf)
    log_integral = jax.lax.stop_gradient(jnp.log(jnp.mean(weight)))
    q_over_p = jnp.exp(log_q - jnp.where(jnp.isfinite(log_p), log_p, 0))
    safe_log_q = jnp.where(jnp.isfinite(log_q), log_q, 0)
    term = jnp.where(nonzero, q_over_p * (safe_log_q - jnp.where(nonzero, log_f, 0)), 0)
    has_mass = jnp.isfinite(log_q)
    bad = jnp.any(~nonzero & has_mass)
    value = jnp.mean(term) + log_integral
    return jnp.where(bad, jnp.inf, value)


LOSSES: dict[str, Callable] = {
    "second_moment": second_moment,
    "variance": variance,
    "chi2": pearson_chi2,
    "pearson_chi2": pearson_chi2,
    "forward_kl": forward_kl,
    "kl": forward_kl,
    "reverse_kl": reverse_kl,
}
"""The losses `fit` accepts by name (`"chi2"` and `"kl"` are aliases), each with the
signature `(model, f_values, x, sampling_pdf)`."""


def resolve_loss(loss) -> Callable:
    """A loss function from its name (`LOSSES`) or a callable with the loss signature."""
    if callable(loss):
        return loss
    if loss not in LOSSES:
        raise ValueError(f"Unknown loss {loss!r}; choose one of {sorted(LOSSES)} or a callable.")
    return LOSSES[loss]
