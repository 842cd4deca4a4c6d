"""Parametric importance families for `jaxmc.learn`: unconstrained fields, exact sample and pdf.

Every family is an `AbstractDistribution` whose array fields are *unconstrained* raw
parameters (logits, logit locations, squashed scales), so any value an optimiser proposes is a
valid distribution and `jax.grad` / `optimistix.minimise` act on the module itself. Densities
are computed in log space (`log_pdf`) so that neither a float32 normaliser nor a product over
many dimensions underflows; `pdf` is `exp(log_pdf)`.
"""

import abc
import math
from typing import ClassVar, final

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.scipy.special import ndtri
from jaxtyping import Array, Float

from .. import warp
from .._distributions._base import (
    AbstractDistribution,
    ArrayOrSequence,
    as_float_array,
    check_uniforms,
    is_concrete,
)
from .._distributions._shapes import UniformBox, UniformSphere
from .._distributions._weights import sample_reuse_from_weights

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_INV_SQRT_2 = 1.0 / math.sqrt(2.0)


def _one_below(dtype) -> Array:
    return jnp.asarray(1.0, dtype) - jnp.finfo(dtype).epsneg


def _inside_unit_cube(x: Array) -> Array:
    return jnp.all((x >= 0) & (x < 1))


def _log_where(condition: Array, value: Array) -> Array:
    return jnp.where(condition, value, jnp.full_like(value, -jnp.inf))


def _logit(p: Array) -> Array:
    return jnp.log(p) - jnp.log1p(-p)


def _bounded(raw: Array, low: float, high: float) -> Array:
    """Maps an unconstrained value into (low, high) with a sigmoid."""
    return low + (high - low) * jax.nn.sigmoid(raw)


def _unbounded(value: Array, low: float, high: float) -> Array:
    """Inverse of `_bounded`, clipped so that the boundary maps to a finite raw value."""
    fraction = (value - low) / (high - low)
    tiny = jnp.finfo(jnp.asarray(value).dtype).eps
    return _logit(jnp.clip(fraction, tiny, 1 - tiny))


def _check_scales(min_scale: float, max_scale: float, name: str) -> None:
    if not (0 < min_scale < max_scale):
        raise ValueError(f"{name}: need 0 < min_scale < max_scale, got {min_scale}, {max_scale}.")


class _LogDensity(AbstractDistribution):
    """A distribution defined by its log density; `pdf` is `exp(log_pdf)`."""

    @abc.abstractmethod
    def log_pdf(self, x: Array) -> Float[Array, ""]:
        """log q(x) with respect to `measure`; `-inf` outside the support."""

    def pdf(self, x: Array) -> Float[Array, ""]:
        """q(x) with respect to `measure`, `exp(log_pdf(x))`; 0 outside the support."""
        return jnp.exp(self.log_pdf(x))


class _Mixture(_LogDensity):
    """Mixture over components with weights `softmax(logits)`, combined by `logsumexp`."""

    logits: eqx.AbstractVar[Float[Array, " K"]]

    @abc.abstractmethod
    def component_log_pdf(self, x: Array) -> Float[Array, " K"]:
        """log of each component's normalised density at `x`, shape `(K,)`."""

    def _in_support(self, x: Array) -> Array:
        return jnp.asarray(True)

    @property
    def weights(self) -> Float[Array, " K"]:
        """Component probabilities."""
        return jax.nn.softmax(self.logits)

    def log_pdf(self, x: Array) -> Float[Array, ""]:
        """log q(x) with respect to `measure`; `-inf` outside the support."""
        value = jax.nn.logsumexp(jax.nn.log_softmax(self.logits) + self.component_log_pdf(x))
        return _log_where(self._in_support(x), value)


class _CubeMixture(_Mixture):
    """Diagonal mixture on the unit cube: logits `(K,)`, raw locations and scales `(K, d)`."""

    logits: Float[Array, " K"]
    raw_loc: Float[Array, "K d"]
    raw_scale: Float[Array, "K d"]
    min_scale: float = eqx.field(static=True)
    max_scale: float = eqx.field(static=True)
    measure: ClassVar[str] = "lebesgue"

    def _set_fields(self, logits, raw_loc, raw_scale, min_scale: float, max_scale: float):
        name = type(self).__name__
        _check_scales(min_scale, max_scale, name)
        logits = as_float_array(logits, f"{name} logits")
        raw_loc = as_float_array(raw_loc, f"{name} raw_loc", logits.dtype)
        raw_scale = as_float_array(raw_scale, f"{name} raw_scale", logits.dtype)
        if logits.ndim != 1 or raw_loc.ndim != 2 or raw_loc.shape[0] != logits.shape[0]:
            raise ValueError(
                f"{name}: need logits (K,) and raw_loc (K, d), got {logits.shape}, {raw_loc.shape}."
            )
        if raw_scale.shape != raw_loc.shape:
            raise ValueError(
                f"{name}: raw_scale must have shape {raw_loc.shape}, got {raw_scale.shape}."
            )
        self.logits, self.raw_loc, self.raw_scale = logits, raw_loc, raw_scale
        self.min_scale, self.max_scale = float(min_scale), float(max_scale)

    @property
    def dimension(self) -> int:
        """Uniforms per sample: d (static)."""
        return self.raw_loc.shape[1]

    @property
    def scale(self) -> Float[Array, "K d"]:
        """Component scales in (min_scale, max_scale)."""
        return _bounded(self.raw_scale, self.min_scale, self.max_scale)

    def _pick(self, u: Array) -> tuple[Array, Array]:
        """The component `u[0]` selects, and `u` with `u[0]` remapped to [0, 1) for reuse."""
        check_uniforms(u, self.dimension, type(self).__name__)
        index, reused = sample_reuse_from_weights(self.weights, u[0])
        return index, u.at[0].set(reused)


# --------------------------------------------------------------------------------------------
# Separable piecewise-constant grid (VEGAS-like).


@final
class PiecewiseGrid(_LogDensity):
    """Separable piecewise-constant density on [0, 1)^d: a histogram of equal bins per axis.

    `q(x) = prod_j bins * m_j[floor(bins * x_j)]` with bin masses `m_j = softmax(logits[j])`
    (Lebesgue measure). The bins are fixed and equal; their masses are learned (by gradient,
    or in closed form with `jaxmc.learn.rebin`, VEGAS's update for fixed edges). `sample` is
    the exact inverse CDF of each axis, `u[j]` drives axis `j`, so the warp is monotone and
    continuous and keeps a QMC point set's structure; `cdf` is its inverse.

    Args:
        logits: unconstrained bin logits, shape `(d, bins)`.
    """

    logits: Float[Array, "d bins"]
    measure: ClassVar[str] = "lebesgue"

    def __init__(self, logits: ArrayOrSequence):
        logits = as_float_array(logits, "PiecewiseGrid")
        if logits.ndim != 2 or logits.shape[0] < 1 or logits.shape[1] < 1:
            raise ValueError(
                f"PiecewiseGrid: logits must have shape (d, bins), got {logits.shape}."
            )
        self.logits = logits

    @classmethod
    def uniform(cls, dimension: int, bins: int = 50, dtype=None) -> "PiecewiseGrid":
        """The uniform density on [0, 1)^`dimension` with `bins` bins per axis."""
        return cls(jnp.zeros((dimension, bins), dtype or jnp.zeros(()).dtype))

    @property
    def dimension(self) -> int:
        """Uniforms per sample: d (static)."""
        return self.logits.shape[0]

    @property
    def bins(self) -> int:
        """Bins per axis (static)."""
        return self.logits.shape[1]

    @property
    def masses(self) -> Float[Array, "d bins"]:
        """Probability of each bin, per axis; rows sum to 1."""
        return jax.nn.softmax(self.logits, axis=-1)

    def sample(self, u: Float[Array, " d"]) -> Float[Array, " d"]:
        """A point `(d,)` in [0, 1)^d by inverting each axis's piecewise-linear CDF."""
        check_uniforms(u, self.dimension, "PiecewiseGrid")
        index, within = jax.vmap(sample_reuse_from_weights)(self.masses, u)
        x = (index.astype(u.dtype) + within) / self.bins
        return jnp.minimum(x, _one_below(u.dtype))

    def _bin(self, x: Array) -> Array:
        return jnp.clip(jnp.floor(x * self.bins).astype(jnp.int32), 0, self.bins - 1)

    def log_pdf(self, x: Float[Array, " d"]) -> Float[Array, ""]:
        """log q(x) (Lebesgue); `-inf` outside [0, 1)^d."""
        log_masses = jax.nn.log_softmax(self.logits, axis=-1)
        chosen = jnp.take_along_axis(log_masses, self._bin(x)[:, None], axis=-1)[:, 0]
        value = jnp.sum(chosen) + self.dimension * jnp.log(jnp.asarray(self.bins, x.dtype))
        return _log_where(_inside_unit_cube(x), value)

    def cdf(self, x: Float[Array, " d"]) -> Float[Array, " d"]:
        """The marginal CDF of each axis at `x_j`, shape `(d,)`: the uniforms that give `x`."""
        masses = self.masses
        index = self._bin(x)
        below = jnp.cumsum(masses, axis=-1) - masses
        row = jnp.arange(self.dimension)
        within = jnp.clip(x * self.bins - index.astype(x.dtype), 0, 1)
        return jnp.clip(below[row, index] + within * masses[row, index], 0, 1)

    def inverse(self, x: Float[Array, " d"]) -> Float[Array, " d"]:
        """Same as `cdf`: the uniforms `(d,)` that `sample` maps to `x`."""
        return self.cdf(x)


# --------------------------------------------------------------------------------------------
# Mixtures on the unit cube.


def _truncated_normal_masses(a: Array, b: Array) -> tuple[Array, Array, Array]:
    """Phi(a), Phi(-b) and the truncated mass Z = Phi(b) - Phi(a), for a <= 0 <= b.

    The location lies inside [0, 1], so a <= 0 <= b and Z = (1/2 - Phi(a)) + (1/2 - Phi(-b)) =
    (erf(-a/sqrt 2) + erf(b/sqrt 2)) / 2: a sum of two terms in [0, 1/2] with no cancellation,
    finite under `log` in float32. The tails Phi(a) = erfc(-a/sqrt 2) / 2 (and Phi(-b)) take
    one `erfc` each at a non-negative argument, where it is accurate. `ndtr` would evaluate
    `erf` and two `erfc`s per call (its three branches), and each expands into a long
    polynomial in the compiled program: compile time, not accuracy, is why they are written out.
    """
    a_scaled = -a * _INV_SQRT_2
    b_scaled = b * _INV_SQRT_2
    mass = 0.5 * (jax.lax.erf(a_scaled) + jax.lax.erf(b_scaled))
    return 0.5 * jax.lax.erfc(a_scaled), 0.5 * jax.lax.erfc(b_scaled), mass


def _truncated_normal_log_normaliser(a: Array, b: Array) -> Array:
    """log Z, Z = Phi(b) - Phi(a) (a <= 0 <= b), without cancellation (see above)."""
    return jnp.log(0.5 * (jax.lax.erf(-a * _INV_SQRT_2) + jax.lax.erf(b * _INV_SQRT_2)))


def _truncated_normal_quantile(
    u: Array, a: Array, b: Array, below: Array, above: Array, mass: Array
) -> Array:
    """Quantile of the standard normal truncated to [a, b] (a < 0 < b), both tails accurate.

    `below`, `above`, `mass` are Phi(a), Phi(-b) and Z (`_truncated_normal_masses`).
    """
    lower = below + u * mass
    upper = above + (1 - u) * mass
    # Invert on the side of the median where the probability is small (no 1 - p cancellation);
    # one `ndtri` of the chosen side, its sign restored after.
    low_side = lower < 0.5
    z = ndtri(jnp.where(low_side, lower, upper))
    return jnp.clip(jnp.where(low_side, z, -z), a, b)


@final
class TruncatedNormalMixture(_CubeMixture):
    """Mixture of diagonal normals truncated to [0, 1)^d (Lebesgue measure).

    Component k has weight `softmax(logits)[k]`, location `sigmoid(raw_loc[k])` (always inside
    the cube) and per-axis scale `min_scale + (max_scale - min_scale) * sigmoid(raw_scale[k])`.
    Each axis is normalised by its truncated mass Z = Phi(b) - Phi(a), computed without
    cancellation; the density is `logsumexp` over components of log weight plus the per-axis
    log densities, so it is finite in float32 for any scale and dimension.

    Sampling: `u[0]` picks the component and, remapped to [0, 1), is reused for axis 0 of the
    chosen component; `u[j]` drives axis j by the exact truncated-normal quantile. `dimension`
    is d.

    Args:
        logits: component logits, shape `(K,)`.
        raw_loc: unconstrained locations, shape `(K, d)`.
        raw_scale: unconstrained scales, shape `(K, d)`.
        min_scale: static lower scale bound (default 1e-3).
        max_scale: static upper scale bound (default 1).
    """

    def __init__(self, logits, raw_loc, raw_scale, min_scale: float = 1e-3, max_scale: float = 1.0):
        self._set_fields(logits, raw_loc, raw_scale, min_scale, max_scale)

    @classmethod
    def from_moments(
        cls, weights, loc, scale, min_scale: float = 1e-3, max_scale: float = 1.0
    ) -> "TruncatedNormalMixture":
        """The mixture with given weights `(K,)`, locations in (0, 1) and scales `(K, d)`."""
        weights = as_float_array(weights, "TruncatedNormalMixture weights")
        loc = as_float_array(loc, "TruncatedNormalMixture loc")
        scale = as_float_array(scale, "TruncatedNormalMixture scale")
        tiny = jnp.finfo(loc.dtype).eps
        return cls(
            jnp.log(weights),
            _logit(jnp.clip(loc, tiny, 1 - tiny)),
            _unbounded(scale, min_scale, max_scale),
            min_scale,
            max_scale,
        )

    @classmethod
    def init(
        cls, key, dimension: int, components: int, scale: float = 0.3, dtype=None, **bounds
    ) -> "TruncatedNormalMixture":
        """Equal weights, locations uniform in [0.2, 0.8]^d, all scales `scale`."""
        dtype = dtype or jnp.zeros(()).dtype
        loc = jax.random.uniform(key, (components, dimension), dtype, 0.2, 0.8)
        return cls.from_moments(
            jnp.full((components,), 1.0 / components, dtype),
            loc,
            jnp.full((components, dimension), scale, dtype),
            **bounds,
        )

    @property
    def loc(self) -> Float[Array, "K d"]:
        """Component locations in (0, 1)^d."""
        return jax.nn.sigmoid(self.raw_loc)

    def _bounds(self):
        loc, scale = self.loc, self.scale
        return loc, scale, -loc / scale, (1 - loc) / scale

    def sample(self, u: Float[Array, " d"]) -> Float[Array, " d"]:
        """A point `(d,)` of [0, 1)^d."""
        index, u = self._pick(u)
        # The per-component tables (K, d) do not depend on `u`: under `vmap` they are computed
        # once, not per sample, and the sample gathers its component's row.
        bounds = self._bounds()
        loc, scale, a, b, below, above, mass = (
            array[index] for array in (*bounds, *_truncated_normal_masses(*bounds[2:]))
        )
        z = _truncated_normal_quantile(u, a, b, below, above, mass)
        return jnp.clip(loc + scale * z, 0, _one_below(u.dtype))

    def component_log_pdf(self, x: Float[Array, " d"]) -> Float[Array, " K"]:
        """log of each component's normalised density at `x`, shape `(K,)`."""
        loc, scale, a, b = self._bounds()
        z = (x[None, :] - loc) / scale
        per_axis = (
            -0.5 * z**2 - jnp.log(scale) - _LOG_SQRT_2PI - _truncated_normal_log_normaliser(a, b)
        )
        return jnp.sum(per_axis, axis=-1)

    def _in_support(self, x: Array) -> Array:
        return _inside_unit_cube(x)


@final
class LogitNormalMixture(_CubeMixture):
    """Mixture of diagonal logit-normals on (0, 1)^d (Lebesgue measure).

    x = sigmoid(y) with y ~ N(mu_k, diag(s_k^2)) in component k (weight `softmax(logits)[k]`,
    `mu_k = raw_loc[k]`, `s_k = min_scale + (max_scale - min_scale) * sigmoid(raw_scale[k])`).
    The density, `N(logit x) / (x (1 - x))` per axis, has no normaliser to underflow and tends
    to 0 at the faces; it suits integrands that live near (not on) the boundary. Sampling
    reuses `u[0]` for the component and axis 0, as `TruncatedNormalMixture` does.

    Args:
        logits: component logits, shape `(K,)`.
        raw_loc: logit-space locations, shape `(K, d)`.
        raw_scale: unconstrained logit-space scales, shape `(K, d)`.
        min_scale: static lower logit-space scale bound (default 0.01).
        max_scale: static upper logit-space scale bound (default 5).
    """

    def __init__(self, logits, raw_loc, raw_scale, min_scale: float = 0.01, max_scale: float = 5.0):
        self._set_fields(logits, raw_loc, raw_scale, min_scale, max_scale)

    @classmethod
    def init(
        cls, key, dimension: int, components: int, scale: float = 1.0, dtype=None, **bounds
    ) -> "LogitNormalMixture":
        """Equal weights, logit locations uniform in [-1, 1]^d, all logit scales `scale`."""
        dtype = dtype or jnp.zeros(()).dtype
        low, high = bounds.get("min_scale", 0.01), bounds.get("max_scale", 5.0)
        return cls(
            jnp.zeros((components,), dtype),
            jax.random.uniform(key, (components, dimension), dtype, -1.0, 1.0),
            _unbounded(jnp.full((components, dimension), scale, dtype), low, high),
            **bounds,
        )

    def sample(self, u: Float[Array, " d"]) -> Float[Array, " d"]:
        """A point `(d,)` of (0, 1)^d."""
        index, u = self._pick(u)
        u = jnp.clip(u, jnp.finfo(u.dtype).tiny, _one_below(u.dtype))
        y = self.raw_loc[index] + self.scale[index] * ndtri(u)
        return jnp.clip(jax.nn.sigmoid(y), 0, _one_below(u.dtype))

    def component_log_pdf(self, x: Float[Array, " d"]) -> Float[Array, " K"]:
        """log of each component's density at `x`, shape `(K,)`."""
        inside = (x > 0) & (x < 1)
        x = jnp.where(inside, x, jnp.full_like(x, 0.5))
        y = _logit(x)
        scale = self.scale
        z = (y[None, :] - self.raw_loc) / scale
        per_axis = (
            -0.5 * z**2 - jnp.log(scale) - _LOG_SQRT_2PI - (jnp.log(x) + jnp.log1p(-x))[None, :]
        )
        return _log_where(jnp.all(inside), jnp.sum(per_axis, axis=-1))


# --------------------------------------------------------------------------------------------
# Directions.


def _log_vmf_normaliser(kappa: Array) -> Array:
    # log(kappa / (2 pi (1 - exp(-2 kappa)))): the density written as C exp(kappa (mu.x - 1)),
    # which neither overflows (large kappa) nor loses precision (small kappa, via expm1).
    return jnp.log(kappa) - jnp.log(2 * jnp.pi) - jnp.log(-jnp.expm1(-2 * kappa))


def sample_vmf_lobe(
    mean: Float[Array, " 3"], kappa: Float[Array, ""], u0: Float[Array, ""], u1: Float[Array, ""]
) -> Float[Array, " 3"]:
    """A unit vector `(3,)` from the vMF lobe of unit `mean` `(3,)` and concentration `kappa`:
    Jakob's stable inversion `w = 1 + log(u0 + (1 - u0) e^(-2 kappa)) / kappa` for the cosine,
    `u1` the azimuth."""
    w = 1 + jnp.log(u0 + (1 - u0) * jnp.exp(-2 * kappa)) / kappa
    w = jnp.clip(w, -1, 1)
    radius = jnp.sqrt(jnp.maximum(1 - w * w, 0))
    phi = 2 * jnp.pi * u1
    local = jnp.stack([radius * jnp.cos(phi), radius * jnp.sin(phi), w])
    return warp.to_world(warp.coordinate_system(mean), local)


@final
class VonMisesFisherMixture(_Mixture):
    """Mixture of von Mises-Fisher lobes on the unit sphere (solid-angle measure).

    Lobe k has weight `softmax(logits)[k]`, mean direction `raw_mean[k] / |raw_mean[k]|` and
    concentration `kappa = exp(log_min + (log_max - log_min) * sigmoid(raw_kappa[k]))` in
    (min_kappa, max_kappa). Its density `kappa / (2 pi (1 - e^(-2 kappa))) e^(kappa (mu.x - 1))`
    is computed in log space, finite in float32 for kappa up to 1e6. Sampling uses Jakob's
    stable inversion `w = 1 + log(u + (1 - u) e^(-2 kappa)) / kappa`; `u[0]` picks the lobe and
    is reused for `w`, `u[1]` is the azimuth. `dimension` is 2.

    Args:
        logits: component logits, shape `(K,)`.
        raw_mean: unnormalised mean directions, shape `(K, 3)`, not zero.
        raw_kappa: unconstrained concentrations, shape `(K,)`.
        min_kappa: static lower concentration bound (default 1e-2).
        max_kappa: static upper concentration bound (default 1e5).
    """

    logits: Float[Array, " K"]
    raw_mean: Float[Array, "K 3"]
    raw_kappa: Float[Array, " K"]
    min_kappa: float = eqx.field(static=True)
    max_kappa: float = eqx.field(static=True)
    dimension: ClassVar[int] = 2
    measure: ClassVar[str] = "solid_angle"

    def __init__(
        self, logits, raw_mean, raw_kappa, min_kappa: float = 1e-2, max_kappa: float = 1e5
    ):
        if not (0 < min_kappa < max_kappa):
            raise ValueError("VonMisesFisherMixture: need 0 < min_kappa < max_kappa.")
        logits = as_float_array(logits, "VonMisesFisherMixture logits")
        raw_mean = as_float_array(raw_mean, "VonMisesFisherMixture raw_mean", logits.dtype)
        raw_kappa = as_float_array(raw_kappa, "VonMisesFisherMixture raw_kappa", logits.dtype)
        k = logits.shape[0] if logits.ndim == 1 else -1
        if logits.ndim != 1 or raw_mean.shape != (k, 3) or raw_kappa.shape != (k,):
            raise ValueError(
                "VonMisesFisherMixture: need logits (K,), raw_mean (K, 3), raw_kappa (K,), got "
                f"{logits.shape}, {raw_mean.shape}, {raw_kappa.shape}."
            )
        if is_concrete(raw_mean) and not bool(jnp.all(jnp.linalg.norm(raw_mean, axis=-1) > 0)):
            raise ValueError("VonMisesFisherMixture: raw_mean rows must not be zero.")
        self.logits, self.raw_mean, self.raw_kappa = logits, raw_mean, raw_kappa
        self.min_kappa, self.max_kappa = float(min_kappa), float(max_kappa)

    @classmethod
    def from_moments(
        cls, weights, mean, kappa, min_kappa: float = 1e-2, max_kappa: float = 1e5
    ) -> "VonMisesFisherMixture":
        """The mixture with weights `(K,)`, mean directions `(K, 3)` and concentrations `(K,)`."""
        weights = as_float_array(weights, "VonMisesFisherMixture weights")
        kappa = as_float_array(kappa, "VonMisesFisherMixture kappa", weights.dtype)
        low, high = math.log(min_kappa), math.log(max_kappa)
        return cls(
            jnp.log(weights),
            as_float_array(mean, "VonMisesFisherMixture mean", weights.dtype),
            _unbounded(jnp.log(kappa), low, high),
            min_kappa,
            max_kappa,
        )

    @classmethod
    def init(
        cls, key, components: int, kappa: float = 2.0, dtype=None, **bounds
    ) -> "VonMisesFisherMixture":
        """Equal weights, mean directions uniform on the sphere, all concentrations `kappa`."""
        dtype = dtype or jnp.zeros(()).dtype
        u = jax.random.uniform(key, (components, 2), dtype)
        mean = jax.vmap(warp.square_to_uniform_sphere)(u)
        return cls.from_moments(
            jnp.full((components,), 1.0 / components, dtype),
            mean,
            jnp.full((components,), kappa, dtype),
            **bounds,
        )

    @property
    def mean(self) -> Float[Array, "K 3"]:
        """Unit mean directions."""
        norm = jnp.linalg.norm(self.raw_mean, axis=-1, keepdims=True)
        return self.raw_mean / jnp.maximum(norm, jnp.finfo(norm.dtype).tiny)

    @property
    def kappa(self) -> Float[Array, " K"]:
        """Concentrations in (min_kappa, max_kappa)."""
        low, high = math.log(self.min_kappa), math.log(self.max_kappa)
        return jnp.exp(_bounded(self.raw_kappa, low, high))

    def sample(self, u: Float[Array, " 2"]) -> Float[Array, " 3"]:
        """A unit vector `(3,)`."""
        check_uniforms(u, 2, "VonMisesFisherMixture")
        index, reused = sample_reuse_from_weights(self.weights, u[0])
        return sample_vmf_lobe(self.mean[index], self.kappa[index], reused, u[1])

    def component_log_pdf(self, x: Float[Array, " 3"]) -> Float[Array, " K"]:
        """log of each lobe's density per unit solid angle at `x`, shape `(K,)`."""
        kappa = self.kappa
        return _log_vmf_normaliser(kappa) + kappa * (self.mean @ x - 1)


# --------------------------------------------------------------------------------------------
# The defensive mixture.


def default_prior(family: AbstractDistribution) -> AbstractDistribution:
    """The uniform distribution on `family`'s domain: the unit cube or the unit sphere."""
    dtype = next(
        (leaf.dtype for leaf in jax.tree.leaves(family) if eqx.is_inexact_array(leaf)),
        jnp.zeros(()).dtype,
    )
    if family.measure == "lebesgue":
        d = family.dimension
        return UniformBox(jnp.zeros((d,), dtype), jnp.ones((d,), dtype))
    if family.measure == "solid_angle":
        return UniformSphere()
    raise ValueError(
        f"No default prior for measure {family.measure!r}; pass prior= (a distribution on the "
        "same domain)."
    )


@final
class Defensive(_LogDensity):
    """The defensive mixture `(1 - weight) q(x) + weight p0(x)` of a family and a prior.

    Hesterberg's defensive importance sampling: whatever the fitted `family` does, the weight
    `f / q_defensive <= f / (weight p0)` stays bounded, so a family that collapsed onto a spike
    (or has no mass where `f` is not zero) cannot make the variance infinite. `weight` is a
    scalar array, never trained by gradient (`fit` partitions the family alone); `fit` may
    lower it between rounds when fresh samples show that less defence gives a lower variance
    (see `fit`'s `adapt_defensive`). `u[0] < weight` selects the prior; `u[0]` is then remapped
    to [0, 1) and reused, so `dimension` is the larger of the two. The density is combined in
    log space (`logaddexp`). A concrete weight of exactly 0 or 1 skips the unused side.

    Args:
        family: the learned distribution.
        prior: a distribution with the same measure and sample shape (default `default_prior`).
        weight: the prior's share in [0, 1]; 0 turns the defence off, 1 is the prior alone. A
            float or a scalar array (traced under `jit`: then both sides are computed).
    """

    family: AbstractDistribution
    prior: AbstractDistribution
    weight: Array

    def __init__(self, family, prior=None, weight: float | Array = 0.1):
        if not isinstance(family, AbstractDistribution):
            raise ValueError(f"Defensive: family must be a distribution, got {family!r}.")
        prior = default_prior(family) if prior is None else prior
        if not isinstance(prior, AbstractDistribution):
            raise ValueError(f"Defensive: prior must be a distribution, got {prior!r}.")
        if prior.measure != family.measure:
            raise ValueError(
                f"Defensive: prior measure {prior.measure!r} != family measure {family.measure!r}."
            )
        dtype = next(
            (leaf.dtype for leaf in jax.tree.leaves(family) if eqx.is_inexact_array(leaf)),
            jnp.zeros(()).dtype,
        )
        if is_concrete(weight):
            value = float(weight)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"Defensive: weight must lie in [0, 1], got {value}.")
        weight = jnp.asarray(weight, dtype)
        if weight.shape != ():
            raise ValueError(f"Defensive: weight must be a scalar, got shape {weight.shape}.")
        self.family, self.prior, self.weight = family, prior, weight

    @property
    def dimension(self) -> int:
        """Uniforms per sample: the larger of the family's and the prior's (static)."""
        return max(self.family.dimension, self.prior.dimension)

    @property
    def measure(self) -> str:
        """The family's measure."""
        return self.family.measure

    def _fixed_weight(self) -> float | None:
        """The weight when it is concrete and exactly 0 or 1 (one side unused), else None."""
        if is_concrete(self.weight):
            value = float(self.weight)
            if value in (0.0, 1.0):
                return value
        return None

    def sample(self, u: Float[Array, " dimension"]) -> Array:
        """One sample: from the prior when `u[0] < weight`, else from the family."""
        check_uniforms(u, self.dimension, "Defensive")
        fixed = self._fixed_weight()
        if fixed == 0.0:
            return self.family.sample(u[: self.family.dimension])
        if fixed == 1.0:
            return self.prior.sample(u[: self.prior.dimension])
        weight = self.weight.astype(u.dtype)
        use_prior = u[0] < weight
        # A traced weight may be 0 or 1: the unselected branch's division is then by zero, so
        # the divisors are guarded (the selected branch never divides by 0).
        remapped = jnp.where(
            use_prior,
            u[0] / jnp.where(weight > 0, weight, 1),
            (u[0] - weight) / jnp.where(weight < 1, 1 - weight, 1),
        )
        remapped = jnp.clip(remapped, 0, _one_below(u.dtype))
        u = u.at[0].set(remapped)
        from_prior = self.prior.sample(u[: self.prior.dimension])
        from_family = self.family.sample(u[: self.family.dimension])
        return jnp.where(use_prior, from_prior, from_family)

    def log_pdf(self, x: Array) -> Float[Array, ""]:
        """log((1 - weight) q(x) + weight p0(x)), with respect to `measure`."""
        fixed = self._fixed_weight()
        if fixed == 0.0:
            return self.family.log_pdf(x)
        if fixed == 1.0:
            return self.prior.log_pdf(x)
        return mixture_log_pdf(self.weight, self.family.log_pdf(x), self.prior.log_pdf(x))


def mixture_log_pdf(weight: Array, log_family: Array, log_prior: Array) -> Array:
    """log((1 - weight) exp(log_family) + weight exp(log_prior)); weight 0 or 1 exact, no NaN."""
    weight = jnp.asarray(weight, jnp.result_type(log_family))
    # log(0) = -inf enters logaddexp as "no mass"; its gradient is guarded by the double where.
    log_keep = jnp.where(weight < 1, jnp.log1p(-jnp.where(weight < 1, weight, 0)), -jnp.inf)
    log_weight = jnp.where(weight > 0, jnp.log(jnp.where(weight > 0, weight, 1)), -jnp.inf)
    return jnp.logaddexp(log_keep + log_family, log_weight + log_prior)
