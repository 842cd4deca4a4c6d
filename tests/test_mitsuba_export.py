"""`render.mitsuba_dict`: the exported Mitsuba 3 scene dictionary (Mitsuba itself not needed)."""

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from jaxmc import render

CORNELL_JSON = Path(__file__).resolve().parent / "data" / "cornell_box.mitsuba.json"
SQUARE = np.array([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1], [-1, 1, 0, 1]], np.float64)
# The faces of Mitsuba's cube [-1, 1]^3 as (4, 4) homogeneous corners: axis, side.
CUBE_FACES = [
    np.array([np.insert(np.insert(c, axis, side), 3, 1.0) for c in SQUARE[:, :2]])
    for axis in range(3)
    for side in (-1.0, 1.0)
]


def _corners(to_world) -> np.ndarray:
    """World corners `(4, 3)` of Mitsuba's rectangle moved by `to_world`."""
    return (SQUARE @ np.asarray(to_world, np.float64).T)[:, :3]


def _shapes(description: dict) -> dict:
    return {
        name: entry
        for name, entry in description.items()
        if isinstance(entry, dict) and entry.get("type") in ("rectangle", "cube", "sphere")
    }


def _same_corners(a: np.ndarray, b: np.ndarray, atol: float = 1e-6) -> bool:
    distances = np.linalg.norm(a[:, None] - b[None], axis=-1)
    return bool(distances.min(axis=1).max() < atol and distances.min(axis=0).max() < atol)


def test_rectangles_cover_every_primitive():
    scene = render.cornell_box()
    exported = render.mitsuba_dict(scene)
    group = scene.parallelograms
    origin, edge1, edge2 = (
        np.asarray(a, np.float64) for a in (group.origin, group.edge1, group.edge2)
    )
    shapes = _shapes(exported)
    assert len(shapes) == scene.num_primitives == 18
    for name, (first, count) in zip(scene.shape_names, scene.shape_primitives):
        for offset in range(count):
            entry = shapes[name if count == 1 else f"{name}_{offset}"]
            i = first + offset
            assert entry["type"] == "rectangle"
            matrix = np.asarray(entry["to_world"])
            expected = [
                origin[i],
                origin[i] + edge1[i],
                origin[i] + edge1[i] + edge2[i],
                origin[i] + edge2[i],
            ]
            np.testing.assert_allclose(_corners(matrix), expected, atol=1e-6)
            normal = np.cross(edge1[i], edge2[i])
            np.testing.assert_allclose(matrix[:3, 2], normal / np.linalg.norm(normal), atol=1e-6)
            np.testing.assert_array_equal(matrix[3], [0, 0, 0, 1])
    json.dumps(exported)  # plain data without a transform


def test_cornell_box_reproduces_the_mitsuba_dictionary():
    description = json.loads(CORNELL_JSON.read_text())
    exported = render.mitsuba_dict(render.cornell_box())
    # Geometry: the world-space rectangles (a cube is 6) are the same set.
    reference = []
    for entry in _shapes(description).values():
        matrix = np.asarray(entry["to_world"]["matrix4x4"], np.float64)
        faces = [SQUARE] if entry["type"] == "rectangle" else CUBE_FACES
        reference += [(face @ matrix.T)[:, :3] for face in faces]
    ours = [_corners(entry["to_world"]) for entry in _shapes(exported).values()]
    assert len(reference) == len(ours) == 18
    matches = [[j for j, b in enumerate(ours) if _same_corners(a, b)] for a in reference]
    assert all(len(found) == 1 for found in matches), matches
    assert sorted(found[0] for found in matches) == list(range(18))
    # Camera and film.
    sensor, theirs = exported["sensor"], description["sensor"]
    np.testing.assert_allclose(sensor["to_world"], theirs["to_world"]["matrix4x4"], atol=1e-7)
    assert sensor["type"] == "perspective" and sensor["fov_axis"] == "smaller"
    assert sensor["fov"] == pytest.approx(theirs["fov"])
    film = sensor["film"]
    assert (film["width"], film["height"]) == (theirs["film"]["width"], theirs["film"]["height"])
    assert film["type"] == "hdrfilm" and film["rfilter"] == {"type": "box"}
    assert film["pixel_format"] == "rgb"
    # Materials and emission, shape by shape (ids "<name>" or "<name>_<face>").
    for name, entry in _shapes(exported).items():
        source = description[name.rsplit("_", 1)[0] if name not in description else name]
        colour = exported[entry["bsdf"]["id"]]
        assert colour["type"] == "diffuse" and colour["reflectance"]["type"] == "rgb"
        expected = description[source["bsdf"]["id"]]["reflectance"]["value"]
        np.testing.assert_allclose(colour["reflectance"]["value"], expected, rtol=1e-6)
        assert ("emitter" in entry) == ("emitter" in source), name
        if "emitter" in entry:
            assert entry["emitter"]["type"] == "area"
            np.testing.assert_allclose(
                entry["emitter"]["radiance"]["value"],
                source["emitter"]["radiance"]["value"],
                rtol=1e-6,
            )
    assert "environment" not in exported


def test_integrator_sampler_and_transform():
    calls = []

    def transform(rows):
        calls.append(rows)
        return ("matrix", len(calls))

    exported = render.mitsuba_dict(
        render.cornell_box(width=32, height=16),
        integrator="volpath",
        max_depth=3,
        rr_depth=2,
        spp=16,
        sampler="stratified",
        seed=5,
        transform=transform,
    )
    assert exported["integrator"] == {"type": "volpath", "max_depth": 3, "rr_depth": 2}
    assert exported["sensor"]["sampler"] == {"type": "stratified", "sample_count": 16, "seed": 5}
    assert (exported["sensor"]["film"]["width"], exported["sensor"]["film"]["height"]) == (32, 16)
    assert len(calls) == 19  # the camera and 18 rectangles, each as a nested 4x4 list
    assert all(len(rows) == 4 and all(len(row) == 4 for row in rows) for rows in calls)
    assert exported["sensor"]["to_world"] == ("matrix", 1)


def test_ceiling_light_faces_up_at_0_9():
    exported = render.mitsuba_dict(render.cornell_box(light_gap=0.1))
    light = exported["light"]
    matrix = np.asarray(light["to_world"])
    np.testing.assert_allclose(matrix[:3, 2], [0, 1, 0], atol=1e-7)
    np.testing.assert_allclose(_corners(matrix)[:, 1], 0.9, atol=1e-7)
    np.testing.assert_allclose(np.ptp(_corners(matrix), axis=0), [0.46, 0, 0.38], atol=1e-7)
    assert light["emitter"]["type"] == "area"
    assert [name for name, entry in exported.items() if "emitter" in entry] == ["light"]


def test_spheres_and_environment():
    ball = render.SceneObject(
        "ball",
        render.sphere([0.1, 0.2, 0.3], 0.5),
        render.Lambertian(0.25),
        jnp.array([1.0, 2.0, 3.0]),
    )
    floor = render.SceneObject("floor", render.rectangle(), render.Lambertian(0.5))
    camera = render.Camera(render.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0)), 40.0, 8, 8)
    scene = render.build_scene([ball, floor], camera=camera, environment=jnp.array([0.1, 0.2, 0.3]))
    exported = render.mitsuba_dict(scene)
    assert exported["ball"]["type"] == "sphere"
    np.testing.assert_allclose(exported["ball"]["center"], [0.1, 0.2, 0.3], rtol=1e-6)
    assert exported["ball"]["radius"] == pytest.approx(0.5)
    np.testing.assert_allclose(exported["ball"]["emitter"]["radiance"]["value"], [1, 2, 3])
    np.testing.assert_allclose(
        exported[exported["ball"]["bsdf"]["id"]]["reflectance"]["value"], [0.25] * 3
    )
    assert "emitter" not in exported["floor"]
    np.testing.assert_allclose(
        _corners(exported["floor"]["to_world"]),
        [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
        atol=1e-7,
    )
    assert exported["environment"]["type"] == "constant"
    np.testing.assert_allclose(
        exported["environment"]["radiance"]["value"], [0.1, 0.2, 0.3], rtol=1e-6
    )


@pytest.mark.parametrize(
    "material, kind", [(render.Mirror(0.9), "Mirror"), (render.GGX(0.3, 0.9), "GGX")]
)
def test_other_materials_raise(material, kind):
    scene = render.soft_shadow_scene(ground_material=material, width=4, height=4)
    with pytest.raises(ValueError, match=kind):
        render.mitsuba_dict(scene)
    # A material that no shape uses (extra_materials) is left out.
    exported = render.mitsuba_dict(render.cornell_box(extra_materials=[material]))
    assert [name for name in exported if name.startswith("material_")] == [
        "material_0",
        "material_1",
        "material_2",
    ]


def test_no_camera_and_triangles_raise():
    square = render.SceneObject("square", render.rectangle(), render.Lambertian(0.5))
    with pytest.raises(ValueError, match="camera"):
        render.mitsuba_dict(render.build_scene([square]))
    camera = render.Camera(np.eye(4), 40.0, 4, 4)
    mesh = render.SceneObject("mesh", render.cube_triangles(), render.Lambertian(0.5))
    with pytest.raises(ValueError, match="parallelograms and spheres"):
        render.mitsuba_dict(render.build_scene([mesh], camera=camera))
