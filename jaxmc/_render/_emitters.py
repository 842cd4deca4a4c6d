"""Area emitters that carry their own geometry: rectangles, triangles, disks and spheres.

Emitters are one-sided: a planar light emits on the side of its normal, a sphere light emits
outward. Each group of `AreaEmitters` is `None` when absent, which is static pytree structure,
so the traced program holds no code for a kind the emitters lack. Emitters are numbered
globally: rectangles first, then triangles, disks and spheres.

Sampling (`sample_emitter`) reads three uniforms: `u[0]` chooses an emitter (with probability
proportional to its power, or uniformly), `u[1:]` a point on it: uniform in area on rectangles,
triangles and disks; uniform in solid angle inside the cone a sphere subtends at the reference
when the reference lies outside the sphere (uniform in area otherwise). Every pdf is returned
per unit solid angle at the reference, `emitter_pdf` gives the same density for a point found by
other means (a BRDF-sampled ray that hits a light), as multiple importance sampling needs.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._distributions._base import is_concrete
from .._distributions._discrete import Discrete
from .._warp._common import safe_divide, safe_sqrt
from .._warp._frame import coordinate_system, to_world
from .._warp._planar import (
    square_to_parallelogram,
    square_to_triangle,
    square_to_uniform_disk_concentric,
)
from .._warp._rectangle import min_solid_angle, rectangle_solid_angle, sample_with_solid_angle
from .._warp._spherical import square_to_uniform_cone, square_to_uniform_sphere
from ._geometry import parallelogram_intersect, planar_intersect, sphere_intersect

SELECTIONS = ("power", "uniform")
SPHERE_SAMPLINGS = ("cone", "area")
RECTANGLE_SAMPLINGS = ("spherical", "area")


def _floats(name: str, value: ArrayLike, trailing: tuple[int, ...]) -> Array:
    array = jnp.asarray(value)
    if not jnp.issubdtype(array.dtype, jnp.floating):
        array = array.astype(jnp.zeros(()).dtype)
    if array.ndim != 1 + len(trailing) or array.shape[1:] != trailing:
        expected = ", ".join(["num", *map(str, trailing)])
        raise ValueError(f"{name} must have shape ({expected}), got {array.shape}.")
    return array


def _same_count(kind: str, **arrays: Array) -> None:
    counts = {name: array.shape[0] for name, array in arrays.items()}
    if len(set(counts.values())) != 1:
        raise ValueError(f"{kind}: every field needs the same number of lights, got {counts}.")
    if next(iter(counts.values())) == 0:
        raise ValueError(f"{kind}: give at least one light (use None for no {kind}).")


def _norm(v: Array) -> Array:
    return safe_sqrt(jnp.dot(v, v))


def _normalize(v: Array) -> Array:
    return safe_divide(v, _norm(v))


def _plane_distance(origin: Array, direction: Array, point_on_plane: Array, normal: Array) -> Array:
    """Ray parameter where the ray meets the plane (inf when parallel or behind)."""
    denominator = jnp.dot(normal, direction)
    t = safe_divide(jnp.dot(normal, point_on_plane - origin), denominator)
    return jnp.where((denominator != 0.0) & (t > 0.0), t, jnp.inf)


class RectangleLights(eqx.Module):
    """One-sided parallelogram lights: points origin + a edge1 + b edge2, a, b in [0, 1].

    The emitting side is that of normal = normalize(cross(edge1, edge2)).

    Attributes:
        origin: corners, shape (num, 3).
        edge1: first edges, shape (num, 3).
        edge2: second edges, shape (num, 3).
        radiance: emitted radiance (linear RGB), shape (num, 3).
    """

    origin: Float[Array, "num 3"]
    edge1: Float[Array, "num 3"]
    edge2: Float[Array, "num 3"]
    radiance: Float[Array, "num 3"]

    def __init__(self, origin: ArrayLike, edge1: ArrayLike, edge2: ArrayLike, radiance: ArrayLike):
        self.origin = _floats("RectangleLights origin", origin, (3,))
        self.edge1 = _floats("RectangleLights edge1", edge1, (3,))
        self.edge2 = _floats("RectangleLights edge2", edge2, (3,))
        self.radiance = _floats("RectangleLights radiance", radiance, (3,))
        _same_count(
            "RectangleLights",
            origin=self.origin,
            edge1=self.edge1,
            edge2=self.edge2,
            radiance=self.radiance,
        )

    @property
    def count(self) -> int:
        return self.origin.shape[0]

    def area(self) -> Float[Array, " num"]:
        """Areas |edge1 x edge2|, shape (num,)."""
        return jnp.linalg.norm(jnp.cross(self.edge1, self.edge2), axis=-1)

    def normal_at(self, index: Array, point: Array) -> Array:
        """Unit normal (3,) of light `index` at `point` (outward for spheres)."""
        del point
        return _normalize(jnp.cross(self.edge1[index], self.edge2[index]))

    def sample_area(self, index: Array, u: Array) -> tuple[Array, Array]:
        """Uniform point (u[0] along edge1, u[1] along edge2) and its area pdf 1 / area."""
        point = square_to_parallelogram(u, self.origin[index], self.edge1[index], self.edge2[index])
        return point, safe_divide(jnp.ones_like(u[0]), self.area()[index])

    def _spherical(self, index: Array, omega: Array) -> Array:
        # Orthogonal edges and a solid angle of at least `min_solid_angle` (below it area
        # sampling is as good and free of the arc construction's rounding).
        edge1, edge2 = self.edge1[index], self.edge2[index]
        lengths = jnp.linalg.norm(edge1) * jnp.linalg.norm(edge2)
        orthogonal = jnp.abs(jnp.dot(edge1, edge2)) <= 1e-5 * lengths
        return orthogonal & (omega >= min_solid_angle(omega.dtype))

    def solid_angle(self, index: Array, reference: Array) -> tuple[Array, Array]:
        """Solid angle light `index` subtends at `reference` and whether it is sampled by its
        spherical rectangle there (`sample_spherical`); `()`, `()`."""
        edge1, edge2 = self.edge1[index], self.edge2[index]
        omega = rectangle_solid_angle(reference, self.origin[index], edge1, edge2)
        return omega, self._spherical(index, omega)

    def sample_spherical(self, index: Array, reference: Array, u: Array) -> tuple:
        """Point (3,) of light `index` uniform in the solid angle it subtends at `reference`,
        that solid angle and whether it is used (as `solid_angle`)."""
        point, omega = sample_with_solid_angle(
            u.astype(reference.dtype), reference, self.origin[index], self.edge1[index],
            self.edge2[index],
        )  # fmt: skip
        return point, omega, self._spherical(index, omega)

    def intersect(self, origin: Array, direction: Array) -> Float[Array, " num"]:
        """Ray parameter of the hit with each light (either side), inf on a miss; (num,)."""
        # The scene geometry's ray-parallelogram test (one implementation of each query).
        return parallelogram_intersect(self.origin, self.edge1, self.edge2, origin, direction)[0]


class TriangleLights(eqx.Module):
    """One-sided triangle lights; the emitting side is that of cross(v1 - v0, v2 - v0).

    Attributes:
        v0: first vertices, shape (num, 3).
        v1: second vertices, shape (num, 3).
        v2: third vertices, shape (num, 3).
        radiance: emitted radiance (linear RGB), shape (num, 3).
    """

    v0: Float[Array, "num 3"]
    v1: Float[Array, "num 3"]
    v2: Float[Array, "num 3"]
    radiance: Float[Array, "num 3"]

    def __init__(self, v0: ArrayLike, v1: ArrayLike, v2: ArrayLike, radiance: ArrayLike):
        self.v0 = _floats("TriangleLights v0", v0, (3,))
        self.v1 = _floats("TriangleLights v1", v1, (3,))
        self.v2 = _floats("TriangleLights v2", v2, (3,))
        self.radiance = _floats("TriangleLights radiance", radiance, (3,))
        _same_count("TriangleLights", v0=self.v0, v1=self.v1, v2=self.v2, radiance=self.radiance)

    @property
    def count(self) -> int:
        return self.v0.shape[0]

    def area(self) -> Float[Array, " num"]:
        """Areas |(v1 - v0) x (v2 - v0)| / 2, shape (num,)."""
        return 0.5 * jnp.linalg.norm(jnp.cross(self.v1 - self.v0, self.v2 - self.v0), axis=-1)

    def normal_at(self, index: Array, point: Array) -> Array:
        """Unit normal (3,) of light `index` at `point` (outward for spheres)."""
        del point
        return _normalize(
            jnp.cross(self.v1[index] - self.v0[index], self.v2[index] - self.v0[index])
        )

    def sample_area(self, index: Array, u: Array) -> tuple[Array, Array]:
        """Uniform point (`jaxmc.warp.square_to_triangle`) and its area pdf 1 / area."""
        point = square_to_triangle(u, self.v0[index], self.v1[index], self.v2[index])
        return point, safe_divide(jnp.ones_like(u[0]), self.area()[index])

    def intersect(self, origin: Array, direction: Array) -> Float[Array, " num"]:
        """Ray parameter of the hit with each light (Moeller-Trumbore), inf on a miss; (num,)."""
        return planar_intersect(self.v0, self.v1 - self.v0, self.v2 - self.v0, origin, direction,
                                triangle=True)[0]  # fmt: skip


class DiskLights(eqx.Module):
    """One-sided disk lights emitting on the side of `normal`.

    Attributes:
        center: centres, shape (num, 3).
        normal: normals (normalised on construction), shape (num, 3).
        radius: radii, shape (num,).
        radiance: emitted radiance (linear RGB), shape (num, 3).
    """

    center: Float[Array, "num 3"]
    normal: Float[Array, "num 3"]
    radius: Float[Array, " num"]
    radiance: Float[Array, "num 3"]

    def __init__(
        self, center: ArrayLike, normal: ArrayLike, radius: ArrayLike, radiance: ArrayLike
    ):
        self.center = _floats("DiskLights center", center, (3,))
        normal = _floats("DiskLights normal", normal, (3,))
        self.normal = normal / jnp.linalg.norm(normal, axis=-1, keepdims=True)
        self.radius = _floats("DiskLights radius", radius, ())
        self.radiance = _floats("DiskLights radiance", radiance, (3,))
        _same_count(
            "DiskLights",
            center=self.center,
            normal=self.normal,
            radius=self.radius,
            radiance=self.radiance,
        )

    @property
    def count(self) -> int:
        return self.center.shape[0]

    def area(self) -> Float[Array, " num"]:
        """Areas pi r^2, shape (num,)."""
        return jnp.pi * self.radius * self.radius

    def normal_at(self, index: Array, point: Array) -> Array:
        """Unit normal (3,) of light `index` at `point` (outward for spheres)."""
        del point
        return self.normal[index]

    def sample_area(self, index: Array, u: Array) -> tuple[Array, Array]:
        """Uniform point by the concentric map (u[0], u[1] ~ the two in-plane axes); area pdf."""
        frame = coordinate_system(self.normal[index])
        disk = square_to_uniform_disk_concentric(u) * self.radius[index]
        point = self.center[index] + disk[0] * frame[0] + disk[1] * frame[1]
        return point, safe_divide(jnp.ones_like(u[0]), self.area()[index])

    def intersect(self, origin: Array, direction: Array) -> Float[Array, " num"]:
        """Ray parameter of the hit with each disk (either side), inf on a miss; (num,)."""

        def one(center, normal, radius):
            t = _plane_distance(origin, direction, center, normal)
            offset = origin + jnp.where(jnp.isfinite(t), t, 0.0) * direction - center
            return jnp.where(jnp.dot(offset, offset) <= radius * radius, t, jnp.inf)

        return jax.vmap(one)(self.center, self.normal, self.radius)


class SphereLights(eqx.Module):
    """Sphere lights emitting outward (nothing reaches a point inside the sphere).

    Attributes:
        center: centres, shape (num, 3).
        radius: radii, shape (num,).
        radiance: emitted radiance (linear RGB), shape (num, 3).
    """

    center: Float[Array, "num 3"]
    radius: Float[Array, " num"]
    radiance: Float[Array, "num 3"]

    def __init__(self, center: ArrayLike, radius: ArrayLike, radiance: ArrayLike):
        self.center = _floats("SphereLights center", center, (3,))
        self.radius = _floats("SphereLights radius", radius, ())
        self.radiance = _floats("SphereLights radiance", radiance, (3,))
        _same_count("SphereLights", center=self.center, radius=self.radius, radiance=self.radiance)

    @property
    def count(self) -> int:
        return self.center.shape[0]

    def area(self) -> Float[Array, " num"]:
        """Areas 4 pi r^2, shape (num,)."""
        return 4.0 * jnp.pi * self.radius * self.radius

    def normal_at(self, index: Array, point: Array) -> Array:
        """Unit normal (3,) of light `index` at `point` (outward for spheres)."""
        return _normalize(point - self.center[index])

    def sample_area(self, index: Array, u: Array) -> tuple[Array, Array]:
        """Uniform point on the whole sphere (u[0]: polar, u[1]: azimuth) and its area pdf."""
        point = self.center[index] + self.radius[index] * square_to_uniform_sphere(u)
        return point, safe_divide(jnp.ones_like(u[0]), self.area()[index])

    def intersect(self, origin: Array, direction: Array) -> Float[Array, " num"]:
        """Ray parameter of the first hit with each sphere (from outside or inside); (num,)."""
        return sphere_intersect(self.center, self.radius, origin, direction)


_GROUPS = ("rectangles", "triangles", "disks", "spheres")


def _environment(value: ArrayLike | None) -> Array | None:
    if value is None:
        return None
    array = jnp.asarray(value)
    if not jnp.issubdtype(array.dtype, jnp.floating):
        array = array.astype(jnp.zeros(()).dtype)
    if array.shape != (3,):
        raise ValueError(f"environment must have shape (3,), got {array.shape}.")
    return array


class AreaEmitters(eqx.Module):
    """A set of one-sided area emitters and an optional constant environment.

    Every group is `None` when absent (static: no code is traced for it). Global emitter
    indices run over rectangles first, then triangles, disks and spheres. The environment
    (constant radiance from every direction that hits nothing) is not sampled by
    `sample_emitter`; hemisphere estimators see it through `incident_radiance`.

    Attributes:
        rectangles: the `RectangleLights` group, or None.
        triangles: the `TriangleLights` group, or None.
        disks: the `DiskLights` group, or None.
        spheres: the `SphereLights` group, or None.
        environment: constant sky radiance, shape (3,), or None.
    """

    rectangles: RectangleLights | None = None
    triangles: TriangleLights | None = None
    disks: DiskLights | None = None
    spheres: SphereLights | None = None
    environment: Float[Array, "3"] | None = eqx.field(default=None, converter=_environment)

    def groups(self) -> list[tuple[int, str, eqx.Module]]:
        """(global offset, kind name, group) for every present group, in index order."""
        offset, present = 0, []
        for name in _GROUPS:
            group = getattr(self, name)
            if group is not None:
                present.append((offset, name, group))
                offset += group.count
        return present

    @property
    def num_emitters(self) -> int:
        """Number of area emitters (static)."""
        return sum(group.count for _, _, group in self.groups())

    def power_weights(self) -> Float[Array, " num_emitters"]:
        """Mean radiance times area of each emitter (its power up to the factor pi), (n,)."""
        return jnp.concatenate(
            [jnp.mean(group.radiance, axis=-1) * group.area() for _, _, group in self.groups()]
        )


class EmitterSample(eqx.Module):
    """A point sampled on an emitter, seen from a reference point.

    Attributes:
        point: the point on the emitter, shape (3,).
        normal: the emitter's unit normal there (outward for spheres), shape (3,).
        direction: unit vector from the reference to `point`, shape (3,).
        distance: |point - reference|, shape ().
        radiance: emitted radiance toward the reference, 0 from the back, shape (3,).
        pdf: density per unit solid angle at the reference (selection probability included),
            0 where it is undefined (reference on the light's plane), shape ().
        emitter: global emitter index, int32 shape ().
    """

    point: Float[Array, "3"]
    normal: Float[Array, "3"]
    direction: Float[Array, "3"]
    distance: Float[Array, ""]
    radiance: Float[Array, "3"]
    pdf: Float[Array, ""]
    emitter: Int[Array, ""]


def _check_options(selection: str, sphere_sampling: str, rectangle_sampling: str = "area") -> None:
    if selection not in SELECTIONS:
        raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}.")
    if sphere_sampling not in SPHERE_SAMPLINGS:
        raise ValueError(
            f"sphere_sampling must be one of {SPHERE_SAMPLINGS}, got {sphere_sampling!r}."
        )
    if rectangle_sampling not in RECTANGLE_SAMPLINGS:
        raise ValueError(
            f"rectangle_sampling must be one of {RECTANGLE_SAMPLINGS}, "
            f"got {rectangle_sampling!r}."
        )


def _check_emitters(emitters: AreaEmitters) -> None:
    if not isinstance(emitters, AreaEmitters):
        raise TypeError(f"expected AreaEmitters, got {type(emitters).__name__}.")
    if emitters.num_emitters == 0:
        raise ValueError("the emitters hold no area light to sample.")


def _vector(name: str, value: ArrayLike) -> Array:
    array = jnp.asarray(value)
    if array.shape != (3,) or not jnp.issubdtype(array.dtype, jnp.floating):
        raise ValueError(
            f"{name} must be a float vector of shape (3,), got {array.dtype}{array.shape}."
        )
    return array


def selection_distribution(emitters: AreaEmitters, selection: str = "power") -> Discrete:
    """The discrete distribution (counting measure) over global emitter indices.

    `"power"`: probability proportional to mean(radiance) * area (the emitted power of a
    one-sided Lambertian emitter up to pi; it ignores distance and orientation, so it does not
    depend on the reference point). `"uniform"`: 1 / num_emitters each. A set of emitters whose
    power is all zero cannot be chosen by power: a ValueError when concrete; when traced (a
    scene passed through `jit`) they are chosen uniformly instead, which is exact because every
    contribution is then 0 — no run-time check, so that the renderer's program has no host
    callback and can be cached.
    """
    _check_emitters(emitters)
    _check_options(selection, "cone")
    weights = emitters.power_weights()
    if selection == "uniform":
        weights = jnp.ones_like(weights)
    elif is_concrete(weights):
        if not bool(jnp.sum(weights) > 0):
            raise ValueError("every emitter has zero power: selection='power' cannot choose one.")
    else:
        weights = jnp.where(jnp.sum(weights) > 0, weights, jnp.ones_like(weights))
    return Discrete(weights, check=False)


def _select(groups, index: Array, values: list) -> object:
    """Pick, per pytree leaf, the value of the group that holds global `index`."""
    chosen = values[0]
    for (offset, _, group), value in zip(groups[1:], values[1:]):
        in_group = (index >= offset) & (index < offset + group.count)
        chosen = jax.tree.map(lambda a, b, m=in_group: jnp.where(m, b, a), chosen, value)
    return chosen


def _local(index: Array, offset: int, count: int) -> Array:
    return jnp.clip(index - offset, 0, count - 1)


def _sphere_cone(reference: Array, center: Array, radius: Array):
    """Cone parameters of a sphere seen from `reference`: unit axis, distance, 1 - cos(alpha),
    and whether the reference lies outside the sphere."""
    axis = center - reference
    distance_squared = jnp.dot(axis, axis)
    radius_squared = radius * radius
    outside = distance_squared > radius_squared
    sin_squared = jnp.where(
        outside, radius_squared / jnp.where(outside, distance_squared, 1.0), 1.0
    )
    # 1 - cos(alpha) = sin^2 / (1 + cos) avoids the cancellation of 1 - sqrt(1 - sin^2).
    one_minus_cos = sin_squared / (1.0 + safe_sqrt(1.0 - sin_squared))
    distance = safe_sqrt(distance_squared)
    return safe_divide(axis, distance), distance, one_minus_cos, outside


def _area_to_solid_angle(area_pdf: Array, distance: Array, cos_light: Array) -> Array:
    return safe_divide(area_pdf * distance * distance, jnp.abs(cos_light))


def sample_emitter(
    emitters: AreaEmitters,
    reference: ArrayLike,
    u: ArrayLike,
    *,
    selection: str = "power",
    sphere_sampling: str = "cone",
    rectangle_sampling: str = "area",
) -> EmitterSample:
    """Samples a point on an area emitter as seen from `reference`.

    `u[0]` chooses the emitter (`selection_distribution`: by power or uniformly), `u[1:]` the
    point: uniform in area on rectangles (u[1] along edge1, u[2] along edge2), triangles and
    disks (concentric map); for spheres, with `sphere_sampling="cone"` (default), uniform in
    solid angle inside the cone the sphere subtends when `reference` is outside it (u[1] sets
    1 - cos(theta), u[2] the azimuth, via `jaxmc.warp.square_to_uniform_cone` with the accurate
    1 - cos(alpha)), and uniform in area when `reference` is inside or on it;
    `sphere_sampling="area"` always samples the whole sphere uniformly in area (half of those
    points face away). With `rectangle_sampling="spherical"` a rectangle (orthogonal edges) is
    sampled uniformly in the solid angle it subtends (`jaxmc.warp.square_to_spherical_rectangle`,
    same roles of u[1] and u[2]) wherever that is at least `min_solid_angle` of the dtype; in
    area otherwise, and always with `"area"` (default).

    Args:
        emitters: the `AreaEmitters` (at least one area light).
        reference: the point being lit, shape (3,).
        u: uniforms, shape (3,).
        selection: `"power"` or `"uniform"`.
        sphere_sampling: `"cone"` or `"area"`.
        rectangle_sampling: `"area"` or `"spherical"`.

    Returns:
        An `EmitterSample`; its `pdf` is per unit solid angle at `reference` (the area pdf
        times distance^2 / |cos at the light|, times the selection probability), 0 when that is
        undefined (the reference in the light's plane).
    """
    _check_emitters(emitters)
    _check_options(selection, sphere_sampling, rectangle_sampling)
    reference = _vector("reference", reference)
    u = jnp.asarray(u)
    if u.shape != (3,):
        raise ValueError(f"sample_emitter expects uniforms of shape (3,), got {u.shape}.")
    choice = selection_distribution(emitters, selection)
    index = choice.sample(u[:1])
    selection_pdf = choice.pdf(index)
    groups = emitters.groups()
    results = []
    for offset, name, group in groups:
        local = _local(index, offset, group.count)
        point, area_pdf = group.sample_area(local, u[1:])
        spherical = None
        if name == "rectangles" and rectangle_sampling == "spherical":
            solid_point, omega, spherical = group.sample_spherical(local, reference, u[1:])
            point = jnp.where(spherical, solid_point, point)
        normal = group.normal_at(local, point)
        offset_vector = point - reference
        distance = _norm(offset_vector)
        direction = safe_divide(offset_vector, distance)
        cos_light = -jnp.dot(normal, direction)
        pdf = _area_to_solid_angle(area_pdf, distance, cos_light)
        if spherical is not None:
            pdf = jnp.where(spherical, safe_divide(jnp.ones_like(omega), omega), pdf)
        front = cos_light > 0.0
        if name == "spheres" and sphere_sampling == "cone":
            axis, center_distance, one_minus_cos, outside = _sphere_cone(
                reference, group.center[local], group.radius[local]
            )
            local_direction = square_to_uniform_cone(u[1:], one_minus_cos_cutoff=one_minus_cos)
            cone_direction = to_world(coordinate_system(axis), local_direction)
            radius = group.radius[local]
            sin_squared = local_direction[0] ** 2 + local_direction[1] ** 2
            chord = safe_sqrt(radius * radius - center_distance**2 * sin_squared)
            cone_distance = center_distance * local_direction[2] - chord
            cone_point = reference + cone_distance * cone_direction
            cone_pdf = safe_divide(jnp.ones_like(one_minus_cos), 2.0 * jnp.pi * one_minus_cos)
            point = jnp.where(outside, cone_point, point)
            normal = jnp.where(outside, group.normal_at(local, cone_point), normal)
            direction = jnp.where(outside, cone_direction, direction)
            distance = jnp.where(outside, cone_distance, distance)
            pdf = jnp.where(outside, cone_pdf, pdf)
            # Every direction of the cone sees the near, front-facing cap; at the rim rounding
            # may tilt the computed normal a hair past 90 degrees, which must not drop light.
            front = jnp.where(outside, True, front)
        radiance = jnp.where(front, group.radiance[local], 0.0)
        results.append((point, normal, direction, distance, radiance, pdf))
    point, normal, direction, distance, radiance, pdf = _select(groups, index, results)
    return EmitterSample(point, normal, direction, distance, radiance, selection_pdf * pdf, index)


def emitter_pdf(
    emitters: AreaEmitters,
    reference: ArrayLike,
    emitter: ArrayLike,
    point: ArrayLike,
    *,
    selection: str = "power",
    sphere_sampling: str = "cone",
    rectangle_sampling: str = "area",
) -> Float[Array, ""]:
    """Solid-angle density at `reference` with which `sample_emitter` yields `point` on emitter
    `emitter` (same `selection`, `sphere_sampling` and `rectangle_sampling`), for multiple
    importance sampling.

    `point` is assumed to lie on the emitter (e.g. the hit of a ray from `reference`); for a
    sphere seen from outside it must be on the visible cap, which the first hit of a ray is.

    Args:
        emitters: the `AreaEmitters`.
        reference: the point being lit, shape (3,).
        emitter: global emitter index, int shape ().
        point: the point on the emitter, shape (3,).

    Returns:
        Density per unit solid angle, shape (); 0 where it is undefined (grazing).
    """
    _check_emitters(emitters)
    _check_options(selection, sphere_sampling, rectangle_sampling)
    reference = _vector("reference", reference)
    point = _vector("point", point)
    index = jnp.asarray(emitter)
    if index.shape != () or not jnp.issubdtype(index.dtype, jnp.integer):
        raise ValueError(f"emitter must be one integer index (shape ()), got {index!r}.")
    selection_pdf = selection_distribution(emitters, selection).pdf(index)
    groups = emitters.groups()
    densities = []
    for offset, name, group in groups:
        local = _local(index, offset, group.count)
        normal = group.normal_at(local, point)
        offset_vector = point - reference
        distance = _norm(offset_vector)
        cos_light = -safe_divide(jnp.dot(normal, offset_vector), distance)
        area_pdf = safe_divide(jnp.ones_like(distance), group.area()[local])
        pdf = _area_to_solid_angle(area_pdf, distance, cos_light)
        if name == "spheres" and sphere_sampling == "cone":
            _, _, one_minus_cos, outside = _sphere_cone(
                reference, group.center[local], group.radius[local]
            )
            cone_pdf = safe_divide(jnp.ones_like(one_minus_cos), 2.0 * jnp.pi * one_minus_cos)
            pdf = jnp.where(outside, cone_pdf, pdf)
        if name == "rectangles" and rectangle_sampling == "spherical":
            omega, spherical = group.solid_angle(local, reference)
            pdf = jnp.where(spherical, safe_divide(jnp.ones_like(omega), omega), pdf)
        densities.append(pdf)
    return selection_pdf * _select(groups, index, densities)


def emitter_radiance(
    emitters: AreaEmitters,
    emitter: ArrayLike,
    point: ArrayLike,
    direction_to_viewer: ArrayLike,
) -> Float[Array, "3"]:
    """Emitted radiance Le (3,) at `point` on emitter `emitter` toward `direction_to_viewer`.

    One-sided: 0 unless `direction_to_viewer` lies strictly on the emitting side (the normal's
    side for planar lights, outward for spheres). `point` is assumed to lie on the emitter.
    """
    _check_emitters(emitters)
    point = _vector("point", point)
    direction_to_viewer = _vector("direction_to_viewer", direction_to_viewer)
    index = jnp.asarray(emitter)
    if index.shape != () or not jnp.issubdtype(index.dtype, jnp.integer):
        raise ValueError(f"emitter must be one integer index (shape ()), got {index!r}.")
    groups = emitters.groups()
    values = []
    for offset, _, group in groups:
        local = _local(index, offset, group.count)
        front = jnp.dot(group.normal_at(local, point), direction_to_viewer) > 0.0
        values.append(jnp.where(front, group.radiance[local], 0.0))
    return _select(groups, index, values)


class EmitterHit(eqx.Module):
    """The first emitter a ray meets.

    Attributes:
        distance: ray parameter of the hit (inf on a miss), shape ().
        emitter: global emitter index (-1 on a miss), int32 shape ().
        valid: whether an emitter was hit, bool shape ().
    """

    distance: Float[Array, ""]
    emitter: Int[Array, ""]
    valid: Bool[Array, ""]


def intersect_emitters(
    emitters: AreaEmitters, origin: ArrayLike, direction: ArrayLike
) -> EmitterHit:
    """Closest emitter along the ray origin + t direction, t > 0 (either side of a light).

    A brute-force loop over every emitter (emitters are few); the scene's own intersector
    serves full scenes. Emitters occlude each other.
    """
    _check_emitters(emitters)
    origin = _vector("origin", origin)
    direction = _vector("direction", direction)
    distances = jnp.concatenate(
        [group.intersect(origin, direction) for _, _, group in emitters.groups()]
    )
    index = jnp.argmin(distances).astype(jnp.int32)
    distance = distances[index]
    valid = jnp.isfinite(distance)
    return EmitterHit(distance, jnp.where(valid, index, -1), valid)


def emitted_radiance_along(
    emitters: AreaEmitters, origin: ArrayLike, direction: ArrayLike
) -> Float[Array, "3"]:
    """Radiance (3,) arriving at `origin` from unit `direction`: that of the first emitter hit
    (0 from its back), or the environment (0 if None) when no emitter is hit.

    Usable as the `incident_radiance(origin, direction)` of the hemisphere estimators.
    """
    origin = _vector("origin", origin)
    direction = _vector("direction", direction)
    environment = emitters.environment
    sky = jnp.zeros_like(origin) if environment is None else jnp.asarray(environment, origin.dtype)
    if emitters.num_emitters == 0:
        return sky
    hit = intersect_emitters(emitters, origin, direction)
    point = origin + jnp.where(hit.valid, hit.distance, 0.0) * direction
    emitter = jnp.maximum(hit.emitter, 0)
    light = emitter_radiance(emitters, emitter, point, -direction)
    return jnp.where(hit.valid, light, sky)


def incident_radiance_function(emitters: AreaEmitters) -> Callable[[Array, Array], Array]:
    """`incident_radiance(origin, direction) -> (3,)` seeing only `emitters` (no occluders)."""
    return lambda origin, direction: emitted_radiance_along(emitters, origin, direction)


class LightSampler(eqx.Module):
    """Light selection, point sampling and its density as one object, so that the two can
    never be configured differently (next-event estimation samples with `sample` and weighs a
    BRDF-sampled hit of a light with `pdf`: MIS is only unbiased when they agree).

    Attributes:
        emitters: the scene's `AreaEmitters` (at least one area light).
        selection: `"power"` or `"uniform"` (see `selection_distribution`), static.
        sphere_sampling: `"cone"` or `"area"` (see `sample_emitter`), static.
        rectangle_sampling: `"area"` (default, Mitsuba's) or `"spherical"` (the solid angle a
            rectangle subtends; see `sample_emitter`), static.
    """

    emitters: AreaEmitters
    selection: str = eqx.field(static=True, default="power")
    sphere_sampling: str = eqx.field(static=True, default="cone")
    rectangle_sampling: str = eqx.field(static=True, default="area")

    def __check_init__(self):
        _check_options(self.selection, self.sphere_sampling, self.rectangle_sampling)

    def sample(self, reference: ArrayLike, u: ArrayLike) -> EmitterSample:
        """`sample_emitter` with this sampler's options: reference `(3,)`, uniforms `(3,)`;
        the sample's `pdf` is per unit solid angle at `reference`."""
        return sample_emitter(
            self.emitters, reference, u, selection=self.selection,
            sphere_sampling=self.sphere_sampling, rectangle_sampling=self.rectangle_sampling,
        )  # fmt: skip

    def pdf(self, reference: ArrayLike, emitter: ArrayLike, point: ArrayLike) -> Float[Array, ""]:
        """`emitter_pdf` with this sampler's options: the solid-angle density at `reference`
        `(3,)` of `point` `(3,)` on global emitter `emitter` (int `()`), shape `()`."""
        return emitter_pdf(
            self.emitters, reference, emitter, point, selection=self.selection,
            sphere_sampling=self.sphere_sampling, rectangle_sampling=self.rectangle_sampling,
        )  # fmt: skip
