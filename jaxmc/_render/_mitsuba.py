"""Export of a `Scene` to Mitsuba 3's scene dictionary (plain Python; Mitsuba not imported)."""

from collections.abc import Callable
from typing import Any

import numpy as np

from ._materials import Lambertian
from ._scene import Scene


def _rgb(value) -> dict:
    return {"type": "rgb", "value": [float(x) for x in np.broadcast_to(value, (3,))]}


def _nested(matrix: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in matrix]


def parallelogram_to_world(origin, edge1, edge2) -> np.ndarray:
    """The `(4, 4)` `to_world` of Mitsuba's `rectangle` ([-1, 1]^2 at local z = 0, normal +z)
    that covers the parallelogram `origin + s edge1 + t edge2`, s, t in [0, 1] (shapes `(3,)`).

    Columns: edge1 / 2, edge2 / 2, the unit normal cross(edge1, edge2) / |...|, and the centre
    origin + (edge1 + edge2) / 2; the normal (Mitsuba transforms it by the inverse transpose)
    is then jaxmc's, so one-sided emission faces the same way.
    """
    origin, edge1, edge2 = (np.asarray(v, np.float64) for v in (origin, edge1, edge2))
    normal = np.cross(edge1, edge2)
    length = np.linalg.norm(normal)
    if not length > 0.0:
        raise ValueError("a parallelogram with parallel edges has no normal.")
    matrix = np.eye(4)
    matrix[:3, 0], matrix[:3, 1], matrix[:3, 2] = edge1 / 2.0, edge2 / 2.0, normal / length
    matrix[:3, 3] = origin + (edge1 + edge2) / 2.0
    return matrix


def mitsuba_dict(
    scene: Scene,
    *,
    integrator: str = "path",
    max_depth: int = 8,
    rr_depth: int = 5,
    spp: int = 64,
    sampler: str = "independent",
    seed: int = 0,
    transform: Callable[[list[list[float]]], Any] | None = None,
) -> dict:
    """Mitsuba 3's scene dictionary of `scene` (host-side), for `mi.load_dict`.

    Every parallelogram primitive becomes a `rectangle` (see `parallelogram_to_world`), every
    sphere a `sphere` (`center`, `radius`); the Lambertian materials the shapes use become
    `diffuse` BSDFs (ids `material_<index>`, referenced by the shapes); an emitting primitive
    gets a one-sided `area` emitter of its radiance, the constant environment a `constant`
    emitter. The sensor is a `perspective` camera (the camera's `to_world`, fov, fov_axis) with
    a box-filtered RGB `hdrfilm` of the camera's size and a `sampler` of `spp` samples and
    `seed`; the integrator is `{"type": integrator, "max_depth": max_depth, "rr_depth":
    rr_depth}`. Shape ids are the
    scene's shape names, with `_<i>` appended for the i-th primitive of a multi-primitive shape.

    Args:
        transform: applied to every `(4, 4)` matrix, given as a nested list (row-major); Mitsuba
            needs `transform=mi.ScalarTransform4f`. None keeps the nested lists (e.g. for JSON).

    Returns:
        A dict of str, int, float, lists and dicts (and whatever `transform` returns).

    Raises:
        ValueError: no camera, triangles or disk lights (not covered), or a material other
            than Lambertian (the message names its kind).
    """
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a jaxmc.render.Scene, got {type(scene).__name__}.")
    if scene.camera is None:
        raise ValueError("mitsuba_dict needs a scene with a camera.")
    if scene.triangles is not None:
        raise ValueError("mitsuba_dict covers parallelograms and spheres, not triangles.")
    emitters = scene.emitters
    if emitters is not None and emitters.disks is not None:
        raise ValueError("mitsuba_dict covers emitting shapes and a constant environment, not "
                         "disk lights.")  # fmt: skip
    matrix = transform if transform is not None else (lambda rows: rows)
    camera = scene.camera
    result: dict[str, Any] = {
        "type": "scene",
        "integrator": {"type": integrator, "max_depth": int(max_depth), "rr_depth": int(rr_depth)},
        "sensor": {
            "type": "perspective",
            "fov": float(camera.fov_degrees),
            "fov_axis": camera.fov_axis,
            "to_world": matrix(_nested(np.asarray(camera.to_world, np.float64))),
            "film": {
                "type": "hdrfilm",
                "width": camera.width,
                "height": camera.height,
                "rfilter": {"type": "box"},
                "pixel_format": "rgb",
            },
            "sampler": {"type": sampler, "sample_count": int(spp), "seed": int(seed)},
        },
    }
    material_of = np.asarray(scene.material_of)
    for index in sorted(set(material_of.tolist())):  # materials no shape uses are left out
        stack = scene.materials[scene.material_kind[index]]
        if not isinstance(stack, Lambertian):
            raise ValueError(
                f"mitsuba_dict covers Lambertian materials only; material {index} is "
                f"{type(stack).__name__}."
            )
        reflectance = np.asarray(stack.reflectance)[int(scene.material_slot[index])]
        result[f"material_{index}"] = {"type": "diffuse", "reflectance": _rgb(reflectance)}
    radiance = np.zeros((0, 3))
    if emitters is not None and emitters.num_emitters:
        radiance = np.concatenate(
            [np.asarray(group.radiance, np.float64) for _, _, group in emitters.groups()]
        )
    emitter_of = np.asarray(scene.emitter_of)
    num_parallelograms = 0 if scene.parallelograms is None else scene.parallelograms.num_primitives
    for name, (first, count) in zip(scene.shape_names, scene.shape_primitives):
        for offset in range(count):
            primitive = first + offset
            if primitive < num_parallelograms:
                group = scene.parallelograms
                rows = parallelogram_to_world(
                    group.origin[primitive], group.edge1[primitive], group.edge2[primitive]
                )
                shape: dict[str, Any] = {"type": "rectangle", "to_world": matrix(_nested(rows))}
            else:
                index = primitive - num_parallelograms
                center = np.asarray(scene.spheres.center[index], np.float64)
                shape = {
                    "type": "sphere",
                    "center": [float(x) for x in center],
                    "radius": float(scene.spheres.radius[index]),
                }
            shape["bsdf"] = {"type": "ref", "id": f"material_{int(material_of[primitive])}"}
            if emitter_of[primitive] >= 0:
                shape["emitter"] = {
                    "type": "area",
                    "radiance": _rgb(radiance[int(emitter_of[primitive])]),
                }
            result[name if count == 1 else f"{name}_{offset}"] = shape
    if emitters is not None and emitters.environment is not None:
        result["environment"] = {"type": "constant", "radiance": _rgb(emitters.environment)}
    return result
