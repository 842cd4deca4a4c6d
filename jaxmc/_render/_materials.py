"""Materials (BRDFs): Lambertian, modified Phong, GGX microfacet metals and the ideal mirror.

Conventions (PBRT's): directions are unit `(3,)` vectors in the local shading frame with the
normal along +z; `wo` points toward the viewer (previous path vertex), `wi` toward the light
(next vertex), both away from the surface, and `cos_theta(w) = w[2]`. BRDF values `f(wo, wi)`
are per steradian and carry no cosine; `pdf(wo, wi)` is per unit solid angle of `wi`. When `wo`
or `wi` lies on or below the horizon the value and the pdf are 0 (never NaN, and gradients stay
finite: every division goes through the double-`where` idiom).

One shading point in, one result out; batch with `jax.vmap`. The material's parameters are its
array fields and its *kind* is its class, so materials of one kind stack along a leading axis
(`stack_materials`) and a scene's traced program contains only the kinds it holds. Parameters
are cast to the dtype of `wo`, so one material serves float32 and float64 evaluations.
"""

import abc
from collections.abc import Sequence
from typing import ClassVar, final

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Real

from .. import warp
from .._distributions._base import as_float_array, is_concrete, safe_divide
from ..estimators import Estimate, from_contributions

# --- Small helpers -----------------------------------------------------------------------------


def _direction(value: ArrayLike, name: str, dtype=None) -> Array:
    array = jnp.asarray(value)
    if not jnp.issubdtype(array.dtype, jnp.floating):
        array = array.astype(jnp.zeros(()).dtype)
    if dtype is not None:
        array = array.astype(dtype)
    if array.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {array.shape}.")
    return array


def _directions(wo: ArrayLike, wi: ArrayLike) -> tuple[Array, Array]:
    wo = _direction(wo, "wo")
    return wo, _direction(wi, "wi", wo.dtype)


def _uniforms(u: ArrayLike, dimension: int, name: str, dtype) -> Array:
    u = jnp.asarray(u)
    if u.shape != (dimension,):
        raise ValueError(f"{name}.sample expects uniforms of shape ({dimension},), got {u.shape}.")
    return u.astype(dtype)


def _safe_sqrt(value: Array) -> Array:
    positive = value > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, value, 1.0)), 0.0)


def _safe_normalize(v: Array) -> Array:
    """v / |v|, or +z when v is zero (values and gradients stay finite)."""
    norm_squared = jnp.dot(v, v)
    nonzero = norm_squared > 0.0
    inverse_norm = jnp.where(nonzero, 1.0 / jnp.sqrt(jnp.where(nonzero, norm_squared, 1.0)), 0.0)
    return jnp.where(nonzero, v * inverse_norm, jnp.array([0.0, 0.0, 1.0], v.dtype))


def _both_above(wo: Array, wi: Array) -> Array:
    return (wo[2] > 0.0) & (wi[2] > 0.0)


def reflect(w: Real[ArrayLike, "3"]) -> Float[Array, "3"]:
    """Mirror reflection of a local direction about the normal (+z): `(-x, -y, z)`, shape (3,)."""
    w = _direction(w, "w")
    return jnp.stack([-w[0], -w[1], w[2]])


def _color(value, name: str, *, upper: float | None = 1.0) -> Array:
    """An RGB parameter of shape (3,) (a scalar is broadcast), checked when concrete."""
    array = as_float_array(value, name)
    if array.shape == ():
        array = jnp.broadcast_to(array, (3,))
    if array.shape != (3,):
        raise ValueError(f"{name} must be a scalar or have shape (3,), got {array.shape}.")
    if is_concrete(array):
        values = np.asarray(array)
        if not np.all(np.isfinite(values)) or np.any(values < 0.0):
            raise ValueError(f"{name} must be finite and non-negative, got {values}.")
        if upper is not None and np.any(values > upper):
            raise ValueError(f"{name} must not exceed {upper} (energy conservation), got {values}.")
    return array


def _scalar(value, name: str, *, minimum: float, strict: bool) -> Array:
    array = as_float_array(value, name)
    if array.shape != ():
        raise ValueError(f"{name} must be a scalar, got shape {array.shape}.")
    if is_concrete(array):
        number = float(array)
        bad = not np.isfinite(number) or (number <= minimum if strict else number < minimum)
        if bad:
            relation = ">" if strict else ">="
            raise ValueError(f"{name} must be finite and {relation} {minimum}, got {number}.")
    return array


# --- Interface ---------------------------------------------------------------------------------


class MaterialSample(eqx.Module):
    """One importance sample of a material's BRDF.

    Attributes:
        wi: sampled direction toward the light, local frame, shape (3,).
        pdf: solid-angle density of `wi`, shape (); 0 when the sample failed (wo or wi on or
            below the horizon). For a Dirac lobe (`delta`) it is the probability of choosing
            that lobe (counting measure; 1 for `Mirror`).
        weight: `f(wo, wi) cos(theta_i) / pdf`, shape (3,); 0 where `pdf` is 0. For a Dirac
            lobe it is the lobe's reflectance (the Dirac delta cancels).
        delta: boolean array of shape (): True when `wi` comes from a Dirac lobe (light
            sampling can never produce it, so MIS gives the BRDF sample full weight).
    """

    wi: Float[Array, "3"]
    pdf: Float[Array, ""]
    weight: Float[Array, "3"]
    delta: Bool[Array, ""]


class AbstractMaterial(eqx.Module):
    """A BRDF in the local shading frame (normal +z); see the module docstring for conventions.

    Concrete materials are final; their parameters are array fields, their kind is the class.

    Attributes:
        dimension: uniforms one `sample` reads (static): 2, or 3 with a lobe choice in `u[0]`.
        is_delta: whether `sample` draws from a Dirac lobe (static).
    """

    dimension: eqx.AbstractClassVar[int]
    is_delta: eqx.AbstractClassVar[bool]

    @abc.abstractmethod
    def eval(self, wo: Real[ArrayLike, "3"], wi: Real[ArrayLike, "3"]) -> Float[Array, "3"]:
        """BRDF value f(wo, wi) per steradian (no cosine), RGB shape (3,); 0 below the horizon."""

    @abc.abstractmethod
    def pdf(self, wo: Real[ArrayLike, "3"], wi: Real[ArrayLike, "3"]) -> Float[Array, ""]:
        """Density of `sample`'s `wi` per unit solid angle, shape (); 0 where it cannot sample."""

    @abc.abstractmethod
    def sample(self, wo: Real[ArrayLike, "3"], u: Real[ArrayLike, " dimension"]) -> MaterialSample:
        """Importance-samples `wi` given `wo` (3,) from uniforms `u` of shape `(dimension,)`."""

    @abc.abstractmethod
    def albedo_bound(self) -> Float[Array, "3"]:
        """An upper bound, per channel, of the directional albedo ∫ f cos dω_i over all `wo`."""


# --- Lambertian --------------------------------------------------------------------------------


@final
class Lambertian(AbstractMaterial):
    """Ideal diffuse reflection `f = reflectance / pi` per steradian.

    Sampling: cosine-weighted hemisphere (`warp.square_to_cosine_hemisphere`; `u[0]` sets
    sin^2 theta, `u[1]` the azimuth), pdf `cos(theta_i) / pi`, so the weight is `reflectance`.

    Args:
        reflectance: albedo rho in [0, 1], RGB shape (3,) or a scalar (grey).
    """

    reflectance: Float[Array, "3"]
    dimension: ClassVar[int] = 2
    is_delta: ClassVar[bool] = False

    def __init__(self, reflectance):
        self.reflectance = _color(reflectance, "Lambertian reflectance")

    def eval(self, wo: Real[ArrayLike, "3"], wi: Real[ArrayLike, "3"]) -> Float[Array, "3"]:
        """rho / pi (1/sr) when wo and wi are above the horizon, else 0; shape (3,)."""
        wo, wi = _directions(wo, wi)
        rho = self.reflectance.astype(wo.dtype)
        return jnp.where(_both_above(wo, wi), rho / jnp.pi, jnp.zeros((), wo.dtype))

    def pdf(self, wo: Real[ArrayLike, "3"], wi: Real[ArrayLike, "3"]) -> Float[Array, ""]:
        """cos(theta_i) / pi per unit solid angle when wo, wi are above the horizon; shape ()."""
        wo, wi = _directions(wo, wi)
        return jnp.where(_both_above(wo, wi), warp.square_to_cosine_hemisphere_pdf(wi), 0.0)

    def sample(self, wo: Real[ArrayLike, "3"], u: Real[ArrayLike, " 2"]) -> MaterialSample:
        """Cosine-weighted `wi` from `u` (2,); weight = reflectance (0 if wo is below)."""
        wo = _direction(wo, "wo")
        u = _uniforms(u, self.dimension, "Lambertian", wo.dtype)
        wi = warp.square_to_cosine_hemisphere(u)
        pdf = self.pdf(wo, wi)
        weight = jnp.where(pdf > 0.0, self.reflectance.astype(wo.dtype), 0.0)
        return MaterialSample(wi, pdf, weight, jnp.asarray(False))

    def albedo_bound(self) -> Float[Array, "3"]:
        """The reflectance (the albedo itself, for every wo)."""
        return self.reflectance


# --- Modified Phong ----------------------------------------------------------------------------


@final
class Phong(AbstractMaterial):
    """Modified (energy-conserving) Phong BRDF of Lafortune and Willems (1994).

    f(wo, wi) = diffuse / pi + specular (n + 2) / (2 pi) max(cos alpha, 0)^n per steradian,
    where alpha is the angle between wi and the mirror direction reflect(wo) = (-x, -y, z). It is
    reciprocal (cos alpha = wi . reflect(wo) = wo . reflect(wi)), and with diffuse + specular <= 1
    per channel its albedo is <= 1 for every wo (the glossy term's albedo is exactly `specular`
    at normal incidence and smaller elsewhere, where the horizon clips the lobe).

    Sampling (dimension 3): `u[0]` picks the glossy lobe with probability
    P_s = sum(specular) / (sum(specular) + sum(diffuse)) (the lobes' albedo weights), else the
    diffuse lobe; `u[1:3]` then draw a cosine-weighted direction, or a power-cosine direction of
    exponent n about reflect(wo) (`warp.square_to_power_cosine_hemisphere` in the frame
    `warp.coordinate_system(reflect(wo))`). The pdf is the mixture
    (1 - P_s) cos(theta_i) / pi + P_s (n + 1) / (2 pi) max(cos alpha, 0)^n. Glossy directions
    that fall below the horizon are failed samples (pdf 0, weight 0), so `pdf` integrates over
    the hemisphere to 1 minus the probability of such a failure.

    Args:
        diffuse: diffuse albedo k_d, RGB (3,) or scalar, >= 0.
        specular: glossy albedo k_s, RGB (3,) or scalar, >= 0, with k_d + k_s <= 1 per channel.
        exponent: Phong exponent n >= 0, scalar.
    """

    diffuse: Float[Array, "3"]
    specular: Float[Array, "3"]
    exponent: Float[Array, ""]
    dimension: ClassVar[int] = 3
    is_delta: ClassVar[bool] = False

    def __init__(self, diffuse, specular, exponent):
        diffuse = _color(diffuse, "Phong diffuse")
        specular = _color(specular, "Phong specular").astype(diffuse.dtype)
        if is_concrete(diffuse, specular) and np.any(np.asarray(diffuse + specular) > 1.0):
            raise ValueError(
                "Phong: diffuse + specular must not exceed 1 in any channel (energy "
                f"conservation), got {np.asarray(diffuse + specular)}."
            )
        self.diffuse = diffuse
        self.specular = specular
        self.exponent = _scalar(exponent, "Phong exponent", minimum=0.0, strict=False).astype(
            diffuse.dtype
        )

    def _parameters(self, dtype) -> tuple[Array, Array, Array]:
        return self.diffuse.astype(dtype), self.specular.astype(dtype), self.exponent.astype(dtype)

    def glossy_probability(self, dtype=None) -> Float[Array, ""]:
        """P_s, the probability that `sample` picks the glossy lobe (counting measure), ()."""
        dtype = self.diffuse.dtype if dtype is None else dtype
        diffuse, specular, _ = self._parameters(dtype)
        return safe_divide(jnp.sum(specular), jnp.sum(specular) + jnp.sum(diffuse))

    def _lobe_pdf(self, wo: Array, wi: Array, exponent: Array) -> Array:
        """(n + 1) / (2 pi) max(cos alpha, 0)^n about reflect(wo), over the whole sphere."""
        frame = warp.coordinate_system(reflect(wo))
        return warp.square_to_power_cosine_hemisphere_pdf(warp.to_local(frame, wi), exponent)

    def eval(self, wo: Real[ArrayLike, "3"], wi: Real[ArrayLike, "3"]) -> Float[Array, "3"]:
        """kd / pi + ks (n + 2) / (2 pi) max(cos alpha, 0)^n (1/sr), 0 below the horizon; (3,)."""
        wo, wi = _directions(wo, wi)
        diffuse, specular, exponent = self._parameters(wo.dtype)
        # (n + 2) / (2 pi) cos^n = (n + 2) / (n + 1) times the sampling lobe's pdf.
        glossy = self._lobe_pdf(wo, wi, exponent) * ((exponent + 2.0) / (exponent + 1.0))
        value = diffuse / jnp.pi + specular * glossy
        return jnp.where(_both_above(wo, wi), value, 0.0)

    def pdf(self, wo: Real[ArrayLike, "3"], wi: Real[ArrayLike, "3"]) -> Float[Array, ""]:
        """Mixture (1 - P_s) cos / pi + P_s (n + 1) / (2 pi) cos^n alpha per unit solid angle."""
        wo, wi = _directions(wo, wi)
        _, _, exponent = self._parameters(wo.dtype)
        glossy_probability = self.glossy_probability(wo.dtype)
        density = (1.0 - glossy_probability) * warp.square_to_cosine_hemisphere_pdf(
            wi
        ) + glossy_probability * self._lobe_pdf(wo, wi, exponent)
        return jnp.where(_both_above(wo, wi), density, 0.0)

    def sample(self, wo: Real[ArrayLike, "3"], u: Real[ArrayLike, " 3"]) -> MaterialSample:
        """`u[0]` picks the lobe, `u[1:3]` its direction; returns wi, mixture pdf and weight."""
        wo = _direction(wo, "wo")
        u = _uniforms(u, self.dimension, "Phong", wo.dtype)
        _, _, exponent = self._parameters(wo.dtype)
        glossy = u[0] < self.glossy_probability(wo.dtype)
        diffuse_direction = warp.square_to_cosine_hemisphere(u[1:])
        frame = warp.coordinate_system(reflect(wo))
        glossy_direction = warp.to_world(
            frame, warp.square_to_power_cosine_hemisphere(u[1:], exponent)
        )
        wi = jnp.where(glossy, glossy_direction, diffuse_direction)
        pdf = self.pdf(wo, wi)
        cosine = jnp.maximum(wi[2], 0.0)
        weight = safe_divide(self.eval(wo, wi) * cosine, jnp.broadcast_to(pdf, (3,)))
        return MaterialSample(wi, pdf, weight, jnp.asarray(False))

    def albedo_bound(self) -> Float[Array, "3"]:
        """diffuse + specular (the albedo at normal incidence)."""
        return self.diffuse + self.specular


# --- GGX microfacet metals ---------------------------------------------------------------------


def schlick_fresnel(f0: Real[ArrayLike, "3"], cos_theta: Real[ArrayLike, ""]) -> Float[Array, "3"]:
    """Schlick's approximation F = f0 + (1 - f0) (1 - cos)^5, cos clamped to [0, 1]; (3,)."""
    cos_theta = jnp.asarray(cos_theta)
    f0 = jnp.asarray(f0, cos_theta.dtype)
    one_minus = 1.0 - jnp.clip(cos_theta, 0.0, 1.0)
    return f0 + (1.0 - f0) * one_minus**5


def conductor_fresnel(
    eta: Real[ArrayLike, "3"], k: Real[ArrayLike, "3"], cos_theta: Real[ArrayLike, ""]
) -> Float[Array, "3"]:
    """Exact unpolarized Fresnel reflectance of a conductor with complex IOR eta + i k; (3,).

    (R_s + R_p) / 2 from the closed form without complex arithmetic (PBRT-v3's `FrConductor`,
    after Lagarde's "Memo on Fresnel equations"): with s^2 = 1 - cos^2,
    t0 = eta^2 - k^2 - s^2, a^2 + b^2 = sqrt(t0^2 + 4 eta^2 k^2), a = sqrt((a^2 + b^2 + t0)/2),
    R_s = (a^2 + b^2 + cos^2 - 2 a cos) / (a^2 + b^2 + cos^2 + 2 a cos),
    R_p = R_s (cos^2 (a^2 + b^2) + s^4 - 2 a cos s^2) / (cos^2 (a^2 + b^2) + s^4 + 2 a cos s^2).
    eta and k are relative to the outside medium; cos is clamped to [0, 1]. k = 0 gives the
    dielectric Fresnel reflectance (for eta > 1). Shapes: eta, k (3,), cos_theta ().
    """
    cos_theta = jnp.clip(jnp.asarray(cos_theta), 0.0, 1.0)
    eta = jnp.asarray(eta, cos_theta.dtype)
    k = jnp.asarray(k, cos_theta.dtype)
    cos2 = cos_theta * cos_theta
    sin2 = 1.0 - cos2
    eta2, k2 = eta * eta, k * k
    t0 = eta2 - k2 - sin2
    a2_plus_b2 = _safe_sqrt(t0 * t0 + 4.0 * eta2 * k2)
    t1 = a2_plus_b2 + cos2
    a = _safe_sqrt(0.5 * (a2_plus_b2 + t0))
    t2 = 2.0 * cos_theta * a
    perpendicular = safe_divide(t1 - t2, t1 + t2)
    t3 = cos2 * a2_plus_b2 + sin2 * sin2
    t4 = t2 * sin2
    # safe_divide's 0 covers the one 0/0 case, eta = 1 and k = 0 at grazing incidence, where
    # there is no interface and the reflectance is 0 at every other angle.
    parallel = perpendicular * safe_divide(t3 - t4, t3 + t4)
    return 0.5 * (perpendicular + parallel)


def _roughness(alpha, name: str) -> Array:
    alpha = as_float_array(alpha, name)
    if alpha.shape not in ((), (2,)):
        raise ValueError(f"{name} must be a scalar or (alpha_x, alpha_y), got {alpha.shape}.")
    if is_concrete(alpha):
        values = np.asarray(alpha)
        if not np.all(np.isfinite(values)) or not np.all(values > 0.0):
            raise ValueError(f"{name} must be finite and positive, got {values}.")
    return alpha


class _AbstractGGX(AbstractMaterial):
    """Shared GGX microfacet reflection (formulas in `GGX`); subclasses choose the Fresnel term."""

    alpha: eqx.AbstractVar[Array]
    dimension: ClassVar[int] = 2
    is_delta: ClassVar[bool] = False

    @abc.abstractmethod
    def fresnel(self, cos_theta: Real[ArrayLike, ""]) -> Float[Array, "3"]:
        """Fresnel reflectance at the microfacet, RGB (3,), for cos(theta_d) = wo . h."""

    def _alpha_xy(self, dtype) -> tuple[Array, Array]:
        alpha = self.alpha.astype(dtype)
        if alpha.shape == (2,):
            return alpha[0], alpha[1]
        return alpha, alpha

    @staticmethod
    def _projected(v: Array, alpha_x: Array, alpha_y: Array) -> Array:
        """S_v = sqrt(v_z^2 + a_x^2 v_x^2 + a_y^2 v_y^2) = 2 cos_v (1 + Lambda(v)) - cos_v."""
        return _safe_sqrt(v[2] * v[2] + (alpha_x * v[0]) ** 2 + (alpha_y * v[1]) ** 2)

    def eval(self, wo: Real[ArrayLike, "3"], wi: Real[ArrayLike, "3"]) -> Float[Array, "3"]:
        """D F G2 / (4 cos_o cos_i) per steradian, 0 below the horizon; shape (3,)."""
        wo, wi = _directions(wo, wi)
        alpha_x, alpha_y = self._alpha_xy(wo.dtype)
        half = _safe_normalize(wo + wi)
        distribution = warp.ggx_distribution(half, self.alpha.astype(wo.dtype))
        denominator = 2.0 * (
            wi[2] * self._projected(wo, alpha_x, alpha_y)
            + wo[2] * self._projected(wi, alpha_x, alpha_y)
        )
        above = _both_above(wo, wi)
        value = safe_divide(distribution, jnp.where(above, denominator, 0.0))
        fresnel = self.fresnel(jnp.dot(wo, half))
        return jnp.where(above, value * fresnel, 0.0)

    def pdf(self, wo: Real[ArrayLike, "3"], wi: Real[ArrayLike, "3"]) -> Float[Array, ""]:
        """D(h) / (2 (cos_o + S_o)) per unit solid angle of wi, 0 below the horizon; shape ()."""
        wo, wi = _directions(wo, wi)
        alpha_x, alpha_y = self._alpha_xy(wo.dtype)
        half = _safe_normalize(wo + wi)
        distribution = warp.ggx_distribution(half, self.alpha.astype(wo.dtype))
        denominator = 2.0 * (wo[2] + self._projected(wo, alpha_x, alpha_y))
        above = _both_above(wo, wi)
        return jnp.where(above, safe_divide(distribution, jnp.where(above, denominator, 0.0)), 0.0)

    def sample(self, wo: Real[ArrayLike, "3"], u: Real[ArrayLike, " 2"]) -> MaterialSample:
        """Visible-normal sample from `u` (2,): wi = reflection of wo about h ~ D_wo."""
        wo = _direction(wo, "wo")
        u = _uniforms(u, self.dimension, type(self).__name__, wo.dtype)
        alpha = self.alpha.astype(wo.dtype)
        alpha_x, alpha_y = self._alpha_xy(wo.dtype)
        half = warp.square_to_ggx_visible(u, wo, alpha)
        cos_half = jnp.maximum(jnp.dot(wo, half), 0.0)
        wi = _safe_normalize(2.0 * cos_half * half - wo)
        pdf = self.pdf(wo, wi)
        valid = pdf > 0.0
        projected_o = self._projected(wo, alpha_x, alpha_y)
        projected_i = self._projected(wi, alpha_x, alpha_y)
        ratio = safe_divide(
            wi[2] * (wo[2] + projected_o),
            jnp.where(valid, wi[2] * projected_o + wo[2] * projected_i, 0.0),
        )
        weight = jnp.where(valid, self.fresnel(cos_half) * ratio, 0.0)
        return MaterialSample(wi, pdf, weight, jnp.asarray(False))

    def albedo_bound(self) -> Float[Array, "3"]:
        """Ones: the weight F G2 / G1 never exceeds F <= 1."""
        return jnp.ones((3,), self.alpha.dtype)


@final
class GGX(_AbstractGGX):
    """GGX microfacet metal (reflection only) with Schlick's Fresnel term.

    f(wo, wi) = D(h) F(wo . h) G2(wo, wi) / (4 cos_o cos_i) per steradian, h = normalize(wo + wi),
    D the GGX (Trowbridge-Reitz) distribution (`warp.ggx_distribution`), F = f0 + (1 - f0)
    (1 - wo . h)^5, and the height-correlated Smith masking-shadowing term
    G2 = 1 / (1 + Lambda(wo) + Lambda(wi)) (Heitz 2014) with
    Lambda(v) = (sqrt(1 + (a_x^2 v_x^2 + a_y^2 v_y^2) / v_z^2) - 1) / 2. It is evaluated as
    f = D F / (2 (cos_i S_o + cos_o S_i)), S_v = sqrt(v_z^2 + a_x^2 v_x^2 + a_y^2 v_y^2), which
    stays finite at grazing angles.

    Sampling (dimension 2): a visible normal h ~ D_wo(h) = G1(wo) max(wo . h, 0) D(h) / cos_o
    (`warp.square_to_ggx_visible`, spherical caps; `u[0]` the cap height, `u[1]` the azimuth),
    and wi = reflection of wo about h. The pdf is D_wo(h) / (4 wo . h) = D(h) / (2 (cos_o + S_o))
    per unit solid angle of wi; the weight f cos_i / pdf simplifies to
    F G2 / G1(wo) = F cos_i (cos_o + S_o) / (cos_i S_o + cos_o S_i) <= F. Reflections below the
    horizon are failed samples (pdf 0, weight 0), so `pdf` integrates over the hemisphere to
    1 minus their probability.

    Args:
        alpha: roughness, scalar or (alpha_x, alpha_y), > 0 (use `Mirror` for alpha -> 0;
            values below ~1e-3 are sharp enough that sampling-vs-pdf tests need fine bins).
        f0: reflectance at normal incidence, RGB (3,) or scalar, in [0, 1].
    """

    alpha: Float[Array, "..."]
    f0: Float[Array, "3"]

    def __init__(self, alpha, f0):
        self.alpha = _roughness(alpha, "GGX alpha")
        self.f0 = _color(f0, "GGX f0").astype(self.alpha.dtype)

    def fresnel(self, cos_theta: Real[ArrayLike, ""]) -> Float[Array, "3"]:
        """Schlick's F at cos(theta_d), shape (3,)."""
        cos_theta = jnp.asarray(cos_theta)
        return schlick_fresnel(self.f0.astype(cos_theta.dtype), cos_theta)


@final
class GGXConductor(_AbstractGGX):
    """GGX microfacet conductor with the exact unpolarized Fresnel term of eta + i k.

    Same BRDF (height-correlated Smith G2) and visible-normal sampling as `GGX`, with
    F = `conductor_fresnel(eta, k, wo . h)`. Example (gold, Mitsuba's `Au` at R, G, B):
    eta = (0.143, 0.374, 1.442), k = (3.983, 2.385, 1.603).

    Args:
        alpha: roughness, scalar or (alpha_x, alpha_y), > 0.
        eta: real part of the relative index of refraction, RGB (3,) or scalar, >= 0.
        k: extinction coefficient (imaginary part), RGB (3,) or scalar, >= 0.
    """

    alpha: Float[Array, "..."]
    eta: Float[Array, "3"]
    k: Float[Array, "3"]

    def __init__(self, alpha, eta, k):
        self.alpha = _roughness(alpha, "GGXConductor alpha")
        self.eta = _color(eta, "GGXConductor eta", upper=None).astype(self.alpha.dtype)
        self.k = _color(k, "GGXConductor k", upper=None).astype(self.alpha.dtype)

    def fresnel(self, cos_theta: Real[ArrayLike, ""]) -> Float[Array, "3"]:
        """Conductor Fresnel reflectance at cos(theta_d), shape (3,)."""
        cos_theta = jnp.asarray(cos_theta)
        return conductor_fresnel(
            self.eta.astype(cos_theta.dtype), self.k.astype(cos_theta.dtype), cos_theta
        )


# --- Mirror ------------------------------------------------------------------------------------


@final
class Mirror(AbstractMaterial):
    """Ideal specular reflection: f = reflectance delta(wi - reflect(wo)) / cos(theta_i).

    A Dirac lobe: `eval` and `pdf` are 0 for every pair of directions (no finite density), and
    `sample` returns wi = reflect(wo) = (-x, -y, z) with weight = reflectance, pdf = 1 (the
    lobe's probability, counting measure) and delta = True; when wo is on or below the horizon
    the pdf and weight are 0. `dimension = 2` so every single-lobe material reads the same `u`
    slice; the mirror ignores it.

    Args:
        reflectance: RGB (3,) or scalar, in [0, 1].
    """

    reflectance: Float[Array, "3"]
    dimension: ClassVar[int] = 2
    is_delta: ClassVar[bool] = True

    def __init__(self, reflectance):
        self.reflectance = _color(reflectance, "Mirror reflectance")

    def eval(self, wo: Real[ArrayLike, "3"], wi: Real[ArrayLike, "3"]) -> Float[Array, "3"]:
        """Zeros (3,): a Dirac lobe has no finite value."""
        wo, _ = _directions(wo, wi)
        return jnp.zeros((3,), wo.dtype)

    def pdf(self, wo: Real[ArrayLike, "3"], wi: Real[ArrayLike, "3"]) -> Float[Array, ""]:
        """Zero, shape (): no solid-angle density (see `sample` for the lobe's probability)."""
        wo, _ = _directions(wo, wi)
        return jnp.zeros((), wo.dtype)

    def sample(self, wo: Real[ArrayLike, "3"], u: Real[ArrayLike, " 2"]) -> MaterialSample:
        """wi = reflect(wo), weight = reflectance, pdf = 1, delta = True (0 if wo is below)."""
        wo = _direction(wo, "wo")
        _uniforms(u, self.dimension, "Mirror", wo.dtype)
        valid = wo[2] > 0.0
        pdf = jnp.where(valid, 1.0, 0.0).astype(wo.dtype)
        weight = jnp.where(valid, self.reflectance.astype(wo.dtype), 0.0)
        return MaterialSample(reflect(wo), pdf, weight, jnp.asarray(True))

    def albedo_bound(self) -> Float[Array, "3"]:
        """The reflectance."""
        return self.reflectance


# --- Stacks and albedo -------------------------------------------------------------------------


def stack_materials(materials: Sequence[AbstractMaterial]) -> AbstractMaterial:
    """Stacks materials of one kind into one module whose fields gain a leading axis.

    Args:
        materials: a non-empty sequence of materials of the same class whose fields have equal
            shapes and dtypes.

    Returns:
        A module of the same class with every array field of shape `(len(materials), ...)`;
        `select_material(stacked, i)` gives material i back.

    Raises:
        ValueError: empty input, mixed kinds, or mismatched field shapes or dtypes.
    """
    materials = tuple(materials)
    if not materials:
        raise ValueError("stack_materials needs at least one material.")
    kind = type(materials[0])
    if not isinstance(materials[0], AbstractMaterial):
        raise ValueError(f"stack_materials expects materials, got {kind.__name__}.")
    for material in materials[1:]:
        if type(material) is not kind:
            raise ValueError(
                "stack_materials needs materials of one kind, got "
                f"{kind.__name__} and {type(material).__name__}."
            )
    signatures = {
        tuple((leaf.shape, leaf.dtype) for leaf in jax.tree.leaves(material))
        for material in materials
    }
    if len(signatures) != 1:
        raise ValueError(
            f"stack_materials: {kind.__name__} parameters differ in shape or dtype: {signatures}."
        )
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *materials)


def select_material(stacked: AbstractMaterial, index) -> AbstractMaterial:
    """Material `index` (an integer, possibly traced) of a stack made by `stack_materials`.

    Every array field is indexed along its leading axis (`jax.tree.map(lambda x: x[index])`);
    under `jit` an out-of-range traced index is clamped, as in JAX indexing.
    """
    leaves = jax.tree.leaves(stacked)
    if not leaves or any(leaf.ndim == 0 for leaf in leaves):
        raise ValueError("select_material expects a stack from stack_materials.")
    if len({leaf.shape[0] for leaf in leaves}) != 1:
        raise ValueError("select_material: stacked fields disagree on the leading axis.")
    index = jnp.asarray(index)
    if index.shape != () or not jnp.issubdtype(index.dtype, jnp.integer):
        raise ValueError(f"select_material expects a scalar integer index, got {index}.")
    return jax.tree.map(lambda leaf: leaf[index], stacked)


def directional_albedo(
    material: AbstractMaterial, wo: Real[ArrayLike, "3"], points: Float[Array, "num dimension"]
) -> Estimate:
    """Estimate of the directional albedo ∫ f(wo, wi) cos(theta_i) dω_i (solid angle) by `sample`.

    Args:
        material: one (unstacked) material.
        wo: direction toward the viewer, local frame, shape (3,).
        points: uniforms, shape `(num, material.dimension)` (iid for a standard error).

    Returns:
        An `Estimate` with RGB mean of shape (3,) (the mean of the sample weights).
    """
    points = jnp.asarray(points)
    if points.ndim != 2 or points.shape[1] != material.dimension:
        raise ValueError(f"points must have shape (num, {material.dimension}), got {points.shape}.")
    return _directional_albedo(material, jnp.asarray(wo), points)


@jax.jit
def _directional_albedo(material: AbstractMaterial, wo: Array, points: Array) -> Estimate:
    return from_contributions(jax.vmap(lambda u: material.sample(wo, u).weight)(points))
