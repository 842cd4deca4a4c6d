"""The `Scene` pytree: geometry groups, materials per kind, emitters, camera; ray queries on it.

Which kinds occur is static metadata: a geometry group that a scene lacks is `None` (no
intersection code is traced for it), and materials are stored as one stacked module per kind
present, with the kind of each material index a static tuple. Material evaluation dispatches
with `lax.switch` over the kinds present only (no switch at all for a one-kind scene), so the
program compiled for a diffuse-only scene contains no code from any other material.
"""

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ._camera import Camera
from ._emitters import (
    AreaEmitters,
    RectangleLights,
    SphereLights,
    TriangleLights,
    emitter_radiance,
)
from ._geometry import (
    Hit,
    Parallelograms,
    Spheres,
    Triangles,
    any_in_groups,
    closest_in_groups,
    offset_origin,
    shadow_epsilon,
)
from ._materials import select_material, stack_materials

GEOMETRY_KINDS = ("parallelograms", "triangles", "spheres")


class Scene(eqx.Module):
    """A scene: shapes, their materials and emission, and a camera. A pytree; kinds are static.

    Attributes:
        parallelograms: the `Parallelograms` group, or None when absent.
        triangles: the `Triangles` group, or None when absent.
        spheres: the `Spheres` group, or None when absent.
        material_of: material index of each global primitive, int32 `(num_primitives,)`.
            Primitives are numbered parallelograms first, then triangles, then spheres.
        emitter_of: global emitter index of each primitive (`emitters`' numbering), -1 where the
            primitive does not emit, int32 `(num_primitives,)`.
        materials: one stacked module per material kind present (leading axis: the materials
            of that kind), in order of first appearance.
        material_kind: static tuple, material index -> position of its kind in `materials`.
        material_slot: index of each material inside its kind's stack, int32 `(num_materials,)`.
        emitters: the scene's `AreaEmitters` (lights duplicated from emitting shapes, plus the
            environment), or None.
        camera: the `Camera`, or None.
        shape_names: static tuple of the names of the shapes the scene was built from.
        shape_primitives: static tuple of `(first_primitive, num_primitives)` per shape.
        rectangle_sampling: static, how next-event estimation samples rectangle lights:
            `"area"` (default, as Mitsuba) or `"spherical"` (uniform in the solid angle they
            subtend: far less variance near a light, e.g. a ceiling lit by a lamp close below
            it, at about 1.3x the path tracer's time per sample on the Cornell box).
    """

    parallelograms: Parallelograms | None
    triangles: Triangles | None
    spheres: Spheres | None
    material_of: Int[Array, " num_primitives"]
    emitter_of: Int[Array, " num_primitives"]
    materials: tuple[Any, ...]
    material_slot: Int[Array, " num_materials"]
    emitters: Any
    camera: Camera | None
    material_kind: tuple[int, ...] = eqx.field(static=True)
    shape_names: tuple[str, ...] = eqx.field(static=True, default=())
    shape_primitives: tuple[tuple[int, int], ...] = eqx.field(static=True, default=())
    rectangle_sampling: str = eqx.field(static=True, default="area")

    @property
    def geometry(self) -> tuple[Parallelograms | None, Triangles | None, Spheres | None]:
        """`(parallelograms, triangles, spheres)`, in global primitive order."""
        return (self.parallelograms, self.triangles, self.spheres)

    @property
    def geometry_kinds(self) -> tuple[str, ...]:
        """Names of the geometry groups present (static), e.g. `("parallelograms",)`."""
        return tuple(
            name for name, group in zip(GEOMETRY_KINDS, self.geometry) if group is not None
        )

    @property
    def material_kinds(self) -> tuple[type, ...]:
        """Classes of the material kinds present (static), in the order of `materials`."""
        return tuple(type(stack) for stack in self.materials)

    @property
    def emitter_kinds(self) -> tuple[str, ...]:
        """Names of the emitter groups present in `emitters` (static), e.g. `("rectangles",)`."""
        if self.emitters is None:
            return ()
        return tuple(
            field.name
            for field in dataclasses.fields(self.emitters)
            if getattr(self.emitters, field.name) is not None
        )

    @property
    def num_primitives(self) -> int:
        """Number of primitives over all groups (static)."""
        return sum(group.num_primitives for group in self.geometry if group is not None)

    @property
    def num_materials(self) -> int:
        """Number of materials (static)."""
        return len(self.material_kind)

    @property
    def material_dimension(self) -> int:
        """Uniforms `material_sample` reads: the largest `dimension` of the kinds present."""
        return max((kind.dimension for kind in self.material_kinds), default=0)

    def shape_index(self, name: str) -> int:
        """Position of the shape called `name` in `shape_names` (ValueError if absent)."""
        if name not in self.shape_names:
            raise ValueError(f"no shape named {name!r}; shapes: {self.shape_names}.")
        return self.shape_names.index(name)

    def primitives_of(self, name: str) -> range:
        """Global primitive indices of the shape called `name`."""
        first, count = self.shape_primitives[self.shape_index(name)]
        return range(first, first + count)


def closest_hit(
    scene: Scene,
    origin: Float[ArrayLike, "3"],
    direction: Float[ArrayLike, "3"],
    t_max: Float[ArrayLike, ""] = jnp.inf,
) -> Hit:
    """Closest intersection of one ray with the scene, over all present geometry groups.

    Args:
        scene: the `Scene`.
        origin: ray origin `(3,)` (offset it with `offset_origin` when it lies on a surface).
        direction: ray direction `(3,)`; `t` counts multiples of it (unit length not required).
        t_max: only hits with `0 < t < t_max` count, shape `()`.

    Returns:
        The `Hit` (`valid` False and `t = inf` when nothing is hit). Batch rays with `jax.vmap`.
    """
    return closest_in_groups(scene.geometry, origin, direction, t_max)


def occluded(
    scene: Scene,
    origin: Float[ArrayLike, "3"],
    direction: Float[ArrayLike, "3"],
    t_max: Float[ArrayLike, ""],
) -> Bool[Array, ""]:
    """Shadow-ray test: True when any primitive is hit with `0 < t < t_max`, shape `()`."""
    return any_in_groups(scene.geometry, origin, direction, t_max)


def visible(
    scene: Scene,
    origin: Float[ArrayLike, "3"],
    target: Float[ArrayLike, "3"],
    normal: Float[ArrayLike, "3"] | None = None,
) -> Bool[Array, ""]:
    """True when the segment from `origin` to `target` (shapes `(3,)`) is unoccluded, `()`.

    The shadow ray is `origin + t (target - origin)` for `0 < t < 1 - shadow_epsilon` (Mitsuba's
    `spawn_ray_to`), so a surface through `target` (e.g. the light being sampled) does not
    occlude it. When `origin` lies on a surface, pass its geometric `normal` `(3,)` and the
    origin is first moved off it with `offset_origin`; without `normal` it is used as is.
    """
    origin = jnp.asarray(origin)
    target = jnp.asarray(target, origin.dtype)
    if normal is not None:
        origin = offset_origin(origin, normal, target - origin)
    t_max = 1.0 - shadow_epsilon(origin.dtype)
    return ~occluded(scene, origin, target - origin, jnp.asarray(t_max, origin.dtype))


def emitted_radiance(scene: Scene, hit: Hit, direction: Float[ArrayLike, "3"]) -> Float[Array, "3"]:
    """Radiance `(3,)` the ray `direction` `(3,)` receives at its closest `hit`.

    Le of the hit primitive toward the ray's origin (0 when it does not emit or is seen from
    its back: emitters are one-sided), or the scene's constant environment on a miss (0 if
    none).
    """
    direction = jnp.asarray(direction, hit.position.dtype)
    emitters = scene.emitters
    sky = jnp.zeros(3, hit.position.dtype)
    if emitters is not None and emitters.environment is not None:
        sky = jnp.asarray(emitters.environment, hit.position.dtype)
    if emitters is None or emitters.num_emitters == 0:
        return jnp.where(hit.valid, jnp.zeros_like(sky), sky)
    emitter = scene.emitter_of[jnp.maximum(hit.primitive, 0)]
    light = emitter_radiance(emitters, jnp.maximum(emitter, 0), hit.position, -direction)
    light = jnp.where(emitter >= 0, light.astype(sky.dtype), 0.0)
    return jnp.where(hit.valid, light, sky)


def incident_radiance(
    scene: Scene,
    origin: Float[ArrayLike, "3"],
    direction: Float[ArrayLike, "3"],
    normal: Float[ArrayLike, "3"] | None = None,
) -> Float[Array, "3"]:
    """Emitted radiance `(3,)` arriving at `origin` from `direction` (shapes `(3,)`), occluded
    by every shape of the scene: `emitted_radiance` at the closest hit.

    As in `visible`, a surface `normal` `(3,)` at `origin` makes the ray start off the surface
    (`offset_origin`). `lambda o, d: incident_radiance(scene, o, d, normal)` is the
    `incident_radiance` callable of the hemisphere irradiance estimators.
    """
    origin = jnp.asarray(origin)
    direction = jnp.asarray(direction, origin.dtype)
    if normal is not None:
        origin = offset_origin(origin, normal, direction)
    return emitted_radiance(scene, closest_hit(scene, origin, direction), direction)


def apply_material(
    scene: Scene, material: Int[ArrayLike, ""], function: Callable[[Any], Any]
) -> Any:
    """`function(m)` for the (unstacked) material module `m` with index `material`.

    Dispatches with `lax.switch` over the kinds present only; a scene with a single kind calls
    `function` directly, so no other kind's code is traced. Each branch runs inside
    `jax.named_scope("material_<ClassName>")`, which names its operations in the jaxpr and the
    lowered program. `function` must return the same pytree structure for every kind.

    Args:
        scene: the `Scene`.
        material: material index, int `()` (e.g. `scene.material_of[hit.primitive]`).
        function: maps one material module to a pytree of arrays.
    """
    if not scene.materials:
        raise ValueError("the scene has no materials.")
    material = jnp.asarray(material)
    slot = scene.material_slot[material]

    def branch(kind: int):
        stack = scene.materials[kind]

        def run(slot):
            with jax.named_scope(f"material_{type(stack).__name__}"):
                return function(select_material(stack, slot))

        return run

    if len(scene.materials) == 1:
        return branch(0)(slot)
    kind = jnp.asarray(np.asarray(scene.material_kind, np.int32))[material]
    return jax.lax.switch(kind, [branch(k) for k in range(len(scene.materials))], slot)


def material_eval(
    scene: Scene,
    material: Int[ArrayLike, ""],
    wo: Float[ArrayLike, "3"],
    wi: Float[ArrayLike, "3"],
) -> Float[Array, "3"]:
    """BRDF value f(wo, wi) per steradian (no cosine) of material `material`, shape `(3,)`.

    `wo`, `wi` are local shading-frame directions `(3,)` (normal +z), pointing away from the
    surface.
    """
    return apply_material(scene, material, lambda m: m.eval(wo, wi))


def material_pdf(
    scene: Scene,
    material: Int[ArrayLike, ""],
    wo: Float[ArrayLike, "3"],
    wi: Float[ArrayLike, "3"],
) -> Float[Array, ""]:
    """Solid-angle density that `material_sample` returns `wi` given `wo`, shape `()`."""
    return apply_material(scene, material, lambda m: m.pdf(wo, wi))


def material_sample(
    scene: Scene,
    material: Int[ArrayLike, ""],
    wo: Float[ArrayLike, "3"],
    u: Float[ArrayLike, " dimension"],
) -> Any:
    """Importance-samples `wi` from material `material`'s `sample(wo, u)`.

    Args:
        u: uniforms of shape `(scene.material_dimension,)`; a kind with a smaller `dimension`
            reads the leading `dimension` entries.

    Returns:
        The materials' `MaterialSample`.
    """
    u = jnp.asarray(u)
    if u.shape != (scene.material_dimension,):
        raise ValueError(f"u must have shape ({scene.material_dimension},), got {u.shape}.")
    return apply_material(scene, material, lambda m: m.sample(wo, u[: type(m).dimension]))


@dataclasses.dataclass(frozen=True)
class SceneObject:
    """One shape of a scene description, for `build_scene`.

    Attributes:
        name: the shape's name (kept as static metadata).
        shape: a `Parallelograms`, `Triangles` or `Spheres` group (all its primitives share
            the material and the emission).
        material: the material module (an unstacked `eqx.Module`; the same Python object on
            several shapes is one material).
        emission: emitted radiance `(3,)` on the side of the normal (outward for spheres), or
            None for a shape that does not emit.
    """

    name: str
    shape: Parallelograms | Triangles | Spheres
    material: Any
    emission: Any = None


def _concatenate(groups: list, kind: type):
    if not groups:
        return None
    fields = [field.name for field in dataclasses.fields(kind)]
    return kind(*(jnp.concatenate([getattr(group, name) for group in groups]) for name in fields))


def build_scene(
    objects: Sequence[SceneObject],
    *,
    camera: Camera | None = None,
    environment: Float[ArrayLike, "3"] | None = None,
    extra_materials: Sequence[Any] = (),
    rectangle_sampling: str = "area",
) -> Scene:
    """Builds a `Scene` from shape descriptions (host-side, not traceable).

    Shapes are grouped by type (parallelograms, then triangles, then spheres, each in the order
    given); materials are numbered in order of first appearance (by identity), then
    `extra_materials` (materials no shape uses, e.g. to make a scene carry more kinds). Every
    emitting primitive is duplicated into an area emitter of `AreaEmitters` (parallelograms ->
    `RectangleLights`, triangles -> `TriangleLights`, spheres -> `SphereLights`), numbered in
    primitive order; `environment` is the constant sky radiance `(3,)` or None;
    `rectangle_sampling` (`"area"` or `"spherical"`) how light sampling picks points on
    rectangle lights (see `Scene`).
    """
    if rectangle_sampling not in ("area", "spherical"):
        raise ValueError(
            f"rectangle_sampling must be 'area' or 'spherical', got {rectangle_sampling!r}."
        )
    if not objects:
        raise ValueError("a scene needs at least one shape.")
    names = [obj.name for obj in objects]
    if len(set(names)) != len(names):
        raise ValueError(f"shape names must be unique, got {names}.")
    materials: list[Any] = []

    def material_index(material) -> int:
        for index, known in enumerate(materials):
            if known is material:
                return index
        materials.append(material)
        return len(materials) - 1

    kinds = (Parallelograms, Triangles, Spheres)
    by_kind: dict[type, list[tuple[int, SceneObject, int]]] = {kind: [] for kind in kinds}
    for position, obj in enumerate(objects):
        if not isinstance(obj.shape, kinds):
            raise ValueError(f"shape {obj.name!r} is not Parallelograms, Triangles or Spheres.")
        by_kind[type(obj.shape)].append((position, obj, material_index(obj.material)))
    for material in extra_materials:
        material_index(material)

    ranges: list[tuple[int, int]] = [(0, 0)] * len(objects)
    material_of, emitter_of, lights = [], [], {kind: [] for kind in kinds}
    first, num_emitters = 0, 0
    for kind in kinds:
        for position, obj, index in by_kind[kind]:
            count = obj.shape.num_primitives
            ranges[position] = (first, count)
            first += count
            material_of += [index] * count
            if obj.emission is None:
                emitter_of += [-1] * count
                continue
            radiance = jnp.asarray(obj.emission)
            if radiance.shape != (3,):
                raise ValueError(f"emission of {obj.name!r} must have shape (3,).")
            emitter_of += list(range(num_emitters, num_emitters + count))
            num_emitters += count
            radiance = jnp.broadcast_to(radiance.astype(_dtype(obj.shape)), (count, 3))
            lights[kind].append((obj.shape, radiance))

    def light_group(kind, light_kind, fields):
        if not lights[kind]:
            return None
        columns = [
            jnp.concatenate([getattr(shape, name) for shape, _ in lights[kind]]) for name in fields
        ]
        return light_kind(*columns, jnp.concatenate([radiance for _, radiance in lights[kind]]))

    emitters = AreaEmitters(
        rectangles=light_group(Parallelograms, RectangleLights, ("origin", "edge1", "edge2")),
        triangles=light_group(Triangles, TriangleLights, ("v0", "v1", "v2")),
        spheres=light_group(Spheres, SphereLights, ("center", "radius")),
        environment=environment,
    )

    kind_classes: list[type] = []
    material_kind, material_slot = [], []
    members: dict[type, list[Any]] = {}
    for material in materials:
        kind = type(material)
        if kind not in kind_classes:
            kind_classes.append(kind)
            members[kind] = []
        material_kind.append(kind_classes.index(kind))
        material_slot.append(len(members[kind]))
        members[kind].append(material)

    groups = [_concatenate([obj.shape for _, obj, _ in by_kind[kind]], kind) for kind in kinds]
    return Scene(
        parallelograms=groups[0],
        triangles=groups[1],
        spheres=groups[2],
        material_of=jnp.asarray(material_of, jnp.int32),
        emitter_of=jnp.asarray(emitter_of, jnp.int32),
        materials=tuple(stack_materials(members[kind]) for kind in kind_classes),
        material_slot=jnp.asarray(material_slot, jnp.int32),
        emitters=emitters,
        camera=camera,
        material_kind=tuple(material_kind),
        shape_names=tuple(names),
        shape_primitives=tuple(ranges),
        rectangle_sampling=rectangle_sampling,
    )


def _dtype(shape) -> Any:
    return jax.tree.leaves(shape)[0].dtype
