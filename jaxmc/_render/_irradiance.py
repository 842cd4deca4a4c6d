"""Irradiance at a point: the lecture's four estimators and the analytic answers to check them.

E(x, n) = integral over the hemisphere about n of L_i(x, w) cos(theta) dw (solid-angle measure),
in W/m^2 per unit radiance. Each estimator is one primary sample, a function of uniforms `u`
whose expectation is E (batch with `jax.vmap`); `irradiance_contribution` wraps one as a
`jaxmc.estimators.Contribution` for `jaxmc.integrate`:

- `irradiance_uniform_hemisphere`: w uniform on the hemisphere (pdf 1 / 2 pi), L cos 2 pi;
- `irradiance_cosine`: w with pdf cos / pi, contribution L pi;
- `irradiance_light_area`: a point uniform in the area of a light (spheres too), converted to
  solid angle (pdf_A d^2 / |cos_light|), times visibility;
- `irradiance_light_solid_angle`: as light-area, but spheres seen from outside are sampled
  uniformly inside the cone they subtend (pdf 1 / (2 pi (1 - cos alpha))) and rectangles
  uniformly in the spherical rectangle they subtend (pdf 1 / solid angle).

The hemisphere estimators see the scene through `incident_radiance(origin, direction) -> (3,)`;
the light-sampling estimators through `AreaEmitters` and `visible(origin, target) -> bool`.
"""

from collections.abc import Callable

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._estimators._contribution import Contribution
from .._warp._common import safe_divide, safe_sqrt
from .._warp._frame import coordinate_system, to_world
from .._warp._spherical import square_to_cosine_hemisphere, square_to_uniform_hemisphere
from ._emitters import (
    AreaEmitters,
    _check_emitters,
    _check_options,
    _vector,
    incident_radiance_function,
    sample_emitter,
)

METHODS = ("uniform_hemisphere", "cosine", "light_area", "light_solid_angle")
"""The irradiance estimators, by name (the values of `method`)."""


def _uniforms(u: ArrayLike, dimension: int, name: str) -> Array:
    u = jnp.asarray(u)
    if u.shape != (dimension,) or not jnp.issubdtype(u.dtype, jnp.floating):
        raise ValueError(f"{name} expects float uniforms of shape ({dimension},), got {u.shape}.")
    return u


def _radiance(value: ArrayLike, name: str) -> Array:
    value = jnp.asarray(value)
    if value.shape != (3,):
        raise ValueError(f"{name} must return radiance of shape (3,), got {value.shape}.")
    return value


def irradiance_uniform_hemisphere(
    point: ArrayLike,
    normal: ArrayLike,
    incident_radiance: Callable[[Array, Array], Array],
    u: ArrayLike,
) -> Float[Array, "3"]:
    """One-sample irradiance estimate by uniform hemisphere sampling about `normal`.

    w = `jaxmc.warp.square_to_uniform_hemisphere(u)` in the frame of `normal` (pdf 1 / 2 pi per
    unit solid angle); the contribution is L_i(point, w) cos(theta) 2 pi.

    Args:
        point: the shading point, shape (3,).
        normal: unit normal, shape (3,).
        incident_radiance: `(origin (3,), direction (3,)) -> (3,)`.
        u: uniforms, shape (2,) (u[0]: 1 - cos theta, u[1]: azimuth).

    Returns:
        The contribution, shape (3,).
    """
    point, normal = _vector("point", point), _vector("normal", normal)
    u = _uniforms(u, 2, "irradiance_uniform_hemisphere")
    local = square_to_uniform_hemisphere(u)
    direction = to_world(coordinate_system(normal), local)
    radiance = _radiance(incident_radiance(point, direction), "incident_radiance")
    return radiance * (2.0 * jnp.pi * jnp.maximum(local[2], 0.0))


def irradiance_cosine(
    point: ArrayLike,
    normal: ArrayLike,
    incident_radiance: Callable[[Array, Array], Array],
    u: ArrayLike,
) -> Float[Array, "3"]:
    """One-sample irradiance estimate by cosine-weighted hemisphere sampling about `normal`.

    w has pdf cos(theta) / pi per unit solid angle, so the contribution is L_i(point, w) pi
    (0 for the horizon sample u[0] = 1, where the pdf vanishes). Arguments as in
    `irradiance_uniform_hemisphere` (u[0]: sin^2 theta, u[1]: azimuth); returns shape (3,).
    """
    point, normal = _vector("point", point), _vector("normal", normal)
    u = _uniforms(u, 2, "irradiance_cosine")
    local = square_to_cosine_hemisphere(u)
    direction = to_world(coordinate_system(normal), local)
    radiance = _radiance(incident_radiance(point, direction), "incident_radiance")
    return jnp.where(local[2] > 0.0, radiance * jnp.pi, 0.0)


def _light_sample_estimate(
    point, normal, emitters, visible, u, selection, sphere_sampling, rectangle_sampling, name
):
    _check_emitters(emitters)
    _check_options(selection, sphere_sampling, rectangle_sampling)
    point, normal = _vector("point", point), _vector("normal", normal)
    u = _uniforms(u, 3, name)
    sample = sample_emitter(
        emitters, point, u, selection=selection, sphere_sampling=sphere_sampling,
        rectangle_sampling=rectangle_sampling,
    )  # fmt: skip
    cos_theta = jnp.dot(normal, sample.direction)
    unoccluded = jnp.asarray(visible(point, sample.point))
    if unoccluded.shape != ():
        raise ValueError(f"visible must return one bool (shape ()), got {unoccluded.shape}.")
    useful = (cos_theta > 0.0) & (sample.pdf > 0.0) & unoccluded
    weight = safe_divide(jnp.where(useful, cos_theta, 0.0), sample.pdf)
    return sample.radiance * weight


def irradiance_light_area(
    point: ArrayLike,
    normal: ArrayLike,
    emitters: AreaEmitters,
    visible: Callable[[Array, Array], Array],
    u: ArrayLike,
    *,
    selection: str = "power",
) -> Float[Array, "3"]:
    """One-sample irradiance estimate by sampling a point uniformly in a light's area.

    `u[0]` chooses the light (`selection`: `"power"` or `"uniform"`), `u[1:]` a point uniform
    in its area (for spheres the whole sphere, so about half the samples face away and add 0).
    With the solid-angle pdf p = P(light) / area * d^2 / |cos_light| the contribution is
    Le cos(theta) / p if `visible(point, light_point)` and cos(theta) > 0, else 0.

    Args:
        point: the shading point, shape (3,).
        normal: unit normal, shape (3,).
        emitters: the `AreaEmitters` (its environment is not sampled).
        visible: `(origin (3,), target (3,)) -> bool ()`, True when the segment is unoccluded.
        u: uniforms, shape (3,).

    Returns:
        The contribution, shape (3,).
    """
    return _light_sample_estimate(
        point, normal, emitters, visible, u, selection, "area", "area", "irradiance_light_area"
    )


def irradiance_light_solid_angle(
    point: ArrayLike,
    normal: ArrayLike,
    emitters: AreaEmitters,
    visible: Callable[[Array, Array], Array],
    u: ArrayLike,
    *,
    selection: str = "power",
) -> Float[Array, "3"]:
    """One-sample irradiance estimate with lights sampled in the solid angle they subtend.

    As `irradiance_light_area`, except that a sphere seen from outside is sampled uniformly in
    the cone it subtends (pdf P(light) / (2 pi (1 - cos alpha)) per unit solid angle), so every
    sample reaches its visible cap, and a rectangle uniformly in its spherical rectangle (pdf
    P(light) / solid angle; `jaxmc.warp.square_to_spherical_rectangle`), so that only the
    receiver's cosine varies. Triangles and disks, and rectangles subtending less than
    `min_solid_angle` of the dtype, are still sampled in area. Same arguments and result shape
    (3,).
    """
    return _light_sample_estimate(
        point, normal, emitters, visible, u, selection, "cone", "spherical",
        "irradiance_light_solid_angle",
    )  # fmt: skip


def _always_visible(origin: Array, target: Array) -> Array:
    del origin, target
    return jnp.asarray(True)


def irradiance_contribution(
    point: ArrayLike,
    normal: ArrayLike,
    method: str,
    *,
    emitters: AreaEmitters | None = None,
    incident_radiance: Callable[[Array, Array], Array] | None = None,
    visible: Callable[[Array, Array], Array] | None = None,
    selection: str = "power",
) -> Contribution:
    """The irradiance estimator `method` at (`point`, `normal`) as a `Contribution`.

    `jaxmc.integrate(contribution, num_samples, key=key)` then returns an `Estimate` of E (3,)
    with its standard error.

    Args:
        point: the shading point, shape (3,).
        normal: the unit normal at `point`, shape (3,).
        method: `"uniform_hemisphere"`, `"cosine"` (dimension 2), `"light_area"` or
            `"light_solid_angle"` (dimension 3).
        emitters: required for the light-sampling methods; for the hemisphere methods it
            supplies `incident_radiance` when that is not given (emitters and environment,
            no occluders: `incident_radiance_function`).
        incident_radiance: `(origin, direction) -> (3,)` for the hemisphere methods.
        visible: `(origin, target) -> bool` for the light-sampling methods; None means nothing
            occludes the lights.
        selection: light choice of the light-sampling methods, `"power"` or `"uniform"`.

    Returns:
        A `Contribution` of dimension 2 or 3 with output shape (3,).
    """
    point, normal = _vector("point", point), _vector("normal", normal)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}.")
    if method in ("uniform_hemisphere", "cosine"):
        if incident_radiance is None:
            if emitters is None:
                raise ValueError(f"method {method!r} needs incident_radiance or emitters.")
            incident_radiance = incident_radiance_function(emitters)
        estimator = (
            irradiance_uniform_hemisphere if method == "uniform_hemisphere" else irradiance_cosine
        )
        return Contribution(lambda u: estimator(point, normal, incident_radiance, u), 2)
    if emitters is None:
        raise ValueError(f"method {method!r} needs emitters.")
    _check_emitters(emitters)
    _check_options(selection, "cone")
    visible = _always_visible if visible is None else visible
    estimator = irradiance_light_area if method == "light_area" else irradiance_light_solid_angle
    return Contribution(
        lambda u: estimator(point, normal, emitters, visible, u, selection=selection), 3
    )


# --- Analytic references -----------------------------------------------------------------------


def uniform_sky_irradiance(radiance: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
    """E = pi L under a constant sky of radiance L filling the whole hemisphere."""
    return jnp.pi * jnp.asarray(radiance)


def sphere_light_irradiance(
    radiance: Float[ArrayLike, "..."],
    radius: Float[ArrayLike, ""],
    distance: Float[ArrayLike, ""],
) -> Float[Array, "..."]:
    """E = pi L sin^2(alpha), sin(alpha) = radius / distance, for a sphere light whose centre
    lies along the normal at `distance` >= `radius` from the point (the whole sphere is then
    above the horizon)."""
    radius, distance = jnp.asarray(radius), jnp.asarray(distance)
    return jnp.pi * jnp.asarray(radiance) * (radius / distance) ** 2


def disk_irradiance_on_axis(
    radiance: Float[ArrayLike, "..."],
    radius: Float[ArrayLike, ""],
    height: Float[ArrayLike, ""],
) -> Float[Array, "..."]:
    """E = pi L r^2 / (r^2 + h^2) at a point on the axis of a disk light of radius r facing it
    at height h, with the normal along the axis."""
    radius, height = jnp.asarray(radius), jnp.asarray(height)
    return jnp.pi * jnp.asarray(radiance) * radius**2 / (radius**2 + height**2)


def _polygon_arguments(point, vertices):
    point = _vector("point", point)
    vertices = jnp.asarray(vertices)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or vertices.shape[0] < 3:
        raise ValueError(f"vertices must have shape (V, 3) with V >= 3, got {vertices.shape}.")
    return point, vertices


def _edge_angles(point, vertices):
    """Unit vectors to the vertices, and per edge (i, i+1) the angle it subtends and
    cross(r_i, r_{i+1}) normalised."""
    offsets = vertices - point[None]
    units = offsets / jnp.linalg.norm(offsets, axis=-1, keepdims=True)
    following = jnp.roll(units, -1, axis=0)
    crosses = jnp.cross(units, following)
    sines = jnp.linalg.norm(crosses, axis=-1)
    cosines = jnp.sum(units * following, axis=-1)
    # atan2 of (sin, cos) is accurate for small and for near-pi angles, unlike arccos.
    angles = jnp.arctan2(sines, cosines)
    return units, angles, crosses / sines[:, None]


def _newell_normal(vertices: Array) -> Array:
    following = jnp.roll(vertices, -1, axis=0)
    return jnp.sum(jnp.cross(vertices, following), axis=0)


def polygon_irradiance(
    point: ArrayLike,
    normal: ArrayLike,
    vertices: ArrayLike,
    radiance: Float[ArrayLike, "..."],
) -> Float[Array, "..."]:
    """Lambert's formula: irradiance from a planar polygon light of constant radiance L.

    E = -(L / 2) sum_i angle_i dot(n, unit(r_i x r_{i+1})), with r_i the unit vectors from the
    point to vertex i and angle_i the angle between r_i and r_{i+1}. The vertices are given in
    the light's own order, whose right-hand normal (Newell's) is the emitting side (for a
    rectangle light: origin, origin + edge1, origin + edge1 + edge2, origin + edge2); the
    minus sign makes a light facing the point positive, and a light whose back faces the point
    gives 0 (one-sided). Exact when the polygon lies wholly above the point's horizon (no
    clipping is done).

    Args:
        point: the shading point, shape (3,).
        normal: its unit normal, shape (3,).
        vertices: the polygon, shape (V, 3), V >= 3, planar and convex or not.
        radiance: L, shape (*channels).

    Returns:
        E, shape (*channels).
    """
    point, vertices = _polygon_arguments(point, vertices)
    normal = _vector("normal", normal)
    _, angles, unit_crosses = _edge_angles(point, vertices)
    projected = -0.5 * jnp.sum(angles * (unit_crosses @ normal))
    facing = jnp.dot(_newell_normal(vertices), point - vertices[0]) > 0.0
    return jnp.where(facing, projected, 0.0) * jnp.asarray(radiance)


def polygon_solid_angle(point: ArrayLike, vertices: ArrayLike) -> Float[Array, ""]:
    """Solid angle (sr) a convex planar polygon subtends at `point` (either side facing).

    Fan triangulation from vertex 0, each triangle by Van Oosterom and Strackee's formula
    tan(Omega / 2) = |r0 . (r1 x r2)| / (1 + r0.r1 + r1.r2 + r2.r0) on unit vectors.

    Args:
        point: shape (3,).
        vertices: shape (V, 3), V >= 3, convex.

    Returns:
        Omega, shape ().
    """
    point, vertices = _polygon_arguments(point, vertices)
    offsets = vertices - point[None]
    units = offsets / jnp.linalg.norm(offsets, axis=-1, keepdims=True)
    first, second, third = units[0], units[1:-1], units[2:]
    triple = jnp.abs(jnp.cross(second, third) @ first)
    denominator = 1.0 + second @ first + jnp.sum(second * third, axis=-1) + third @ first
    return jnp.sum(2.0 * jnp.arctan2(triple, denominator))


def sphere_solid_angle(radius: Float[ArrayLike, ""], distance: Float[ArrayLike, ""]) -> Array:
    """Solid angle 2 pi (1 - cos alpha) of a sphere of `radius` at centre `distance` > radius,
    with 1 - cos alpha = s / (1 + sqrt(1 - s)), s = (radius / distance)^2 (no cancellation)."""
    radius, distance = jnp.asarray(radius), jnp.asarray(distance)
    sin_squared = (radius / distance) ** 2
    return 2.0 * jnp.pi * sin_squared / (1.0 + safe_sqrt(1.0 - sin_squared))
