"""Uniform sampling of the solid angle a rectangle subtends (Urena, Fajardo and King 2013, "An
area-preserving parametrization for spherical rectangles").

Next-event estimation toward a rectangle light sampled uniformly in *area* carries the factor
cos(theta_light) / distance^2 in its weight, which varies without bound when the shaded point
is close to the light (a ceiling 0.1 from a lamp: relative variance about 1 per sample). Sampling
the subtended spherical rectangle uniformly leaves only the receiver's cosine to vary.

All three functions work in the rectangle's frame: x along `edge1`, y along `edge2` (the edges
must be orthogonal), z toward the reference point's side negated, so the rectangle lies at
z = z0 <= 0 as seen from the reference at the origin. `u[0]` drives the x coordinate (as in
`square_to_parallelogram`), `u[1]` the y coordinate.
"""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Real

from ._common import as_float, check_shape, safe_divide, safe_sqrt


def _points(*values: ArrayLike) -> list[Array]:
    arrays = [as_float(v) for v in values]
    dtype = jnp.result_type(*arrays)
    arrays = [a.astype(dtype) for a in arrays]
    for name, a in zip(("reference", "corner", "edge1", "edge2"), arrays[-4:]):
        check_shape(name, a, (3,))
    return arrays


# Vector algebra on (3,) arrays written out by component: under `vmap`, XLA on a CPU turns
# `jnp.dot` / `jnp.linalg.norm` of 3-vectors into reductions over a minor axis of 3 that cost
# 10-15 ns each, about ten times the arithmetic (measured on the 2-core machine).
def _dot(a: Array, b: Array) -> Array:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Array, b: Array) -> Array:
    return jnp.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _frame(reference, corner, edge1, edge2):
    """Axes (x, y, z) and the rectangle's extent x0..x1, y0..y1 at height z0 <= 0 (reference at
    the origin), plus the signed height `depth` along the unflipped z = x cross y."""
    length1, length2 = jnp.sqrt(_dot(edge1, edge1)), jnp.sqrt(_dot(edge2, edge2))
    x_axis = safe_divide(edge1, length1)
    y_axis = safe_divide(edge2, length2)
    z_axis = _cross(x_axis, y_axis)
    offset = corner - reference
    x0, y0, depth = _dot(offset, x_axis), _dot(offset, y_axis), _dot(offset, z_axis)
    return x_axis, y_axis, z_axis, x0, x0 + length1, y0, y0 + length2, -jnp.abs(depth), depth


def _arc_heights(xu: Array, z0: Array, y0: Array, y1: Array) -> tuple[Array, Array, Array]:
    """Distance to the arc at x = xu and the heights h = y / sqrt(d^2 + y^2) of its two ends:
    u[1] moves linearly in h between them (Urena et al., section 4)."""
    distance = jnp.sqrt(xu * xu + z0 * z0)
    h0 = y0 / jnp.sqrt(distance * distance + y0 * y0)
    h1 = y1 / jnp.sqrt(distance * distance + y1 * y1)
    return distance, h0, h1


def _in_plane(x: Array, reference: Array, x_axis: Array, y_axis: Array) -> tuple[Array, Array]:
    """Coordinates of the point `x` along the rectangle's axes, relative to `reference`."""
    offset = x - reference
    return _dot(offset, x_axis), _dot(offset, y_axis)


def _corner_term(x: Array, y: Array, z: Array) -> Array:
    # The solid angle of [0, x] x [0, y] at height z (signed in x and y): atan(x y / (z r)).
    return jnp.arctan(safe_divide(x * y, z * jnp.sqrt(x * x + y * y + z * z)))


def _solid_angle(x0, x1, y0, y1, z0) -> Array:
    # Four atan calls: cheaper on a CPU than the two atan2 of Van Oosterom-Strackee, and the
    # corner terms' cancellation only matters far below `min_solid_angle`.
    z = jnp.abs(z0)
    value = (
        _corner_term(x1, y1, z)
        - _corner_term(x0, y1, z)
        - _corner_term(x1, y0, z)
        + _corner_term(x0, y0, z)
    )
    return jnp.maximum(value, 0.0)


def rectangle_solid_angle(
    reference: Real[ArrayLike, "3"],
    corner: Real[ArrayLike, "3"],
    edge1: Real[ArrayLike, "3"],
    edge2: Real[ArrayLike, "3"],
) -> Float[Array, ""]:
    """Solid angle (steradians) the rectangle corner + a edge1 + b edge2, a, b in [0, 1],
    subtends at `reference`, shape (); 0 when `reference` lies in its plane.

    Sum of four corner terms atan(x y / (z r)); `edge1` and `edge2` must be orthogonal.
    """
    reference, corner, edge1, edge2 = _points(reference, corner, edge1, edge2)
    _, _, _, x0, x1, y0, y1, z0, _ = _frame(reference, corner, edge1, edge2)
    return _solid_angle(x0, x1, y0, y1, z0)


def min_solid_angle(dtype) -> float:
    """The smallest solid angle at which `square_to_spherical_rectangle` is accurate in `dtype`
    (0.05 sr in float32, 1e-6 sr in float64; inf for half precision): below it rounding in the
    arc construction shows (measured: float32 points off by 2e-4 in u at 2e-3 sr, 1e-2 at 2e-5
    sr). Light samplers fall back to area sampling there, where the two hardly differ."""
    itemsize = jnp.dtype(dtype).itemsize
    return {4: 0.05, 8: 1e-6}.get(itemsize, float("inf"))


def square_to_spherical_rectangle(
    u: Real[ArrayLike, "2"],
    reference: Real[ArrayLike, "3"],
    corner: Real[ArrayLike, "3"],
    edge1: Real[ArrayLike, "3"],
    edge2: Real[ArrayLike, "3"],
) -> Float[Array, "3"]:
    """A point on the rectangle corner + a edge1 + b edge2 whose direction from `reference` is
    uniform in the solid angle the rectangle subtends there (orthogonal edges).

    `u[0]` moves the point along `edge1` (0: the corner's side), `u[1]` along `edge2`. Density
    `square_to_spherical_rectangle_pdf`, 1 / solid angle (solid-angle measure at `reference`).
    For a reference in the rectangle's plane (solid angle 0) the map is undefined; it then
    returns the area-uniform point corner + u[0] edge1 + u[1] edge2 and the pdf is 0.

    Args:
        u: uniforms, shape (2,).
        reference: the viewing point, shape (3,).
        corner: the rectangle's corner, shape (3,).
        edge1: its first edge (driven by u[0]), shape (3,).
        edge2: its second edge, orthogonal to `edge1`, shape (3,).

    Returns:
        The point, shape (3,).
    """
    u, reference, corner, edge1, edge2 = _points(u, reference, corner, edge1, edge2)
    check_shape("u", u, (2,))
    return sample_with_solid_angle(u, reference, corner, edge1, edge2)[0]


def sample_with_solid_angle(
    u: Array, reference: Array, corner: Array, edge1: Array, edge2: Array
) -> tuple[Array, Array]:
    """`square_to_spherical_rectangle` (unchecked arguments of one dtype) and the solid angle,
    computed once for both (light samplers need the point and its density)."""
    x_axis, y_axis, z_axis, x0, x1, y0, y1, z0, depth = _frame(reference, corner, edge1, edge2)
    solid_angle = _solid_angle(x0, x1, y0, y1, z0)
    # In the rectangle's plane the construction divides 0 by 0; keep that branch finite (its
    # value is discarded) so that gradients stay finite too.
    z0 = jnp.where(solid_angle > 0.0, z0, -1.0)
    # With the corners v = (x, y, z0) the edge planes' unit normals are n0 = (0, z0, -y0) / r_y0,
    # n2 = (0, -z0, y1) / r_y1, n3 = (z0, 0, -x0) / r_x0 (r_a = sqrt(z0^2 + a^2)), so the
    # internal angles g2 (at v01) and g3 (at v00) have closed-form cosines and sines, and their
    # sum G follows by the addition formulas, with no inverse trigonometric call.
    zz = z0 * z0
    r_x0, r_y0, r_y1 = jnp.sqrt(zz + x0 * x0), jnp.sqrt(zz + y0 * y0), jnp.sqrt(zz + y1 * y1)
    cos_g2 = safe_divide(x0 * y1, r_y1 * r_x0)
    sin_g2 = safe_divide(jnp.abs(z0) * jnp.sqrt(zz + x0 * x0 + y1 * y1), r_y1 * r_x0)
    cos_g3 = safe_divide(-x0 * y0, r_x0 * r_y0)
    sin_g3 = safe_divide(jnp.abs(z0) * jnp.sqrt(zz + x0 * x0 + y0 * y0), r_x0 * r_y0)
    cos_sum = cos_g2 * cos_g3 - sin_g2 * sin_g3
    sin_sum = sin_g2 * cos_g3 + cos_g2 * sin_g3
    b0, b1 = safe_divide(-y0, r_y0), safe_divide(y1, r_y1)
    # The spherical rectangle's area up to the arc at x = xu is u[0] * solid_angle; that arc's
    # plane makes the angle au = u[0] * solid_angle - g2 - g3 (Urena et al., eq. 7).
    partial = u[0] * solid_angle
    cos_partial, sin_partial = jnp.cos(partial), jnp.sin(partial)
    s = sin_partial * cos_sum - cos_partial * sin_sum
    c = (cos_partial * cos_sum + sin_partial * sin_sum) * b0 - b1
    # cu = sign(fu) / sqrt(fu^2 + b0^2) with fu = c / s, without dividing by s.
    cu = safe_divide(jnp.sign(c) * s, jnp.sqrt(c * c + b0 * b0 * s * s))
    bound = 1.0 - jnp.finfo(u.dtype).epsneg
    cu = jnp.clip(cu, -bound, bound)
    xu = jnp.clip(safe_divide(-cu * z0, safe_sqrt(1.0 - cu * cu)), x0, x1)
    distance, h0, h1 = _arc_heights(xu, z0, y0, y1)
    hv = h0 + u[1] * (h1 - h0)
    yv = jnp.clip(safe_divide(hv * distance, safe_sqrt(1.0 - hv * hv)), y0, y1)
    spherical = reference + xu * x_axis + yv * y_axis + depth * z_axis
    area = corner + u[0] * edge1 + u[1] * edge2
    return jnp.where(solid_angle > 0.0, spherical, area), solid_angle


def square_to_spherical_rectangle_pdf(
    x: Real[ArrayLike, "3"],
    reference: Real[ArrayLike, "3"],
    corner: Real[ArrayLike, "3"],
    edge1: Real[ArrayLike, "3"],
    edge2: Real[ArrayLike, "3"],
) -> Float[Array, ""]:
    """1 / solid angle for a point `x` of the rectangle, 0 off it or when the solid angle is 0
    (solid-angle measure at `reference`; arguments as in `square_to_spherical_rectangle`)."""
    x, reference, corner, edge1, edge2 = _points(x, reference, corner, edge1, edge2)
    x_axis, y_axis, _, x0, x1, y0, y1, z0, _ = _frame(reference, corner, edge1, edge2)
    px, py = _in_plane(x, reference, x_axis, y_axis)
    tolerance = 16.0 * jnp.finfo(x.dtype).eps * (jnp.abs(x1 - x0) + jnp.abs(y1 - y0))
    inside = (
        (px >= x0 - tolerance) & (px <= x1 + tolerance)
        & (py >= y0 - tolerance) & (py <= y1 + tolerance)
    )  # fmt: skip
    solid_angle = _solid_angle(x0, x1, y0, y1, z0)
    return jnp.where(inside, safe_divide(jnp.ones_like(solid_angle), solid_angle), 0.0)


def spherical_rectangle_to_square(
    x: Real[ArrayLike, "3"],
    reference: Real[ArrayLike, "3"],
    corner: Real[ArrayLike, "3"],
    edge1: Real[ArrayLike, "3"],
    edge2: Real[ArrayLike, "3"],
) -> Float[Array, "2"]:
    """Inverse of `square_to_spherical_rectangle` for a point `x` of the rectangle, shape (2,):
    u[0] the solid angle of the part with smaller x over the whole, u[1] from the arc's height."""
    x, reference, corner, edge1, edge2 = _points(x, reference, corner, edge1, edge2)
    x_axis, y_axis, _, x0, x1, y0, y1, z0, _ = _frame(reference, corner, edge1, edge2)
    px, py = _in_plane(x, reference, x_axis, y_axis)
    xu, yv = jnp.clip(px, x0, x1), jnp.clip(py, y0, y1)
    solid_angle = _solid_angle(x0, x1, y0, y1, z0)
    first = safe_divide(_solid_angle(x0, xu, y0, y1, z0), solid_angle)
    z0 = jnp.where(solid_angle > 0.0, z0, -1.0)
    distance, h0, h1 = _arc_heights(xu, z0, y0, y1)
    hv = yv / jnp.sqrt(distance * distance + yv * yv)
    second = safe_divide(hv - h0, h1 - h0)
    return jnp.clip(jnp.stack([first, second]), 0.0, 1.0)
