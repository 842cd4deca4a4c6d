"""Shapes, transforms and ray–shape intersection (one ray against every primitive of a group).

Shapes are groups of primitives of one type with a leading primitive axis: `Parallelograms`,
`Triangles`, `Spheres`. Intersection routines take one ray and return, per primitive, the ray
parameter `t` (inf where missed) and the surface coordinates; batch rays with `jax.vmap`.

Ray-origin offset. Mitsuba 3 (`Interaction::offset_p`) moves a spawned ray's origin along the
geometric normal, to the side the ray leaves on, by `(1 + max_i |p_i|) * RayEpsilon`, with
`RayEpsilon = 1500 * 2^-(mantissa bits + 1)`: about 8.9e-5 in float32 and 1.7e-13 in float64;
shadow rays end at `(1 - ShadowEpsilon)` of the segment with `ShadowEpsilon = 10 * RayEpsilon`.
PBRT-v4 (`OffsetRayOrigin`) instead carries a conservative per-intersection error bound `pError`
(from running error analysis of each intersection routine), offsets by `dot(|n|, pError)` along
the normal and rounds the result one ulp away from the surface. PBRT's rule is tighter, but it
needs every intersection routine to propagate error bounds and needs `nextafter`, whereas the
offset here must be a cheap, branch-free function of (position, normal, direction) that works
for any shape, in both precisions, and under `vmap`. We take Mitsuba's rule: the absolute
rounding error of a computed hit point grows like `eps * |p|` (plus an O(eps) floor near the
origin, hence the `1 +`), and 1500 ulps leave a wide margin for the few dozen ulps the
intersection routines below lose (hit points are recomputed from surface coordinates, and sphere
hits are reprojected onto the sphere, as PBRT does, so their error stays a few ulps).
"""

import math
from collections.abc import Sequence
from typing import TypeAlias

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

# Host-side constructors also accept (nested) Python sequences such as [0.0, 1.0, 0.0].
ArrayOrSequence: TypeAlias = ArrayLike | Sequence

# Multiples of the unit roundoff 2^-(p+1) (Mitsuba's `math::Epsilon`), see the module docstring.
RAY_EPSILON_ULPS = 1500.0
SHADOW_EPSILON_ULPS = 10.0 * RAY_EPSILON_ULPS


def ray_epsilon(dtype) -> float:
    """Mitsuba's `RayEpsilon` for `dtype`: 1500 * 2^-24 (float32) or 1500 * 2^-53 (float64)."""
    return RAY_EPSILON_ULPS * float(jnp.finfo(dtype).eps) / 2.0


def shadow_epsilon(dtype) -> float:
    """Mitsuba's `ShadowEpsilon = 10 * RayEpsilon`: shadow rays stop at `1 - it` of a segment."""
    return SHADOW_EPSILON_ULPS * float(jnp.finfo(dtype).eps) / 2.0


def _float(value: ArrayOrSequence, name: str, shape: tuple[int | None, ...]) -> Array:
    array = jnp.asarray(value)
    if not jnp.issubdtype(array.dtype, jnp.floating):
        array = array.astype(jnp.zeros(()).dtype)
    if array.ndim != len(shape) or any(
        want is not None and have != want for have, want in zip(array.shape, shape)
    ):
        raise ValueError(f"{name} must have shape {shape} (None: any size), got {array.shape}.")
    return array


class Hit(eqx.Module):
    """The closest intersection of one ray with a scene.

    Attributes:
        t: ray parameter of the hit (`origin + t * direction`), shape `()`; inf on a miss.
        position: hit point, shape `(3,)` (zeros on a miss).
        normal: unit geometric normal facing the outside of the shape (a parallelogram's
            `cross(edge1, edge2)` side, a triangle's `cross(v1 - v0, v2 - v0)` side, away from a
            sphere's centre), shape `(3,)`, whichever side the ray came from; +z on a miss.
        primitive: global primitive index, int32 `()` (parallelograms first, then triangles,
            then spheres); -1 on a miss.
        valid: bool `()`, False when nothing was hit.
    """

    t: Float[Array, ""]
    position: Float[Array, "3"]
    normal: Float[Array, "3"]
    primitive: Int[Array, ""]
    valid: Bool[Array, ""]


class Parallelograms(eqx.Module):
    """Parallelograms `origin + a * edge1 + b * edge2`, `a, b` in [0, 1] (two-sided for rays).

    The geometric normal is `normalize(cross(edge1, edge2))`; the area is `|cross(edge1, edge2)|`.

    Attributes:
        origin: corners, shape `(num_parallelograms, 3)`.
        edge1: first edges, shape `(num_parallelograms, 3)`.
        edge2: second edges, shape `(num_parallelograms, 3)`.
    """

    origin: Float[Array, "num 3"]
    edge1: Float[Array, "num 3"]
    edge2: Float[Array, "num 3"]

    def __init__(self, origin: ArrayOrSequence, edge1: ArrayOrSequence, edge2: ArrayOrSequence):
        self.origin = _float(origin, "origin", (None, 3))
        self.edge1 = _float(edge1, "edge1", self.origin.shape).astype(self.origin.dtype)
        self.edge2 = _float(edge2, "edge2", self.origin.shape).astype(self.origin.dtype)

    @property
    def num_primitives(self) -> int:
        """Number of parallelograms (static)."""
        return self.origin.shape[0]

    def intersect(self, origin: Float[Array, "3"], direction: Float[Array, "3"]):
        """Intersects one ray with every parallelogram.

        The ray meets each parallelogram's plane at `t`; `(a, b)` of the hit point come from
        the dual basis of the edges (`parallelogram_intersect`), so `origin + t direction =
        self.origin + a edge1 + b edge2`.

        Returns:
            `(t, coordinates)`: `t` of shape `(num,)` (inf where the ray misses: parallel ray,
            `t <= 0`, or `(a, b)` outside [0, 1]^2) and the surface coordinates `(num, 2)`.
        """
        return parallelogram_intersect(self.origin, self.edge1, self.edge2, origin, direction)

    def surface(self, index: Int[Array, ""], coordinates: Float[Array, "2"]):
        """Point `(3,)` and unit normal `(3,)` of parallelogram `index` at coordinates `(a, b)`."""
        origin, edge1, edge2 = self.origin[index], self.edge1[index], self.edge2[index]
        position = origin + coordinates[0] * edge1 + coordinates[1] * edge2
        # The normals of all primitives do not depend on the ray: computed once, then indexed.
        return position, _normalize(jnp.cross(self.edge1, self.edge2))[index]


class Triangles(eqx.Module):
    """Triangles with vertices `v0, v1, v2`, shape `(num_triangles, 3)` each (two-sided for rays).

    The geometric normal is `normalize(cross(v1 - v0, v2 - v0))` (counter-clockwise winding).
    """

    v0: Float[Array, "num 3"]
    v1: Float[Array, "num 3"]
    v2: Float[Array, "num 3"]

    def __init__(self, v0: ArrayOrSequence, v1: ArrayOrSequence, v2: ArrayOrSequence):
        self.v0 = _float(v0, "v0", (None, 3))
        self.v1 = _float(v1, "v1", self.v0.shape).astype(self.v0.dtype)
        self.v2 = _float(v2, "v2", self.v0.shape).astype(self.v0.dtype)

    @property
    def num_primitives(self) -> int:
        """Number of triangles (static)."""
        return self.v0.shape[0]

    def intersect(self, origin: Float[Array, "3"], direction: Float[Array, "3"]):
        """Intersects one ray with every triangle (Möller–Trumbore).

        Returns:
            `(t, coordinates)`: `t` of shape `(num,)` (inf where missed) and the barycentric
            coordinates `(b1, b2)` of `v1`, `v2`, shape `(num, 2)`.
        """
        return planar_intersect(
            self.v0, self.v1 - self.v0, self.v2 - self.v0, origin, direction, triangle=True
        )

    def surface(self, index: Int[Array, ""], coordinates: Float[Array, "2"]):
        """Point `(3,)` and unit normal `(3,)` of triangle `index` at barycentrics `(b1, b2)`."""
        v0, v1, v2 = self.v0[index], self.v1[index], self.v2[index]
        b1, b2 = coordinates[0], coordinates[1]
        position = (1.0 - b1 - b2) * v0 + b1 * v1 + b2 * v2
        return position, _normalize(jnp.cross(self.v1 - self.v0, self.v2 - self.v0))[index]


class Spheres(eqx.Module):
    """Spheres with `center` `(num_spheres, 3)` and `radius` `(num_spheres,)`; normals point out."""

    center: Float[Array, "num 3"]
    radius: Float[Array, " num"]

    def __init__(self, center: ArrayOrSequence, radius: ArrayOrSequence):
        self.center = _float(center, "center", (None, 3))
        self.radius = _float(radius, "radius", (self.center.shape[0],)).astype(self.center.dtype)

    @property
    def num_primitives(self) -> int:
        """Number of spheres (static)."""
        return self.center.shape[0]

    def intersect(self, origin: Float[Array, "3"], direction: Float[Array, "3"]):
        """Intersects one ray with every sphere; from inside, the exit point is the hit.

        Uses the cancellation-free discriminant `r^2 - |f - (f.d) d|^2` (Haines et al., Ray
        Tracing Gems ch. 7) and the stable quadratic roots `c/q`, `q/a`.

        Returns:
            `(t, coordinates)`: the nearest `t > 0` per sphere, shape `(num,)` (inf where missed),
            and placeholder coordinates `(num, 2)` (zeros; the hit point is recomputed).
        """
        t = sphere_intersect(self.center, self.radius, origin, direction)
        return t, jnp.zeros((self.num_primitives, 2), t.dtype)

    def surface_from_ray(self, index, origin, direction, t):
        """Hit point `(3,)` reprojected onto sphere `index` (as in PBRT) and its outward normal."""
        center, radius = self.center[index], self.radius[index]
        local = origin + t * direction - center
        norm = jnp.linalg.norm(local)
        safe_norm = jnp.where(norm > 0.0, norm, 1.0)
        normal = jnp.where(norm > 0.0, local / safe_norm, jnp.array([0.0, 0.0, 1.0], local.dtype))
        return center + radius * normal, normal


def sphere_intersect(center, radius, origin, direction):
    """Ray parameter `(num,)` of the first hit with each sphere (`center` `(num, 3)`, `radius`
    `(num,)`) for the ray `origin + t direction` (`(3,)` each, any length of `direction`); from
    inside, the exit point. inf where missed.

    The cancellation-free discriminant `r^2 - |f - (f.d) d|^2` (Haines et al., Ray Tracing Gems
    ch. 7) and the stable quadratic roots `c/q`, `q/a`.
    """
    offset = origin[None, :] - center  # (num, 3)
    a = jnp.dot(direction, direction)
    safe_a = jnp.where(a > 0.0, a, 1.0)
    b = -(offset @ direction)  # (num,), equals -dot(f, d)
    closest = offset + (b / safe_a)[:, None] * direction[None, :]
    discriminant = a * (radius**2 - jnp.sum(closest**2, axis=-1))
    c = jnp.sum(offset**2, axis=-1) - radius**2
    real = (discriminant >= 0.0) & (a > 0.0)
    root = jnp.sqrt(jnp.where(real, discriminant, 0.0))
    q = b + jnp.where(b >= 0.0, root, -root)
    safe_q = jnp.where(q != 0.0, q, 1.0)
    t_first = jnp.where(q != 0.0, c / safe_q, 0.0)
    t_second = q / safe_a
    near = jnp.minimum(t_first, t_second)
    far = jnp.maximum(t_first, t_second)
    t = jnp.where(near > 0.0, near, far)
    t = jnp.where(real & (t > 0.0), t, jnp.inf)
    return t


def _normalize(v: Array) -> Array:
    norm = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return jnp.where(norm > 0.0, v / jnp.where(norm > 0.0, norm, 1.0), 0.0)


def planar_intersect(corner, edge1, edge2, origin, direction, *, triangle):
    """Möller–Trumbore against `num` triangles (or parallelograms) `corner + a edge1 + b edge2`.

    Shapes `(num, 3)` for the primitives, `(3,)` for the ray. Returns the ray parameter `t`
    `(num,)` (inf on a miss or for `t <= 0`; either side counts) and the coordinates `(a, b)`
    `(num, 2)`; `triangle` asks for `a + b <= 1` instead of `a, b <= 1`.
    """
    # Component by component rather than with `jnp.cross` / `jnp.sum(..., axis=-1)` on
    # `(num, 3)` arrays: the same arithmetic (cross products `a1 b2 - a2 b1`, ..., dot products
    # summed x, y, z in order), but batched over rays it is elementwise work on `(rays, num)`
    # arrays instead of stacks and slices along a minor axis of length 3, which XLA:CPU turns
    # into scalarised strided loops that take LLVM seconds to optimise.
    dx, dy, dz = direction[0], direction[1], direction[2]
    e1x, e1y, e1z = edge1[:, 0], edge1[:, 1], edge1[:, 2]
    e2x, e2y, e2z = edge2[:, 0], edge2[:, 1], edge2[:, 2]
    px = dy * e2z - dz * e2y  # pvec = cross(direction, edge2)
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    determinant = e1x * px + e1y * py + e1z * pz
    nonzero = determinant != 0.0
    inverse = jnp.where(nonzero, 1.0 / jnp.where(nonzero, determinant, 1.0), 0.0)
    tx, ty, tz = origin[0] - corner[:, 0], origin[1] - corner[:, 1], origin[2] - corner[:, 2]
    a = (tx * px + ty * py + tz * pz) * inverse
    qx = ty * e1z - tz * e1y  # qvec = cross(tvec, edge1)
    qy = tz * e1x - tx * e1z
    qz = tx * e1y - ty * e1x
    b = (qx * dx + qy * dy + qz * dz) * inverse
    t = (e2x * qx + e2y * qy + e2z * qz) * inverse
    inside = (a >= 0.0) & (b >= 0.0)
    inside &= (a + b <= 1.0) if triangle else ((a <= 1.0) & (b <= 1.0))
    valid = nonzero & inside & (t > 0.0)
    return jnp.where(valid, t, jnp.inf), jnp.stack([a, b], axis=-1)


def parallelogram_intersect(corner, edge1, edge2, origin, direction):
    """One ray against `num` parallelograms `corner + a edge1 + b edge2`, `a, b` in [0, 1].

    Shapes `(num, 3)` for the primitives, `(3,)` for the ray. `t = n·(corner - origin) / n·d`
    with `n = edge1 × edge2`, then `(a, b)` of the hit point from the edges' dual basis
    (`(edge2 × n) / |n|²`, `(n × edge1) / |n|²`; ray-independent, so computed once per batch).
    Returns `t` `(num,)` (inf on a miss, a parallel ray or `t <= 0`; either side counts) and
    `(a, b)` `(num, 2)`. About two thirds of Möller–Trumbore's arithmetic per pair; on the
    Cornell box path tracer 1.1-1.2x the paths/s (interleaved runs, same image to 1e-7).
    """
    n = jnp.cross(edge1, edge2)
    inverse_area2 = 1.0 / jnp.sum(n * n, axis=-1)
    dual1 = jnp.cross(edge2, n) * inverse_area2[:, None]
    dual2 = jnp.cross(n, edge1) * inverse_area2[:, None]
    nx, ny, nz = n[:, 0], n[:, 1], n[:, 2]
    dx, dy, dz = direction[0], direction[1], direction[2]
    tx, ty, tz = corner[:, 0] - origin[0], corner[:, 1] - origin[1], corner[:, 2] - origin[2]
    denominator = nx * dx + ny * dy + nz * dz
    nonzero = denominator != 0.0
    t = (nx * tx + ny * ty + nz * tz) / jnp.where(nonzero, denominator, 1.0)
    rx, ry, rz = t * dx - tx, t * dy - ty, t * dz - tz
    a = rx * dual1[:, 0] + ry * dual1[:, 1] + rz * dual1[:, 2]
    b = rx * dual2[:, 0] + ry * dual2[:, 1] + rz * dual2[:, 2]
    valid = nonzero & (a >= 0.0) & (b >= 0.0) & (a <= 1.0) & (b <= 1.0) & (t > 0.0)
    return jnp.where(valid, t, jnp.inf), jnp.stack([a, b], axis=-1)


Shape = Parallelograms | Triangles | Spheres


def closest_in_groups(
    groups: tuple[Shape | None, ...],
    origin: Float[Array, "3"],
    direction: Float[Array, "3"],
    t_max: Float[ArrayLike, ""] = jnp.inf,
) -> Hit:
    """Closest hit with `0 < t < t_max` over the present groups (absent ones generate no code).

    Args:
        groups: `(parallelograms, triangles, spheres)`, each a shape group or None.
        origin: the ray's origin, shape `(3,)`.
        direction: the ray's direction, shape `(3,)` (need not be unit length; `t` is
            measured in multiples of it).
        t_max: hits at `t >= t_max` are ignored, shape `()`.

    Returns:
        The `Hit`; primitives are numbered across the groups in the given order.
    """
    origin = _float(origin, "origin", (3,))
    direction = _float(direction, "direction", (3,)).astype(origin.dtype)
    t_max = jnp.asarray(t_max, origin.dtype)
    dtype = origin.dtype
    best_t = jnp.asarray(jnp.inf, dtype)
    best_position = jnp.zeros(3, dtype)
    best_normal = jnp.array([0.0, 0.0, 1.0], dtype)
    best_primitive = jnp.asarray(-1, jnp.int32)
    first = 0
    for group in groups:
        if group is None:
            continue
        with jax.named_scope(f"intersect_{type(group).__name__}"):
            t, coordinates = group.intersect(origin, direction)
            t = jnp.where(t < t_max, t, jnp.inf).astype(dtype)
            index = jnp.argmin(t).astype(jnp.int32)
            group_t = t[index]
            if isinstance(group, Spheres):
                position, normal = group.surface_from_ray(index, origin, direction, group_t)
            else:
                position, normal = group.surface(index, coordinates[index])
            closer = group_t < best_t
            best_t = jnp.where(closer, group_t, best_t)
            best_position = jnp.where(closer, position.astype(dtype), best_position)
            best_normal = jnp.where(closer, normal.astype(dtype), best_normal)
            best_primitive = jnp.where(closer, index + first, best_primitive)
        first += group.num_primitives
    valid = jnp.isfinite(best_t)
    return Hit(
        t=best_t,
        position=jnp.where(valid, best_position, 0.0),
        normal=jnp.where(valid, best_normal, jnp.array([0.0, 0.0, 1.0], dtype)),
        primitive=jnp.where(valid, best_primitive, -1).astype(jnp.int32),
        valid=valid,
    )


def any_in_groups(
    groups: tuple[Shape | None, ...],
    origin: Float[Array, "3"],
    direction: Float[Array, "3"],
    t_max: Float[ArrayLike, ""],
) -> Bool[Array, ""]:
    """True when the ray hits any present group's primitive with `0 < t < t_max`, shape `()`."""
    origin = _float(origin, "origin", (3,))
    direction = _float(direction, "direction", (3,)).astype(origin.dtype)
    t_max = jnp.asarray(t_max, origin.dtype)
    hit = jnp.asarray(False)
    for group in groups:
        if group is None:
            continue
        with jax.named_scope(f"occlude_{type(group).__name__}"):
            t, _ = group.intersect(origin, direction)
            hit = hit | jnp.any(t < t_max)
    return hit


def offset_origin(
    position: Float[ArrayLike, "3"],
    normal: Float[ArrayLike, "3"],
    direction: Float[ArrayLike, "3"],
) -> Float[Array, "3"]:
    """Origin for a ray leaving a surface point, moved off the surface (Mitsuba's `offset_p`).

    `position + sign(dot(normal, direction)) * (1 + max_i |position_i|) * RAY_EPSILON * normal`
    with `RAY_EPSILON = ray_epsilon(dtype)` (8.9e-5 in float32, 1.7e-13 in float64); see the
    module docstring for why this rule and these constants. The offset goes to the side of the
    surface that `direction` points into (a zero dot product counts as the front side).

    Args:
        position: the surface point, shape `(3,)`.
        normal: unit geometric normal there (either orientation), shape `(3,)`.
        direction: the new ray's direction, shape `(3,)`.

    Returns:
        The offset origin, shape `(3,)`.
    """
    position = _float(position, "position", (3,))
    normal = _float(normal, "normal", (3,)).astype(position.dtype)
    direction = _float(direction, "direction", (3,)).astype(position.dtype)
    magnitude = (1.0 + jnp.max(jnp.abs(position))) * ray_epsilon(position.dtype)
    magnitude = jnp.where(jnp.dot(normal, direction) < 0.0, -magnitude, magnitude)
    return position + jax.lax.stop_gradient(magnitude * normal)


def _matrix(to_world: ArrayOrSequence) -> np.ndarray:
    matrix = np.asarray(to_world, dtype=np.float64)
    if matrix.shape != (4, 4):
        raise ValueError(f"to_world must be a 4x4 matrix, got shape {matrix.shape}.")
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError("to_world must be affine (last row 0, 0, 0, 1).")
    if abs(np.linalg.det(matrix[:3, :3])) == 0.0:
        raise ValueError("to_world must be invertible.")
    return matrix


def transform_point(to_world: ArrayLike, point: ArrayLike) -> Float[Array, "3"]:
    """Applies the affine 4x4 `to_world` to a point `(3,)` (traceable)."""
    matrix, point = jnp.asarray(to_world), jnp.asarray(point)
    return matrix[:3, :3] @ point + matrix[:3, 3]


def transform_direction(to_world: ArrayLike, vector: ArrayLike) -> Float[Array, "3"]:
    """Applies the linear part of the affine 4x4 `to_world` to a vector `(3,)` (traceable)."""
    return jnp.asarray(to_world)[:3, :3] @ jnp.asarray(vector)


def _face(matrix: np.ndarray, corner, edge1, edge2):
    linear, translation = matrix[:3, :3], matrix[:3, 3]
    origin = linear @ np.asarray(corner, np.float64) + translation
    first, second = linear @ np.asarray(edge1, np.float64), linear @ np.asarray(edge2, np.float64)
    # A mirroring transform flips cross(edge1, edge2); swap the edges so the normal stays the
    # transformed normal (inverse transpose), as in Mitsuba.
    if np.linalg.det(linear) < 0.0:
        first, second = second, first
    return origin, first, second


def _parallelograms(faces, dtype) -> Parallelograms:
    dtype = jnp.zeros((), dtype).dtype
    origin, edge1, edge2 = (np.stack([face[i] for face in faces]) for i in range(3))
    return Parallelograms(
        jnp.asarray(origin, dtype), jnp.asarray(edge1, dtype), jnp.asarray(edge2, dtype)
    )


def rectangle(to_world: ArrayOrSequence = np.eye(4), *, dtype=None) -> Parallelograms:
    """Mitsuba's `rectangle`: [-1, 1]^2 in the local z = 0 plane, normal +z, moved by `to_world`.

    Args:
        to_world: affine 4x4 matrix (host array; the shape is built on the host in float64 and
            cast to `dtype`).
        dtype: float dtype; None for the default float.

    Returns:
        `Parallelograms` with one primitive whose normal is the transformed +z.
    """
    matrix = _matrix(to_world)
    return _parallelograms([_face(matrix, (-1, -1, 0), (2, 0, 0), (0, 2, 0))], dtype)


# Local faces of [-1, 1]^3: (corner, edge1, edge2) with cross(edge1, edge2) pointing outward.
_CUBE_FACES = (
    ((1, -1, -1), (0, 2, 0), (0, 0, 2)),  # +x
    ((-1, -1, -1), (0, 0, 2), (0, 2, 0)),  # -x
    ((-1, 1, -1), (0, 0, 2), (2, 0, 0)),  # +y
    ((-1, -1, -1), (2, 0, 0), (0, 0, 2)),  # -y
    ((-1, -1, 1), (2, 0, 0), (0, 2, 0)),  # +z
    ((-1, -1, -1), (0, 2, 0), (2, 0, 0)),  # -z
)


def cube(to_world: ArrayOrSequence = np.eye(4), *, dtype=None) -> Parallelograms:
    """Mitsuba's `cube`: [-1, 1]^3 moved by `to_world`, as 6 parallelograms with outward normals.

    Faces in the order +x, -x, +y, -y, +z, -z (local axes). `to_world` as in `rectangle`.
    """
    matrix = _matrix(to_world)
    return _parallelograms([_face(matrix, *face) for face in _CUBE_FACES], dtype)


def cube_triangles(to_world: ArrayOrSequence = np.eye(4), *, dtype=None) -> Triangles:
    """The same cube as `cube(to_world)` as 12 triangles (two per face, outward winding)."""
    matrix = _matrix(to_world)
    faces = [_face(matrix, *face) for face in _CUBE_FACES]
    origin, edge1, edge2 = (np.stack([face[i] for face in faces]) for i in range(3))
    vertices = np.concatenate([origin, origin + edge1, origin + edge1 + edge2, origin + edge2])
    index = np.arange(len(origin))
    count = len(origin)
    triangles = np.concatenate(
        [
            np.stack([index, index + count, index + 2 * count], axis=1),
            np.stack([index, index + 2 * count, index + 3 * count], axis=1),
        ]
    )
    return triangle_mesh(vertices, triangles, dtype=dtype)


def triangle_mesh(vertices: ArrayOrSequence, faces: ArrayOrSequence, *, dtype=None) -> Triangles:
    """Triangle mesh from vertex positions `(num_vertices, 3)` and faces `(num_faces, 3)` (ints).

    Each face `(i, j, k)` becomes the triangle `(vertices[i], vertices[j], vertices[k])` with
    normal along `cross(v_j - v_i, v_k - v_i)`.
    """
    vertices = np.asarray(vertices)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices must have shape (num_vertices, 3), got {vertices.shape}.")
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise ValueError(f"faces must be integers of shape (num_faces, 3), got {faces.shape}.")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError("faces index vertices out of range.")
    dtype = jnp.zeros((), dtype).dtype
    corners = jnp.asarray(vertices, dtype)[jnp.asarray(faces)]
    return Triangles(corners[:, 0], corners[:, 1], corners[:, 2])


def sphere(center: ArrayOrSequence, radius: float | int, *, dtype=None) -> Spheres:
    """One sphere with `center` `(3,)` and `radius` (Mitsuba's `sphere` parameters)."""
    dtype = jnp.zeros((), dtype).dtype
    center = jnp.asarray(center, dtype).reshape(1, 3)
    if not math.isfinite(float(radius)) or float(radius) <= 0.0:
        raise ValueError(f"radius must be positive and finite, got {radius}.")
    return Spheres(center, jnp.full((1,), radius, dtype))
