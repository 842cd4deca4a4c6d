"""Warps to flat domains: boxes, the unit disk, triangles, parallelograms and the normal plane."""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Real

from ._common import as_float, azimuth_to_unit, check_shape, like, safe_divide, safe_sqrt

_QUARTER_PI = jnp.pi / 4.0


# --- Boxes -------------------------------------------------------------------------------------


def _box_arguments(x: ArrayLike, low: ArrayLike, high: ArrayLike) -> tuple[Array, Array, Array]:
    x = as_float(x)
    low, high = like(low, x), like(high, x)
    if x.ndim != 1:
        raise ValueError(f"expected a single point of shape (d,), got shape {x.shape}.")
    check_shape("low", low, x.shape)
    check_shape("high", high, x.shape)
    return x, low, high


def square_to_box(
    u: Real[ArrayLike, " d"], low: Real[ArrayLike, " d"], high: Real[ArrayLike, " d"]
) -> Float[Array, " d"]:
    """Uniform point in the axis-aligned box [low, high]: `u[i]` drives coordinate i linearly.

    Args:
        u: uniforms, shape (d,).
        low: lower corner of the box, shape (d,).
        high: upper corner of the box, shape (d,).

    Returns:
        Point of shape (d,); density `square_to_box_pdf` (Lebesgue measure on R^d).
    """
    u, low, high = _box_arguments(u, low, high)
    return low + u * (high - low)


def square_to_box_pdf(
    x: Real[ArrayLike, " d"], low: Real[ArrayLike, " d"], high: Real[ArrayLike, " d"]
) -> Float[Array, ""]:
    """1 / volume inside the closed box, 0 outside (Lebesgue measure on R^d).

    A degenerate box (zero volume) has pdf 0 everywhere, so estimators contribute 0.
    """
    x, low, high = _box_arguments(x, low, high)
    volume = jnp.prod(high - low)
    inside = jnp.all((x >= low) & (x <= high)) & (volume > 0.0)
    return jnp.where(inside, safe_divide(jnp.ones_like(volume), volume), 0.0)


def box_to_square(
    x: Real[ArrayLike, " d"], low: Real[ArrayLike, " d"], high: Real[ArrayLike, " d"]
) -> Float[Array, " d"]:
    """Inverse of `square_to_box`: (x - low) / (high - low), shape (d,) (0 on degenerate axes)."""
    x, low, high = _box_arguments(x, low, high)
    return safe_divide(x - low, high - low)


# --- Unit disk ---------------------------------------------------------------------------------


def _disk_pdf(p: Array) -> Array:
    # A sample on the rim (u = 1) can land an ulp outside; count it as inside.
    inside = p[0] * p[0] + p[1] * p[1] <= 1.0 + 4.0 * jnp.finfo(p.dtype).eps
    return jnp.where(inside, 1.0 / jnp.pi, 0.0).astype(p.dtype)


def square_to_uniform_disk(u: Real[ArrayLike, "2"]) -> Float[Array, "2"]:
    """Uniform point on the unit disk by polar mapping: `u[0]` sets the radius sqrt(u[0]),
    `u[1]` the angle 2 pi u[1].

    Args:
        u: uniforms, shape (2,).

    Returns:
        Point of shape (2,); density `square_to_uniform_disk_pdf` (area measure).
    """
    u = as_float(u)
    check_shape("u", u, (2,))
    radius = safe_sqrt(u[0])
    phi = 2.0 * jnp.pi * u[1]
    return jnp.stack([radius * jnp.cos(phi), radius * jnp.sin(phi)])


def square_to_uniform_disk_pdf(p: Real[ArrayLike, "2"]) -> Float[Array, ""]:
    """1 / pi inside the unit disk, 0 outside (area measure). `p` has shape (2,)."""
    p = as_float(p)
    check_shape("p", p, (2,))
    return _disk_pdf(p)


def uniform_disk_to_square(p: Real[ArrayLike, "2"]) -> Float[Array, "2"]:
    """Inverse of `square_to_uniform_disk`: (r^2, angle / 2 pi) in [0, 1]^2, shape (2,)."""
    p = as_float(p)
    check_shape("p", p, (2,))
    return jnp.stack([jnp.minimum(p[0] * p[0] + p[1] * p[1], 1.0), azimuth_to_unit(p[0], p[1])])


def square_to_uniform_disk_concentric(u: Real[ArrayLike, "2"]) -> Float[Array, "2"]:
    """Uniform point on the unit disk by Shirley and Chiu's concentric map (low distortion).

    Square rings map to circles, so both coordinates act together: `u[0]` drives x and
    `u[1]` drives y, roughly, and stratification of the square is preserved.

    Args:
        u: uniforms, shape (2,).

    Returns:
        Point of shape (2,); density `square_to_uniform_disk_concentric_pdf` (area measure).
    """
    u = as_float(u)
    check_shape("u", u, (2,))
    a, b = 2.0 * u[0] - 1.0, 2.0 * u[1] - 1.0
    a_dominates = jnp.abs(a) > jnp.abs(b)
    radius = jnp.where(a_dominates, a, b)
    phi = jnp.where(
        a_dominates,
        _QUARTER_PI * safe_divide(b, a),
        0.5 * jnp.pi - _QUARTER_PI * safe_divide(a, b),
    )
    return jnp.stack([radius * jnp.cos(phi), radius * jnp.sin(phi)])


def square_to_uniform_disk_concentric_pdf(p: Real[ArrayLike, "2"]) -> Float[Array, ""]:
    """1 / pi inside the unit disk, 0 outside (area measure). `p` has shape (2,)."""
    return square_to_uniform_disk_pdf(p)


def uniform_disk_concentric_to_square(p: Real[ArrayLike, "2"]) -> Float[Array, "2"]:
    """Inverse of `square_to_uniform_disk_concentric`, shape (2,) in [0, 1]^2."""
    p = as_float(p)
    check_shape("p", p, (2,))
    radius = jnp.sqrt(p[0] * p[0] + p[1] * p[1])
    phi = jnp.arctan2(p[1], p[0])
    phi = jnp.where(phi < -_QUARTER_PI, phi + 2.0 * jnp.pi, phi)
    scale = radius / _QUARTER_PI
    # Four sectors: right, top, left, bottom of the square.
    right = phi < _QUARTER_PI
    top = (phi >= _QUARTER_PI) & (phi < 3.0 * _QUARTER_PI)
    left = (phi >= 3.0 * _QUARTER_PI) & (phi < 5.0 * _QUARTER_PI)
    a = jnp.where(
        right,
        radius,
        jnp.where(
            top,
            -(phi - 0.5 * jnp.pi) * scale,
            jnp.where(left, -radius, (phi - 1.5 * jnp.pi) * scale),
        ),
    )
    b = jnp.where(
        right,
        phi * scale,
        jnp.where(top, radius, jnp.where(left, -(phi - jnp.pi) * scale, -radius)),
    )
    return jnp.clip(0.5 * (jnp.stack([a, b]) + 1.0), 0.0, 1.0)


# --- Triangles ---------------------------------------------------------------------------------


def square_to_uniform_triangle(u: Real[ArrayLike, "2"]) -> Float[Array, "2"]:
    """Uniform barycentric coordinates (b0, b1) on the unit right triangle b0, b1 >= 0,
    b0 + b1 <= 1. `u[0]` sets the distance from vertex 0 (b0 = 1 - sqrt(u[0])), `u[1]` the
    split between the other two vertices (b1 = u[1] sqrt(u[0])).

    Args:
        u: uniforms, shape (2,).

    Returns:
        Barycentrics of shape (2,); density `square_to_uniform_triangle_pdf` (area measure).
    """
    u = as_float(u)
    check_shape("u", u, (2,))
    root = safe_sqrt(u[0])
    first = 1.0 - root
    second = jnp.minimum(u[1] * root, 1.0 - first)
    return jnp.stack([first, second])


def square_to_uniform_triangle_pdf(b: Real[ArrayLike, "2"]) -> Float[Array, ""]:
    """2 (one over the area of the unit right triangle) inside it, 0 outside (area measure)."""
    b = as_float(b)
    check_shape("b", b, (2,))
    inside = (b[0] >= 0.0) & (b[1] >= 0.0) & (b[0] + b[1] <= 1.0)
    return jnp.where(inside, 2.0, 0.0).astype(b.dtype)


def uniform_triangle_to_square(b: Real[ArrayLike, "2"]) -> Float[Array, "2"]:
    """Inverse of `square_to_uniform_triangle`: ((1 - b0)^2, b1 / (1 - b0)), shape (2,)."""
    b = as_float(b)
    check_shape("b", b, (2,))
    rest = 1.0 - b[0]
    return jnp.clip(jnp.stack([rest * rest, safe_divide(b[1], rest)]), 0.0, 1.0)


def _vertex_arguments(x: ArrayLike, *vertices: ArrayLike) -> tuple[Array, ...]:
    x = as_float(x)
    vertices = tuple(like(vertex, x) for vertex in vertices)
    dimension = vertices[0].shape
    if dimension not in ((2,), (3,)):
        raise ValueError(f"points must have shape (2,) or (3,), got {dimension}.")
    for vertex in vertices:
        check_shape("every point", vertex, dimension)
    return (x, *vertices)


def _cross_2d(first: Array, second: Array) -> Array:
    return first[0] * second[1] - first[1] * second[0]


def _plane_coordinates(
    x: Array, origin: Array, edge0: Array, edge1: Array
) -> tuple[Array, Array, Array, Array]:
    """Coordinates (c0, c1) with x ~ origin + c0 edge0 + c1 edge1, the area |edge0 x edge1|, and
    whether x lies in the plane with coordinates in range up to rounding (tolerances (t0, t1))."""
    offset = x - origin
    epsilon = jnp.finfo(x.dtype).eps
    scale = jnp.max(jnp.abs(origin)) + jnp.max(jnp.abs(edge0)) + jnp.max(jnp.abs(edge1))
    length_tolerance = 64.0 * epsilon * scale
    if x.shape == (2,):
        cross = _cross_2d(edge0, edge1)
        area = jnp.abs(cross)
        first = safe_divide(_cross_2d(offset, edge1), cross)
        second = safe_divide(_cross_2d(edge0, offset), cross)
        in_plane = jnp.asarray(True)
    else:
        normal = jnp.cross(edge0, edge1)
        area_squared = jnp.dot(normal, normal)
        area = safe_sqrt(area_squared)
        first = safe_divide(jnp.dot(jnp.cross(offset, edge1), normal), area_squared)
        second = safe_divide(jnp.dot(jnp.cross(edge0, offset), normal), area_squared)
        in_plane = jnp.abs(jnp.dot(offset, normal)) <= length_tolerance * area
    # Rounding of x along the other edge's height: tolerance / height = tolerance * |edge| / area.
    tolerance0 = safe_divide(length_tolerance * jnp.linalg.norm(edge1), area)
    tolerance1 = safe_divide(length_tolerance * jnp.linalg.norm(edge0), area)
    return jnp.stack([first, second]), area, in_plane, jnp.stack([tolerance0, tolerance1])


def square_to_triangle(
    u: Real[ArrayLike, "2"],
    p0: Real[ArrayLike, " d"],
    p1: Real[ArrayLike, " d"],
    p2: Real[ArrayLike, " d"],
) -> Float[Array, " d"]:
    """Uniform point on the triangle (p0, p1, p2) in 2-D or 3-D, via `square_to_uniform_triangle`:
    `u[0]` sets the distance from p0, `u[1]` the split between p1 and p2.

    Args:
        u: uniforms, shape (2,).
        p0: first vertex, shape (d,) with d = 2 or 3.
        p1: second vertex, shape (d,).
        p2: third vertex, shape (d,).

    Returns:
        Point of shape (d,); density `square_to_triangle_pdf` (area measure).
    """
    u, p0, p1, p2 = _vertex_arguments(u, p0, p1, p2)
    check_shape("u", u, (2,))
    b = square_to_uniform_triangle(u)
    return b[0] * p0 + b[1] * p1 + jnp.maximum(1.0 - b[0] - b[1], 0.0) * p2


def square_to_triangle_pdf(
    x: Real[ArrayLike, " d"],
    p0: Real[ArrayLike, " d"],
    p1: Real[ArrayLike, " d"],
    p2: Real[ArrayLike, " d"],
) -> Float[Array, ""]:
    """1 / area on the triangle (p0, p1, p2), 0 off it (area measure).

    Points are accepted up to a rounding tolerance of 64 eps times the size of the coordinates.
    A degenerate triangle (area 0) has pdf 0 everywhere, so an estimator dividing by it
    contributes 0 (through the double-where guard) instead of inf or NaN.
    """
    x, p0, p1, p2 = _vertex_arguments(x, p0, p1, p2)
    coordinates, parallelogram_area, in_plane, tolerance = _plane_coordinates(
        x, p0, p1 - p0, p2 - p0
    )
    area = 0.5 * parallelogram_area
    inside = (
        in_plane
        & jnp.all(coordinates >= -tolerance)
        & (coordinates[0] + coordinates[1] <= 1.0 + tolerance[0] + tolerance[1])
        & (area > 0.0)
    )
    return jnp.where(inside, safe_divide(jnp.ones_like(area), area), 0.0)


def triangle_to_square(
    x: Real[ArrayLike, " d"],
    p0: Real[ArrayLike, " d"],
    p1: Real[ArrayLike, " d"],
    p2: Real[ArrayLike, " d"],
) -> Float[Array, "2"]:
    """Inverse of `square_to_triangle` for points on the triangle, shape (2,) in [0, 1]^2."""
    x, p0, p1, p2 = _vertex_arguments(x, p0, p1, p2)
    coordinates, _, _, _ = _plane_coordinates(x, p0, p1 - p0, p2 - p0)
    b = jnp.stack([1.0 - coordinates[0] - coordinates[1], coordinates[0]])
    return uniform_triangle_to_square(jnp.clip(b, 0.0, 1.0))


# --- Parallelograms ----------------------------------------------------------------------------


def square_to_parallelogram(
    u: Real[ArrayLike, "2"],
    origin: Real[ArrayLike, " d"],
    edge0: Real[ArrayLike, " d"],
    edge1: Real[ArrayLike, " d"],
) -> Float[Array, " d"]:
    """Uniform point origin + u[0] edge0 + u[1] edge1 on a parallelogram (a rectangle when the
    edges are orthogonal), in 2-D or 3-D.

    Args:
        u: uniforms, shape (2,).
        origin: the corner, shape (d,) with d = 2 or 3.
        edge0: the edge driven by u[0], shape (d,).
        edge1: the edge driven by u[1], shape (d,).

    Returns:
        Point of shape (d,); density `square_to_parallelogram_pdf` (area measure).
    """
    u, origin, edge0, edge1 = _vertex_arguments(u, origin, edge0, edge1)
    check_shape("u", u, (2,))
    return origin + u[0] * edge0 + u[1] * edge1


def square_to_parallelogram_pdf(
    x: Real[ArrayLike, " d"],
    origin: Real[ArrayLike, " d"],
    edge0: Real[ArrayLike, " d"],
    edge1: Real[ArrayLike, " d"],
) -> Float[Array, ""]:
    """1 / area (area = |edge0 x edge1|) on the parallelogram, 0 off it (area measure).

    Same rounding tolerance and degenerate-case rule (pdf 0) as `square_to_triangle_pdf`.
    """
    x, origin, edge0, edge1 = _vertex_arguments(x, origin, edge0, edge1)
    coordinates, area, in_plane, tolerance = _plane_coordinates(x, origin, edge0, edge1)
    inside = (
        in_plane
        & jnp.all(coordinates >= -tolerance)
        & jnp.all(coordinates <= 1.0 + tolerance)
        & (area > 0.0)
    )
    return jnp.where(inside, safe_divide(jnp.ones_like(area), area), 0.0)


def parallelogram_to_square(
    x: Real[ArrayLike, " d"],
    origin: Real[ArrayLike, " d"],
    edge0: Real[ArrayLike, " d"],
    edge1: Real[ArrayLike, " d"],
) -> Float[Array, "2"]:
    """Inverse of `square_to_parallelogram`: the edge coordinates of x, shape (2,) in [0, 1]^2."""
    x, origin, edge0, edge1 = _vertex_arguments(x, origin, edge0, edge1)
    coordinates, _, _, _ = _plane_coordinates(x, origin, edge0, edge1)
    return jnp.clip(coordinates, 0.0, 1.0)


# --- The normal plane --------------------------------------------------------------------------


def square_to_std_normal(u: Real[ArrayLike, "2"]) -> Float[Array, "2"]:
    """Two independent standard normal variates by the Box-Muller transform.

    `u[0]` sets the radius sqrt(-2 log(1 - u[0])), `u[1]` the angle 2 pi u[1]. `u[0]` is clamped
    to at most 1 - eps / 2, so `u[0] = 1` gives a finite radius (5.77 in float32).

    Args:
        u: uniforms, shape (2,).

    Returns:
        Point of shape (2,); density `square_to_std_normal_pdf` (Lebesgue measure on R^2).
    """
    u = as_float(u)
    check_shape("u", u, (2,))
    half_epsilon = jnp.finfo(u.dtype).eps / 2.0
    radius = safe_sqrt(-2.0 * jnp.log1p(-jnp.minimum(u[0], 1.0 - half_epsilon)))
    phi = 2.0 * jnp.pi * u[1]
    return jnp.stack([radius * jnp.cos(phi), radius * jnp.sin(phi)])


def square_to_std_normal_pdf(x: Real[ArrayLike, "2"]) -> Float[Array, ""]:
    """exp(-|x|^2 / 2) / (2 pi), the standard bivariate normal density (Lebesgue on R^2)."""
    x = as_float(x)
    check_shape("x", x, (2,))
    return jnp.exp(-0.5 * (x[0] * x[0] + x[1] * x[1])) / (2.0 * jnp.pi)


def std_normal_to_square(x: Real[ArrayLike, "2"]) -> Float[Array, "2"]:
    """Inverse of `square_to_std_normal`: (1 - exp(-|x|^2 / 2), angle / 2 pi), shape (2,)."""
    x = as_float(x)
    check_shape("x", x, (2,))
    return jnp.stack([-jnp.expm1(-0.5 * (x[0] * x[0] + x[1] * x[1])), azimuth_to_unit(x[0], x[1])])
