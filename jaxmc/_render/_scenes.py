"""Built-in scenes: Mitsuba 3's Cornell box, a soft-shadow scene and a closed furnace."""

from collections.abc import Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np

from ._camera import Camera
from ._camera import look_at as look_at_matrix
from ._geometry import cube, rectangle, triangle_mesh
from ._materials import Lambertian
from ._scene import Scene, SceneObject, build_scene

# Mitsuba 3.9.1 `mi.cornell_box()`, every transform written out as a row-major 4x4 `to_world`
# (copied from the scene dictionary; see docs/render_scenes.md).
CORNELL_BOX_CAMERA = np.array(
    [
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, 0.99999994, 0.0, 0.0],
        [0.0, 0.0, -0.99999994, 3.9000001],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
CORNELL_BOX_FOV = 39.3077  # degrees across the smaller image axis
CORNELL_BOX_SIZE = (256, 256)  # (width, height)
CORNELL_BOX_COLORS = {
    "white": (0.885809, 0.698859, 0.666422),
    "green": (0.105421, 0.37798, 0.076425),
    "red": (0.570068, 0.0430135, 0.0443706),
}
CORNELL_BOX_RADIANCE = (18.387, 13.9873, 6.75357)
CORNELL_BOX_SHAPES = (
    # (name, type, bsdf, emits, to_world), in the dictionary's order.
    (
        "light",
        "rectangle",
        "white",
        True,
        [[0.22999999, 0.0, 0.0, 0.0], [0.0, -1e-08, -0.19, 0.99000001], [0.0, 0.19, -1e-08, 0.01]],
    ),
    (
        "floor",
        "rectangle",
        "white",
        False,
        [[0.99999994, 0.0, 0.0, 0.0], [0.0, -4e-08, 1.0, -1.0], [0.0, -1.0, -4e-08, 0.0]],
    ),
    (
        "ceiling",
        "rectangle",
        "white",
        False,
        [[0.99999994, 0.0, 0.0, 0.0], [0.0, -4e-08, -1.0, 1.0], [0.0, 1.0, -4e-08, 0.0]],
    ),
    (
        "back",
        "rectangle",
        "white",
        False,
        [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0]],
    ),
    (
        "green-wall",
        "rectangle",
        "green",
        False,
        [[-4e-08, 0.0, -1.0, 1.0], [0.0, 0.99999994, 0.0, 0.0], [1.0, 0.0, -4e-08, 0.0]],
    ),
    (
        "red-wall",
        "rectangle",
        "red",
        False,
        [[-4e-08, 0.0, 1.0, -1.0], [0.0, 0.99999994, 0.0, 0.0], [-1.0, 0.0, -4e-08, 0.0]],
    ),
    (
        "small-box",
        "cube",
        "white",
        False,
        [
            [0.28689146, 0.0, -0.08771151, 0.33500001],
            [0.0, 0.30000001, 0.0, -0.69999999],
            [0.08771151, 0.0, 0.28689146, 0.38],
        ],
    ),
    (
        "large-box",
        "cube",
        "white",
        False,
        [
            [0.28490975, 0.0, 0.09394914, -0.33000001],
            [0.0, 0.61000001, 0.0, -0.40000001],
            [-0.09394914, 0.0, 0.28490975, -0.28],
        ],
    ),
)


def _affine(rows) -> np.ndarray:
    return np.vstack([np.asarray(rows, np.float64), [0.0, 0.0, 0.0, 1.0]])


def _scene_camera(
    default_to_world: np.ndarray,
    default_fov: float,
    default_size: tuple[int, int],
    *,
    camera: Camera | None,
    look_at: Sequence[Any] | None,
    to_world: Any,
    fov: float | None,
    width: int | None,
    height: int | None,
    dtype,
) -> Camera:
    """The built-in scene's camera: `camera` as given, else the default pose and field of view
    with any of `look_at` / `to_world` / `fov` replacing them, at `width` x `height`."""
    if camera is not None:
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a jaxmc.render.Camera, got {type(camera).__name__}.")
        given = [name for name, value in (("look_at", look_at), ("to_world", to_world),
                                          ("fov", fov)) if value is not None]  # fmt: skip
        if given:
            raise ValueError(
                f"pass either camera= or {'/'.join(given)}=, not both: a Camera already holds its "
                "pose and field of view."
            )
        for name, value, own in (("width", width, camera.width), ("height", height, camera.height)):
            if value is not None and value != own:
                raise ValueError(
                    f"{name}={value} disagrees with the camera's {name} {own}; the image size "
                    f"is the camera's (leave {name} out, or build the Camera at that size)."
                )
        if camera.to_world.dtype != dtype:
            raise ValueError(
                f"the camera's dtype {camera.to_world.dtype} is not the scene's {dtype}; build "
                f"the Camera with dtype={dtype}."
            )
        return camera
    if look_at is not None and to_world is not None:
        raise ValueError("pass look_at=(origin, target, up) or to_world=, not both.")
    if look_at is not None:
        if len(look_at) != 3:
            raise ValueError(f"look_at must be (origin, target, up), got {len(look_at)} items.")
        default_to_world = look_at_matrix(*look_at)
    elif to_world is not None:
        default_to_world = to_world
    width = default_size[0] if width is None else width
    height = default_size[1] if height is None else height
    fov = default_fov if fov is None else fov
    return Camera(default_to_world, fov, width, height, "smaller", dtype=dtype)


def cornell_box(
    *,
    width: int | None = None,
    height: int | None = None,
    camera: Camera | None = None,
    look_at: Sequence[Any] | None = None,
    to_world: Any = None,
    fov: float | None = None,
    extra_materials: Sequence[Any] = (),
    light_gap: float | None = None,
    rectangle_sampling: str = "area",
    dtype=None,
) -> Scene:
    """Mitsuba 3's `mi.cornell_box()`: 8 shapes (5 walls, the light, 2 boxes; 18 parallelograms).

    Diffuse materials `white`, `green`, `red` (linear RGB reflectance), a one-sided rectangular
    area light (also white diffuse) emitting downward with radiance (18.387, 13.9873, 6.75357),
    and a perspective camera at z = 3.9 looking along -z with a 39.3077 degree field of view on
    the smaller axis (Mitsuba renders it at 256 x 256). Shapes keep Mitsuba's names and order.

    Args:
        width: image width in pixels (default 256, or the camera's).
        height: image height in pixels (default 256, or the camera's).
        camera: the scene's `Camera`, used as given (then the image size is the camera's; a
            `width`/`height` that differs from it, or `look_at`/`to_world`/`fov` beside it, is a
            ValueError). Its dtype must be the scene's.
        look_at: `(origin, target, up)` of a pinhole camera replacing the default pose (as
            `jaxmc.render.look_at`); not with `to_world`.
        to_world: camera-to-world `(4, 4)` transform replacing the default pose (see `Camera`).
        fov: full field of view in degrees across the smaller image axis, replacing the default.
        extra_materials: materials no shape uses, appended after white, green, red (to make the
            scene carry more kinds, e.g. for benchmarks; see `build_scene`).
        light_gap: None for Mitsuba's light (at y = 0.99, facing down); a float `g` in
            (0, 1) turns the same rectangle over to face the ceiling, `g` below it (at
            y = 1 - g): the room is then lit only by the ceiling's reflection (through the gap
            between the light and the ceiling), and light sampling from the room finds only the
            light's non-emitting back, the indirect-lighting case of path guiding
            (`jaxmc.guide`). Everything else is unchanged.
        rectangle_sampling: how light sampling picks points on the light (`Scene`): `"area"`
            (Mitsuba's) or `"spherical"` (solid angle; it pays where the light is close to a
            surface, as with a small `light_gap`).
        dtype: float dtype of the arrays; None for the default float.
    """
    dtype = jnp.zeros((), dtype).dtype
    shapes = CORNELL_BOX_SHAPES
    if light_gap is not None:
        if not 0.0 < float(light_gap) < 1.0:
            raise ValueError(f"light_gap must be in (0, 1), got {light_gap!r}.")
        shapes = ((*CORNELL_BOX_SHAPES[0][:4], _ceiling_light_rows(float(light_gap))),)
        shapes += CORNELL_BOX_SHAPES[1:]
    materials = {
        name: Lambertian(jnp.asarray(color, dtype)) for name, color in CORNELL_BOX_COLORS.items()
    }
    objects = []
    for name, kind, bsdf, emits, rows in shapes:
        builder = rectangle if kind == "rectangle" else cube
        shape = builder(_affine(rows), dtype=dtype)
        emission = jnp.asarray(CORNELL_BOX_RADIANCE, dtype) if emits else None
        objects.append(SceneObject(name, shape, materials[bsdf], emission))
    camera = _scene_camera(
        CORNELL_BOX_CAMERA, CORNELL_BOX_FOV, CORNELL_BOX_SIZE, camera=camera, look_at=look_at,
        to_world=to_world, fov=fov, width=width, height=height, dtype=dtype,
    )  # fmt: skip
    return build_scene(
        objects, camera=camera, extra_materials=extra_materials,
        rectangle_sampling=rectangle_sampling,
    )  # fmt: skip


def _ceiling_light_rows(gap: float) -> list[list[float]]:
    # Mitsuba's light rectangle (half sizes 0.23 x 0.19) with local +z to world +y and local
    # y to world -z (a proper rotation), centred at y = 1 - gap.
    return [[0.23, 0.0, 0.0, 0.0], [0.0, 0.0, 0.19, 1.0 - gap], [0.0, -0.19, 0.0, 0.01]]


def _translate_scale(center, half_sizes, rotation=np.eye(3)) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = np.asarray(rotation, np.float64) @ np.diag(half_sizes)
    matrix[:3, 3] = center
    return matrix


_SOFT_SHADOW_CAMERA = look_at_matrix((0, 2.5, 4), (0, 0.4, 0), (0, 1, 0))

# Local +z of a rectangle to world +y (ground, facing up) and to world -y (light, facing down).
_FACE_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_FACE_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def soft_shadow_scene(
    *,
    light_size: float = 1.0,
    light_power: float = 4.0,
    light_height: float = 3.0,
    occluder_size: float = 0.6,
    occluder_height: float = 1.0,
    ground_material: Any = None,
    occluder_material: Any = None,
    width: int | None = None,
    height: int | None = None,
    camera: Camera | None = None,
    look_at: Sequence[Any] | None = None,
    to_world: Any = None,
    fov: float | None = None,
    dtype=None,
) -> Scene:
    """A square area light above a square occluder above a ground plane (penumbra studies).

    The ground is the square [-4, 4]^2 in the plane y = 0 facing +y; the occluder is a
    horizontal square of side `occluder_size` centred at (0, occluder_height, 0) (two-sided for
    rays, normal +y); the light is a one-sided square of side `light_size` centred at
    (0, light_height, 0) facing down, with radiance `light_power / light_size^2` (grey), so its
    power stays fixed while its size sets the width of the penumbra. The camera looks from
    (0, 2.5, 4) at (0, 0.4, 0) with a 50 degree field of view on the smaller axis.

    Args:
        light_size: the side of the square light.
        light_power: the light's radiance times its area (its radiance is
            `light_power / light_size^2`).
        light_height: the height of the light's centre above the ground.
        occluder_size: the side of the square occluder.
        occluder_height: the height of the occluder's centre above the ground.
        ground_material: the ground's material (default: grey `Lambertian(0.5)`).
        occluder_material: the occluder's material (default: grey `Lambertian(0.8)`).
        width: image width in pixels (default 256, or the camera's).
        height: image height in pixels (default 192, or the camera's).
        camera: the scene's `Camera`, used as given (then the image size is the camera's; a
            `width`/`height` that differs from it, or `look_at`/`to_world`/`fov` beside it, is a
            ValueError). Its dtype must be the scene's.
        look_at: `(origin, target, up)` of a pinhole camera replacing the default pose (as
            `jaxmc.render.look_at`); not with `to_world`.
        to_world: camera-to-world `(4, 4)` transform replacing the default pose (see `Camera`).
        fov: full field of view in degrees across the smaller image axis, replacing the default.
        dtype: float dtype; None for the default float.
    """
    if not 0.0 < occluder_height < light_height:
        raise ValueError("need 0 < occluder_height < light_height.")
    if light_size <= 0.0 or occluder_size <= 0.0 or light_power <= 0.0:
        raise ValueError("light_size, occluder_size and light_power must be positive.")
    dtype = jnp.zeros((), dtype).dtype
    if ground_material is None:
        ground_material = Lambertian(jnp.asarray(0.5, dtype))
    if occluder_material is None:
        occluder_material = Lambertian(jnp.asarray(0.8, dtype))
    half_light, half_occluder = light_size / 2.0, occluder_size / 2.0
    ground = rectangle(_translate_scale((0, 0, 0), (4, 4, 1), _FACE_UP), dtype=dtype)
    occluder = rectangle(
        _translate_scale((0, occluder_height, 0), (half_occluder, half_occluder, 1), _FACE_UP),
        dtype=dtype,
    )
    light = rectangle(
        _translate_scale((0, light_height, 0), (half_light, half_light, 1), _FACE_DOWN),
        dtype=dtype,
    )
    radiance = jnp.full((3,), light_power / light_size**2, dtype)
    camera = _scene_camera(
        _SOFT_SHADOW_CAMERA, 50.0, (256, 192), camera=camera, look_at=look_at,
        to_world=to_world, fov=fov, width=width, height=height, dtype=dtype,
    )  # fmt: skip
    return build_scene(
        [
            SceneObject("ground", ground, ground_material),
            SceneObject("occluder", occluder, occluder_material),
            SceneObject("light", light, Lambertian(jnp.zeros((), dtype)), radiance),
        ],
        camera=camera,
    )


def icosphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: vertices `(V, 3)` float64 and faces `(F, 3)` int with outward winding.

    `F = 20 * 4^subdivisions` (each subdivision splits every triangle into four and projects
    the new vertices onto the unit sphere).
    """
    golden = (1.0 + 5.0**0.5) / 2.0
    vertices = [
        (-1, golden, 0), (1, golden, 0), (-1, -golden, 0), (1, -golden, 0),
        (0, -1, golden), (0, 1, golden), (0, -1, -golden), (0, 1, -golden),
        (golden, 0, -1), (golden, 0, 1), (-golden, 0, -1), (-golden, 0, 1),
    ]  # fmt: skip
    faces = [
        (0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11),
        (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8),
        (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9),
        (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1),
    ]  # fmt: skip
    points = [np.asarray(v, np.float64) / np.linalg.norm(v) for v in vertices]
    for _ in range(subdivisions):
        midpoints: dict[tuple[int, int], int] = {}

        def middle(i: int, j: int) -> int:
            key = (min(i, j), max(i, j))
            if key not in midpoints:
                point = points[i] + points[j]
                points.append(point / np.linalg.norm(point))
                midpoints[key] = len(points) - 1
            return midpoints[key]

        refined = []
        for a, b, c in faces:
            ab, bc, ca = middle(a, b), middle(b, c), middle(c, a)
            refined += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = refined
    return np.stack(points), np.asarray(faces, np.int32)


def furnace_sphere(
    albedo: Any = 0.5,
    emission: Any = 1.0,
    *,
    radius: float = 1.0,
    subdivisions: int = 2,
    width: int | None = None,
    height: int | None = None,
    camera: Camera | None = None,
    look_at: Sequence[Any] | None = None,
    to_world: Any = None,
    fov: float | None = None,
    dtype=None,
) -> Scene:
    """A closed furnace: the inside of a diffuse, uniformly emitting sphere.

    The sphere is an icosphere mesh (`20 * 4^subdivisions` triangles) wound so that its normals
    face the centre; every triangle is a `Lambertian(albedo)` surface and a one-sided triangle
    light emitting `emission` toward the inside. A mesh rather than a sphere primitive because
    sphere lights emit outward only. The radiance everywhere inside a closed enclosure of
    uniform albedo `a` and emission `Le` is `Le / (1 - a)` (any closed shape), which is the
    furnace test. The camera sits at the centre looking along +z (60 degree field of view).

    Args:
        albedo: reflectance in [0, 1), scalar or RGB (3,).
        emission: emitted radiance, scalar or RGB (3,).
        radius: the sphere's radius.
        subdivisions: mesh refinement level.
        width: image width in pixels (default 32, or the camera's).
        height: image height in pixels (default 32, or the camera's).
        camera: the scene's `Camera`, used as given (then the image size is the camera's; a
            `width`/`height` that differs from it, or `look_at`/`to_world`/`fov` beside it, is a
            ValueError). Its dtype must be the scene's.
        look_at: `(origin, target, up)` of a pinhole camera replacing the default pose (as
            `jaxmc.render.look_at`); not with `to_world`.
        to_world: camera-to-world `(4, 4)` transform replacing the default pose (see `Camera`).
        fov: full field of view in degrees across the smaller image axis, replacing the default.
        dtype: float dtype, None for the default float.
    """
    dtype = jnp.zeros((), dtype).dtype
    vertices, faces = icosphere(subdivisions)
    # Reversed winding: the normals (and the emitting side) face the centre.
    shape = triangle_mesh(radius * vertices, faces[:, ::-1], dtype=dtype)
    material = Lambertian(jnp.broadcast_to(jnp.asarray(albedo, dtype), (3,)))
    radiance = jnp.broadcast_to(jnp.asarray(emission, dtype), (3,))
    camera = _scene_camera(
        np.eye(4), 60.0, (32, 32), camera=camera, look_at=look_at, to_world=to_world, fov=fov,
        width=width, height=height, dtype=dtype,
    )  # fmt: skip
    return build_scene([SceneObject("sphere", shape, material, radiance)], camera=camera)
