"""Tests of jaxmc.render's geometry, scene, camera, built-in scenes and image I/O."""

import json
import math
from pathlib import Path

import jax
import jax.extend
import jax.numpy as jnp
import matplotlib.image
import numpy as np
import pytest

from jaxmc import render
from jaxmc._render._materials import GGX, Lambertian, Mirror, Phong

CORNELL_JSON = Path(__file__).resolve().parent / "data" / "cornell_box.mitsuba.json"


# One compiled batch query per scene structure (eager vmap would dispatch op by op).
_trace = jax.jit(jax.vmap(render.closest_hit, in_axes=(None, 0, 0)))
_offset = jax.jit(jax.vmap(render.offset_origin))
_closest = jax.jit(render.closest_hit)


def _scene(*objects, **kwargs):
    return render.build_scene(list(objects), **kwargs)


def _object(name, shape, material=None, emission=None):
    return render.SceneObject(name, shape, material or Lambertian(0.5), emission)


def _hit(scene, origin, direction, t_max=jnp.inf):
    dtype = jnp.zeros(()).dtype
    return _closest(
        scene, jnp.asarray(origin, dtype), jnp.asarray(direction, dtype), jnp.asarray(t_max, dtype)
    )


# --- Ray-shape intersection against hand-computed answers ---------------------------------------


def test_parallelogram_hits_edges_backfaces_and_t_max(dtype):
    square = render.Parallelograms(
        jnp.zeros((1, 3), dtype), jnp.array([[1.0, 0, 0]], dtype), jnp.array([[0, 1.0, 0]], dtype)
    )
    scene = _scene(_object("square", square))
    hit = _hit(scene, [0.25, 0.5, 2.0], [0, 0, -1])
    assert hit.valid and hit.primitive == 0
    np.testing.assert_allclose(hit.t, 2.0)
    np.testing.assert_allclose(hit.position, [0.25, 0.5, 0.0], atol=1e-7)
    np.testing.assert_allclose(hit.normal, [0, 0, 1])
    # Edges and corners are inside (closed parameter square); just outside misses.
    for x, y in [(1.0, 0.5), (0.0, 0.0), (1.0, 1.0), (0.5, 0.0)]:
        assert _hit(scene, [x, y, 1.0], [0, 0, -1]).valid
    for x, y in [(1.001, 0.5), (-0.001, 0.5), (0.5, 1.001), (0.5, -0.001)]:
        assert not _hit(scene, [x, y, 1.0], [0, 0, -1]).valid
    # Backface: hit from below; the normal stays the geometric +z.
    below = _hit(scene, [0.5, 0.5, -3.0], [0, 0, 2.0])
    assert below.valid
    np.testing.assert_allclose(below.t, 1.5)  # t counts multiples of the unnormalised direction
    np.testing.assert_allclose(below.normal, [0, 0, 1])
    # Oblique ray: origin (0, 0, 1), direction (0.5, 0.25, -1) -> t = 1, point (0.5, 0.25, 0).
    oblique = _hit(scene, [0.0, 0.0, 1.0], [0.5, 0.25, -1.0])
    np.testing.assert_allclose(oblique.t, 1.0, rtol=1e-6)
    np.testing.assert_allclose(oblique.position, [0.5, 0.25, 0.0], atol=1e-6)
    # t_max is exclusive; behind the origin and parallel rays miss.
    assert not _hit(scene, [0.5, 0.5, 2.0], [0, 0, -1], t_max=2.0).valid
    assert _hit(scene, [0.5, 0.5, 2.0], [0, 0, -1], t_max=2.0001).valid
    assert not _hit(scene, [0.5, 0.5, 2.0], [0, 0, 1]).valid
    assert not _hit(scene, [0.5, 0.5, 0.0], [1, 0, 0]).valid
    miss = _hit(scene, [5.0, 5.0, 1.0], [0, 0, -1])
    assert miss.t == jnp.inf and miss.primitive == -1


def test_triangle_hits_and_edges(dtype):
    triangle = render.Triangles(
        jnp.array([[0.0, 0, 0]], dtype), jnp.array([[2.0, 0, 0]], dtype), jnp.array([[0, 2.0, 0]])
    )
    scene = _scene(_object("triangle", triangle))
    hit = _hit(scene, [0.5, 0.5, 1.0], [0, 0, -1])
    assert hit.valid and hit.t == 1.0
    np.testing.assert_allclose(hit.normal, [0, 0, 1])
    assert _hit(scene, [1.0, 1.0, 1.0], [0, 0, -1]).valid  # on the hypotenuse
    assert not _hit(scene, [1.001, 1.0, 1.0], [0, 0, -1]).valid
    assert not _hit(scene, [-0.001, 1.0, 1.0], [0, 0, -1]).valid
    back = _hit(scene, [0.5, 0.25, -4.0], [0, 0, 1])
    assert back.valid and back.t == 4.0
    np.testing.assert_allclose(back.position, [0.5, 0.25, 0.0], atol=1e-6)
    np.testing.assert_allclose(back.normal, [0, 0, 1])


def test_sphere_hits_from_outside_inside_and_tangent(dtype):
    spheres = render.Spheres(jnp.array([[0.0, 0.0, 0.0]], dtype), jnp.array([2.0], dtype))
    scene = _scene(_object("ball", spheres))
    outside = _hit(scene, [0.0, 0.0, 10.0], [0, 0, -1])
    np.testing.assert_allclose(outside.t, 8.0)
    np.testing.assert_allclose(outside.normal, [0, 0, 1], atol=1e-7)
    inside = _hit(scene, [0.0, 1.0, 0.0], [1, 0, 0])  # exit point (sqrt(3), 1, 0)
    np.testing.assert_allclose(inside.t, math.sqrt(3.0), rtol=1e-6)
    np.testing.assert_allclose(inside.normal, [math.sqrt(3.0) / 2, 0.5, 0.0], rtol=1e-6)
    np.testing.assert_allclose(jnp.linalg.norm(inside.position), 2.0, rtol=1e-6)
    scaled = _hit(scene, [0.0, 0.0, 10.0], [0, 0, -4.0])  # unnormalised direction
    np.testing.assert_allclose(scaled.t, 2.0)
    assert not _hit(scene, [0.0, 0.0, 10.0], [0, 0, 1]).valid  # pointing away
    assert not _hit(scene, [2.001, 0.0, 10.0], [0, 0, -1]).valid  # passes beside it
    assert _hit(scene, [1.999, 0.0, 10.0], [0, 0, -1]).valid
    assert not _hit(scene, [0.0, 0.0, 10.0], [0, 0, -1], t_max=8.0).valid


def test_closest_hit_picks_nearest_across_groups():
    square = render.rectangle()  # z = 0, [-1, 1]^2
    triangle = render.Triangles(jnp.array([[-1.0, -1, 1]]), jnp.array([[1.0, -1, 1]]),
                                jnp.array([[0.0, 1, 1]]))  # fmt: skip
    ball = render.sphere([0.0, 0.0, 3.0], 0.5)
    # Objects in a scrambled order: numbering is still parallelograms, triangles, spheres.
    scene = _scene(_object("ball", ball), _object("square", square), _object("tri", triangle))
    assert scene.shape_primitives == ((2, 1), (0, 1), (1, 1))
    down = _hit(scene, [0.0, 0.0, 10.0], [0, 0, -1])
    assert down.primitive == 2 and down.t == 6.5
    up = _hit(scene, [0.0, 0.0, -10.0], [0, 0, 1])
    assert up.primitive == 0 and up.t == 10.0
    middle = _hit(scene, [0.0, 0.0, 2.0], [0, 0, -1])
    assert middle.primitive == 1 and middle.t == 1.0
    assert _hit(scene, [0.0, 0.0, -10.0], [0, 0, 1], t_max=9.0).valid.item() is False
    # jit + vmap agree with eager calls.
    origins = jnp.array([[0.0, 0.0, 10.0], [0.0, 0.0, -10.0], [0.0, 0.0, 2.0], [9.0, 9.0, 9.0]])
    directions = jnp.array([[0.0, 0.0, -1.0]] * 4).at[1].set(jnp.array([0.0, 0.0, 1.0]))
    batched = jax.jit(jax.vmap(render.closest_hit, in_axes=(None, 0, 0)))(
        scene, origins, directions
    )
    np.testing.assert_array_equal(batched.primitive, [2, 0, 1, -1])
    assert render.occluded(scene, origins[0], directions[0], jnp.asarray(7.0))
    assert not render.occluded(scene, origins[0], directions[0], jnp.asarray(6.0))


def test_cube_and_cube_triangles_agree_and_face_outward(key):
    matrix = np.array([[0.3, 0.0, 0.1, 0.2], [0.0, 0.6, 0.0, -0.4], [-0.1, 0.0, 0.3, 0.1],
                       [0, 0, 0, 1]])  # fmt: skip
    boxes = render.cube(matrix)
    assert boxes.num_primitives == 6
    centre = jnp.array([0.2, -0.4, 0.1])
    normals = jnp.cross(boxes.edge1, boxes.edge2)
    face_centres = boxes.origin + 0.5 * (boxes.edge1 + boxes.edge2)
    assert jnp.all(jnp.sum(normals * (face_centres - centre[None]), axis=-1) > 0.0)
    mirrored = render.cube(np.diag([-1.0, 1.0, 1.0, 1.0]) @ matrix)
    normals = jnp.cross(mirrored.edge1, mirrored.edge2)
    face_centres = mirrored.origin + 0.5 * (mirrored.edge1 + mirrored.edge2)
    mirrored_centre = centre * jnp.array([-1.0, 1.0, 1.0])
    assert jnp.all(jnp.sum(normals * (face_centres - mirrored_centre[None]), axis=-1) > 0.0)
    as_parallelograms = _scene(_object("box", boxes))
    as_triangles = _scene(_object("box", render.cube_triangles(matrix)))
    origin_key, direction_key = jax.random.split(key)
    origins = jax.random.normal(origin_key, (512, 3)) * 2.0
    targets = centre[None] + 0.4 * jax.random.uniform(direction_key, (512, 3), minval=-1.0)
    first = _trace(as_parallelograms, origins, targets - origins)
    second = _trace(as_triangles, origins, targets - origins)
    np.testing.assert_array_equal(first.valid, second.valid)
    np.testing.assert_allclose(first.t, second.t, rtol=1e-5)
    np.testing.assert_allclose(first.normal, second.normal, atol=1e-5)
    assert float(jnp.mean(first.valid)) > 0.5


def test_triangle_mesh_and_bad_input():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    mesh = render.triangle_mesh(vertices, np.array([[0, 1, 2], [1, 3, 2]]))
    assert mesh.num_primitives == 2
    np.testing.assert_allclose(mesh.v1[1], [1, 1, 0])
    with pytest.raises(ValueError):
        render.triangle_mesh(vertices, np.array([[0, 1, 4]]))
    with pytest.raises(ValueError):
        render.triangle_mesh(vertices[:, :2], np.array([[0, 1, 2]]))
    with pytest.raises(ValueError):
        render.rectangle(np.eye(3))
    with pytest.raises(ValueError):
        render.Parallelograms(jnp.zeros((2, 3)), jnp.zeros((2, 3)), jnp.zeros((3, 3)))
    with pytest.raises(ValueError):
        render.sphere([0.0, 0.0, 0.0], -1.0)
    with pytest.raises(ValueError):
        render.Camera(np.eye(4), 45.0, 16, 16, fov_axis="diagonals")


# --- Self-intersection and grazing shadow rays ---------------------------------------------------


@jax.jit
def _random_directions(key, normals):
    """Half uniform on the sphere, half grazing: tangent +- 10^[-5, -1] along the normal."""
    num = normals.shape[0]
    uniform_key, tangent_key, height_key, sign_key = jax.random.split(key, 4)
    uniform = jax.random.normal(uniform_key, (num, 3), normals.dtype)
    tangent = jax.random.normal(tangent_key, (num, 3), normals.dtype)
    tangent -= jnp.sum(tangent * normals, axis=-1, keepdims=True) * normals
    tangent /= jnp.linalg.norm(tangent, axis=-1, keepdims=True)
    height = 10.0 ** jax.random.uniform(height_key, (num, 1), normals.dtype, -5.0, -1.0)
    sign = jnp.where(jax.random.bernoulli(sign_key, 0.5, (num, 1)), 1.0, -1.0).astype(height.dtype)
    grazing = tangent + sign * height * normals
    directions = jnp.where(jnp.arange(num)[:, None] % 2 == 0, uniform, grazing)
    return directions / jnp.linalg.norm(directions, axis=-1, keepdims=True)


SHIFTS = {"near": (0.0, 0.0, 0.0), "far": (1000.0, -700.0, 400.0)}


@pytest.mark.parametrize("where", sorted(SHIFTS))
def test_offset_rays_never_rehit_planar_shapes(dtype, key, where):
    shift = np.asarray(SHIFTS[where])
    rotation = np.linalg.qr(np.array([[0.3, -1.2, 0.5], [0.8, 0.1, -0.4], [0.2, 0.7, 1.1]]))[0]
    matrix = np.eye(4)
    matrix[:3, :3] = rotation @ np.diag([3.0, 0.5, 1.0])
    matrix[:3, 3] = shift + np.array([0.7, -0.3, 0.2])
    num = 2048
    point_key, direction_key = jax.random.split(key)
    coordinates = jax.random.uniform(point_key, (num, 2), dtype)
    for shape in (
        render.rectangle(matrix, dtype=dtype),
        render.cube_triangles(matrix, dtype=dtype),
    ):
        scene = _scene(_object("shape", shape))
        index = jnp.arange(num) % shape.num_primitives
        if isinstance(shape, render.Parallelograms):
            points, normals = jax.vmap(shape.surface)(index, coordinates)
        else:  # uniform barycentrics by folding the square
            folded = jnp.where(jnp.sum(coordinates, -1, keepdims=True) > 1, 1 - coordinates,
                               coordinates)  # fmt: skip
            points, normals = jax.vmap(shape.surface)(index, folded)
        directions = _random_directions(direction_key, normals)
        origins = _offset(points, normals, directions)
        hits = _trace(scene, origins, directions)
        if isinstance(shape, render.Parallelograms):
            # A plane is never re-hit, whichever side the ray leaves on.
            assert not jnp.any(hits.valid), f"{int(hits.valid.sum())} self-hits"
        else:
            # A closed box: rays leaving outward never hit it again; inward rays cross it and
            # hit another face (a coplanar triangle of the starting face would be a self-hit).
            outward = jnp.sum(directions * normals, axis=-1) > 0.0
            assert not jnp.any(hits.valid & outward), f"{int((hits.valid & outward).sum())}"
            assert jnp.all(hits.valid | outward)
            same_plane = jnp.sum(hits.normal * normals, axis=-1) > 0.999
            assert not jnp.any(~outward & same_plane), f"{int((~outward & same_plane).sum())}"


@pytest.mark.parametrize("where", sorted(SHIFTS))
def test_offset_rays_never_rehit_spheres(dtype, key, where):
    radius = 1.0 if where == "near" else 20.0
    center = jnp.asarray(SHIFTS[where], dtype) + jnp.array([0.3, -0.2, 0.1], dtype)
    scene = _scene(_object("ball", render.sphere(center, radius, dtype=dtype)))
    num = 4096
    point_key, direction_key = jax.random.split(key)
    normals = jax.random.normal(point_key, (num, 3), dtype)
    normals /= jnp.linalg.norm(normals, axis=-1, keepdims=True)
    points = center[None] + radius * normals
    directions = _random_directions(direction_key, normals)
    origins = _offset(points, normals, directions)
    hits = _trace(scene, origins, directions)
    cosine = jnp.sum(directions * normals, axis=-1)
    outward = cosine > 0.0
    assert not jnp.any(hits.valid & outward), f"{int((hits.valid & outward).sum())} self-hits"
    # Inward rays cross the sphere: the hit is the far end of the chord 2 r |cos|, not the start.
    chord = 2.0 * radius * jnp.abs(cosine)
    epsilon = render.ray_epsilon(dtype) * (1.0 + float(jnp.max(jnp.abs(points))))
    clear = ~outward & (chord > 10.0 * epsilon)
    assert jnp.all(jnp.where(clear, hits.valid & (hits.t > 0.5 * chord), True))
    assert int(clear.sum()) > num // 4


@pytest.mark.parametrize("where", sorted(SHIFTS))
def test_grazing_shadow_rays(dtype, where):
    """A ray leaving a ground plane at a grazing angle clears it and meets a low fence exactly."""
    shift = jnp.asarray(SHIFTS[where], dtype)
    scale = 1.0 if where == "near" else 100.0  # the scene grows with its distance from 0
    ground = render.Parallelograms(
        (shift + scale * jnp.array([-10.0, -10.0, 0.0], dtype))[None],
        jnp.array([[20.0 * scale, 0, 0]], dtype),
        jnp.array([[0, 20.0 * scale, 0]], dtype),
    )

    def fence(top):  # vertical rectangle across the ray at x = 5 scale, heights [0, top]
        return render.Parallelograms(
            (shift + scale * jnp.array([5.0, -1.0, 0.0], dtype))[None],
            jnp.array([[0, 2.0 * scale, 0]], dtype),
            jnp.array([[0, 0, top]], dtype),
        )

    point = shift + scale * jnp.array([0.0, 0.0, 0.0], dtype)
    normal = jnp.array([0.0, 0.0, 1.0], dtype)
    target = shift + scale * jnp.array([10.0, 0.0, 2e-2], dtype)  # elevation ~ 1e-3 rad
    origin = render.offset_origin(point, normal, target - point)
    assert render.visible(_scene(_object("ground", ground)), origin, target)
    assert render.visible(_scene(_object("ground", ground)), point, target, normal)
    # Height of the (offset) ray above the ground where it crosses the fence, in float64.
    start, end = np.asarray(origin, np.float64), np.asarray(target, np.float64)
    fraction = (float(shift[0]) + 5.0 * scale - start[0]) / (end[0] - start[0])
    crossing = start[2] + fraction * (end[2] - start[2]) - float(shift[2])
    low = _scene(_object("ground", ground), _object("fence", fence(0.9 * crossing)))
    high = _scene(_object("ground", ground), _object("fence", fence(1.1 * crossing)))
    assert render.visible(low, origin, target)
    assert not render.visible(high, origin, target)
    assert not render.visible(high, point, target, normal)
    # A target lying on a surface (a sampled light point) is not occluded by that surface.
    light = render.Parallelograms(
        (shift + scale * jnp.array([9.0, -1.0, 2e-3], dtype))[None],
        jnp.array([[2.0 * scale, 0, 0]], dtype),
        jnp.array([[0, 2.0 * scale, 0]], dtype),
    )
    assert render.visible(
        _scene(_object("ground", ground), _object("light", light)), origin, target
    )


# --- Camera --------------------------------------------------------------------------------------


def _angle(a, b):
    return math.degrees(math.acos(float(jnp.clip(jnp.dot(a, b), -1.0, 1.0))))


def test_camera_axis_fov_and_orientation(dtype):
    width, height, fov = 64, 48, 40.0
    camera = render.Camera(np.eye(4), fov, width, height, dtype=dtype)
    ray = lambda pixel, u: render.camera_ray(camera, jnp.asarray(pixel), jnp.asarray(u, dtype))[1]
    np.testing.assert_allclose(ray([32, 24], [0.0, 0.0]), [0, 0, 1], atol=1e-7)
    # fov spans the smaller axis (height); the width spans 2 atan(aspect tan(fov / 2)).
    top, bottom = ray([32, 0], [0.0, 0.0]), ray([32, 47], [0.0, 1.0])
    np.testing.assert_allclose(_angle(top, bottom), fov, rtol=1e-5)
    left, right = ray([0, 24], [0.0, 0.0]), ray([63, 24], [1.0, 0.0])
    expected = 2 * math.degrees(math.atan(width / height * math.tan(math.radians(fov / 2))))
    np.testing.assert_allclose(_angle(left, right), expected, rtol=1e-5)
    corner = ray([0, 0], [0.0, 0.0])
    tan_half = math.tan(math.radians(fov / 2))
    np.testing.assert_allclose(
        corner / corner[2], [tan_half * width / height, tan_half, 1.0], rtol=1e-5
    )
    assert left[0] > 0.0 and right[0] < 0.0  # local +x is the image's left
    assert top[1] > 0.0 and bottom[1] < 0.0  # row 0 is the top
    tall = render.Camera(np.eye(4), fov, 48, 64, dtype=dtype)  # now the width is smaller
    tall_ray = lambda pixel, u: render.camera_ray(tall, jnp.asarray(pixel), jnp.asarray(u, dtype))[
        1
    ]
    np.testing.assert_allclose(_angle(tall_ray([0, 32], [0, 0]), tall_ray([47, 32], [1, 0])), fov,
                               rtol=1e-5)  # fmt: skip


def test_camera_box_filter_covers_the_pixel(key):
    camera = render.Camera(render.look_at([1, 2, 3], [0, 0, 0], [0, 1, 0]), 30.0, 20, 10)
    pixel = jnp.array([7, 3])
    u = jax.random.uniform(key, (1000, 2))
    origins, directions = jax.vmap(render.camera_ray, in_axes=(None, None, 0))(camera, pixel, u)
    np.testing.assert_allclose(origins, np.broadcast_to([1.0, 2.0, 3.0], origins.shape))
    # Map back to film coordinates: the film point is pixel + u, affine in u.
    local = directions @ camera.to_world[:3, :3]  # rows: to_world is orthonormal here
    tan_x, tan_y = camera.tangents()
    film_x = (1.0 - local[:, 0] / local[:, 2] / tan_x) / 2.0 * camera.width
    film_y = (1.0 - local[:, 1] / local[:, 2] / tan_y) / 2.0 * camera.height
    np.testing.assert_allclose(film_x, pixel[0].astype(u.dtype) + u[:, 0], atol=1e-4)
    np.testing.assert_allclose(film_y, pixel[1].astype(u.dtype) + u[:, 1], atol=1e-4)
    # Adjacent pixels share their edge: (p, u = 1) and (p + 1, u = 0) give the same ray.
    first = render.camera_ray(camera, pixel, jnp.array([1.0, 0.5]))[1]
    second = render.camera_ray(camera, pixel + jnp.array([1, 0]), jnp.array([0.0, 0.5]))[1]
    np.testing.assert_allclose(first, second, atol=1e-6)
    pixels = render.pixel_coordinates(camera)
    assert pixels.shape == (200, 2) and pixels[21].tolist() == [1, 1]


# --- Built-in scenes -----------------------------------------------------------------------------


def test_cornell_box_matches_mitsuba():
    scene = render.cornell_box()
    assert scene.shape_names == ("light", "floor", "ceiling", "back", "green-wall", "red-wall",
                                 "small-box", "large-box")  # fmt: skip
    assert scene.geometry_kinds == ("parallelograms",) and scene.num_primitives == 18
    assert scene.material_kinds == (Lambertian,) and scene.num_materials == 3
    assert scene.emitter_kinds == ("rectangles",) and scene.emitters.num_emitters == 1
    light = scene.primitives_of("light")
    np.testing.assert_array_equal(scene.emitter_of, [0] + [-1] * 17)
    np.testing.assert_allclose(scene.emitters.rectangles.radiance[0], [18.387, 13.9873, 6.75357])
    reflectances = scene.materials[0].reflectance
    white, green, red = ([0.885809, 0.698859, 0.666422], [0.105421, 0.37798, 0.076425],
                         [0.570068, 0.0430135, 0.0443706])  # fmt: skip
    for name, colour in [("floor", white), ("green-wall", green), ("red-wall", red),
                         ("light", white), ("large-box", white)]:  # fmt: skip
        first = scene.primitives_of(name)[0]
        material = int(scene.material_of[first])
        np.testing.assert_allclose(reflectances[int(scene.material_slot[material])], colour)
    # The light: 0.46 x 0.38 at y = 0.99 facing down; floor at y = -1 facing up.
    group = scene.parallelograms
    normals = jnp.cross(group.edge1, group.edge2)
    areas = jnp.linalg.norm(normals, axis=-1)
    np.testing.assert_allclose(areas[light[0]], 0.46 * 0.38, rtol=1e-6)
    np.testing.assert_allclose(normals[light[0]] / areas[light[0]], [0, -1, 0], atol=1e-6)
    np.testing.assert_allclose(group.origin[light[0]][1], 0.99, rtol=1e-6)
    # Walls face the inside of the box, the boxes' faces face out.
    centres = group.origin + 0.5 * (group.edge1 + group.edge2)
    for name in ("floor", "ceiling", "back", "green-wall", "red-wall"):
        index = scene.primitives_of(name)[0]
        assert jnp.dot(normals[index], -centres[index]) > 0.0, name
    assert centres[scene.primitives_of("red-wall")[0]][0] < 0.0  # red on the left (x = -1)
    for name, centre in [("small-box", [0.335, -0.7, 0.38]), ("large-box", [-0.33, -0.4, -0.28])]:
        faces = np.asarray(scene.primitives_of(name))
        outward = jnp.sum(normals[faces] * (centres[faces] - jnp.asarray(centre)[None]), axis=-1)
        assert jnp.all(outward > 0.0), name
    camera = scene.camera
    assert (camera.width, camera.height, camera.fov_axis) == (256, 256, "smaller")
    np.testing.assert_allclose(camera.fov_degrees, 39.3077)
    np.testing.assert_allclose(
        camera.to_world,
        [[-1, 0, 0, 0], [0, 0.99999994, 0, 0], [0, 0, -0.99999994, 3.9000001], [0, 0, 0, 1]],
    )
    origin, direction = render.camera_ray(camera, jnp.array([128, 128]), jnp.zeros(2))
    np.testing.assert_allclose(direction, [0, 0, -1], atol=1e-7)
    hit = render.closest_hit(scene, origin, direction)  # the tall box's front face
    assert int(hit.primitive) in scene.primitives_of("large-box")
    np.testing.assert_allclose(hit.t, 3.9 - hit.position[2], rtol=1e-6)
    up = jnp.array([0.0, 0.1, -1.0]) / jnp.linalg.norm(jnp.array([0.0, 0.1, -1.0]))
    back = render.closest_hit(scene, origin, up)  # above the boxes: the back wall head on
    assert int(back.primitive) in scene.primitives_of("back")
    np.testing.assert_allclose(back.t, 4.9 / float(-up[2]), rtol=1e-6)


def test_cornell_box_equals_the_mitsuba_dictionary():
    description = json.loads(CORNELL_JSON.read_text())
    scene = render.cornell_box()
    np.testing.assert_allclose(
        scene.camera.to_world, description["sensor"]["to_world"]["matrix4x4"]
    )
    assert float(scene.camera.fov_degrees) == pytest.approx(description["sensor"]["fov"])
    film = description["sensor"]["film"]
    assert (scene.camera.width, scene.camera.height) == (film["width"], film["height"])
    radiance = description["light"]["emitter"]["radiance"]["value"]
    np.testing.assert_allclose(scene.emitters.rectangles.radiance[0], radiance)
    reflectance = scene.materials[0].reflectance
    for name in scene.shape_names:
        entry = description[name]
        expected = description[entry["bsdf"]["id"]]["reflectance"]["value"]
        material = int(scene.material_of[scene.primitives_of(name)[0]])
        np.testing.assert_allclose(reflectance[int(scene.material_slot[material])], expected)
        builder = render.rectangle if entry["type"] == "rectangle" else render.cube
        shape = builder(np.asarray(entry["to_world"]["matrix4x4"]))
        first, count = scene.shape_primitives[scene.shape_index(name)]
        np.testing.assert_allclose(scene.parallelograms.origin[first : first + count], shape.origin)
        np.testing.assert_allclose(scene.parallelograms.edge1[first : first + count], shape.edge1)


def test_soft_shadow_and_furnace_scenes():
    scene = render.soft_shadow_scene(light_size=0.5)
    assert scene.shape_names == ("ground", "occluder", "light")
    assert scene.emitter_kinds == ("rectangles",)
    np.testing.assert_allclose(scene.emitters.rectangles.radiance[0], [16.0] * 3)
    under = jnp.array([0.0, 0.0, 0.0])
    up = jnp.array([0.0, 1.0, 0.0])
    origin = render.offset_origin(under, up, up)
    assert not render.visible(scene, origin, jnp.array([0.0, 3.0, 0.0]))  # the umbra
    far = jnp.array([3.0, 0.0, 0.0])
    assert render.visible(scene, render.offset_origin(far, up, up), jnp.array([0.0, 3.0, 0.0]))
    assert render.closest_hit(scene, origin, up).primitive == scene.primitives_of("occluder")[0]
    # Radiance along rays: the light from below (its emitting side), black from above and from
    # the occluded ground point; the environment on a miss.
    light_centre = jnp.array([0.0, 3.0, 0.0])
    np.testing.assert_allclose(
        render.incident_radiance(scene, render.offset_origin(far, up, up), light_centre - far),
        16.0,
    )
    np.testing.assert_allclose(render.incident_radiance(scene, origin, up), 0.0)
    np.testing.assert_allclose(render.incident_radiance(scene, far, light_centre - far, up), 16.0)
    np.testing.assert_allclose(render.incident_radiance(scene, jnp.array([0.0, 5, 0]), -up), 0.0)
    sky = render.build_scene(
        [_object("floor", render.rectangle())], environment=jnp.array([0.5, 1.0, 2.0])
    )
    np.testing.assert_allclose(
        render.incident_radiance(sky, jnp.array([0.0, 0, 1]), jnp.array([0.0, 0, 1])),
        [0.5, 1.0, 2.0],
    )
    np.testing.assert_allclose(
        render.incident_radiance(sky, jnp.array([0.0, 0, 1]), jnp.array([0.0, 0, -1])), 0.0
    )
    furnace = render.furnace_sphere(0.5, 2.0, subdivisions=1)
    assert furnace.num_primitives == 80 and furnace.emitters.num_emitters == 80
    assert furnace.geometry_kinds == ("triangles",) and furnace.emitter_kinds == ("triangles",)
    pixels = render.pixel_coordinates(furnace.camera)
    rays = jax.vmap(render.camera_ray, in_axes=(None, 0, None))(furnace.camera, pixels,
                                                                jnp.full(2, 0.5))  # fmt: skip
    hits = _trace(furnace, *rays)
    assert jnp.all(hits.valid)
    assert jnp.all(jnp.sum(hits.normal * rays[1], axis=-1) < 0.0)  # normals face the centre
    radiance = jax.jit(jax.vmap(render.emitted_radiance, in_axes=(None, 0, 0)))(
        furnace, hits, rays[1]
    )
    np.testing.assert_allclose(radiance, 2.0)  # the emitting side faces the inside
    vertices, faces = render.icosphere(2)
    assert faces.shape == (320, 3)
    np.testing.assert_allclose(np.linalg.norm(vertices, axis=-1), 1.0)


def test_build_scene_numbering_and_emitters():
    white, shiny = Lambertian(0.5), Phong(0.2, 0.3, 20.0)
    tri = render.Triangles(jnp.array([[0.0, 0, 0]] * 2), jnp.array([[1.0, 0, 0]] * 2),
                           jnp.array([[0.0, 1, 0]] * 2))  # fmt: skip
    scene = _scene(
        _object("ball", render.sphere([0, 0, 5], 1.0), shiny, jnp.array([1.0, 2.0, 3.0])),
        _object("tris", tri, white, jnp.array([4.0, 5.0, 6.0])),
        _object("square", render.rectangle(), white),
    )
    assert scene.material_kinds == (Phong, Lambertian) and scene.material_kind == (0, 1)
    np.testing.assert_array_equal(scene.material_of, [1, 1, 1, 0])
    np.testing.assert_array_equal(scene.emitter_of, [-1, 0, 1, 2])
    np.testing.assert_allclose(scene.emitters.triangles.radiance, [[4.0, 5.0, 6.0]] * 2)
    np.testing.assert_allclose(scene.emitters.spheres.radiance, [[1.0, 2.0, 3.0]])
    assert scene.emitter_kinds == ("triangles", "spheres")
    assert scene.material_dimension == 3
    with pytest.raises(ValueError):
        _scene(_object("a", render.rectangle()), _object("a", render.rectangle()))
    with pytest.raises(ValueError):
        render.material_sample(scene, 0, jnp.array([0.0, 0.0, 1.0]), jnp.zeros(2))


# --- Static kinds: a diffuse-only scene compiles no other material ------------------------------


def _all_primitives(jaxpr):
    """(primitive name, name stack) of every equation, recursing into sub-jaxprs."""
    found = []
    for equation in jaxpr.eqns:
        found.append((equation.primitive.name, str(equation.source_info.name_stack)))
        for sub in jax.extend.core.jaxprs_in_params(equation.params):
            found += _all_primitives(sub)
    return found


def _shade(scene, origin, direction):
    hit = render.closest_hit(scene, origin, direction)
    material = scene.material_of[hit.primitive]
    wo = jnp.array([0.0, 0.6, 0.8])
    wi = jnp.array([0.48, 0.0, 0.877])
    return render.material_eval(scene, material, wo, wi)


def test_diffuse_scene_compiles_no_other_material_kind():
    diffuse = render.cornell_box()
    base = [render.SceneObject(name, render.rectangle(), Lambertian(0.5)) for name in ("a",)]
    forced = render.build_scene(
        base, extra_materials=[Phong(0.2, 0.3, 10.0), GGX(0.3, 0.9), Mirror(0.9)]
    )
    assert forced.material_kinds == (Lambertian, Phong, GGX, Mirror)
    origin, direction = jnp.array([0.0, 0.0, 3.0]), jnp.array([0.1, -0.2, -1.0])
    absent = ("material_Phong", "material_GGX", "material_Mirror", "intersect_Triangles",
              "intersect_Spheres")  # fmt: skip
    equations = _all_primitives(jax.make_jaxpr(_shade)(diffuse, origin, direction).jaxpr)
    names = " ".join(stack for _, stack in equations)
    assert "material_Lambertian" in names and "intersect_Parallelograms" in names
    assert not any(marker in names for marker in absent)
    assert "cond" not in {primitive for primitive, _ in equations}  # no dispatch at all
    forced_equations = _all_primitives(jax.make_jaxpr(_shade)(forced, origin, direction).jaxpr)
    forced_names = " ".join(stack for _, stack in forced_equations)
    for marker in ("material_Lambertian", "material_Phong", "material_GGX", "material_Mirror"):
        assert marker in forced_names  # the positive control: the check can fail
    assert len(forced_equations) > len(equations) + 20
    # The lowered StableHLO carries the same names in its locations.
    lowered = jax.jit(_shade).lower(diffuse, origin, direction).as_text(debug_info=True)
    assert "material_Lambertian" in lowered
    assert not any(marker in lowered for marker in absent)
    forced_lowered = jax.jit(_shade).lower(forced, origin, direction).as_text(debug_info=True)
    assert "material_GGX" in forced_lowered and "case" in forced_lowered
    # Both give the same answer where the forced scene's primitive is Lambertian.
    expected = jnp.full(3, 0.5 / jnp.pi)
    np.testing.assert_allclose(_shade(forced, origin, direction), expected, rtol=1e-6)


def test_material_dispatch_matches_direct_calls(key):
    materials = [Lambertian([0.2, 0.4, 0.6]), Phong(0.3, 0.5, 8.0), GGX(0.4, 0.8), Mirror(0.7)]
    objects = [render.SceneObject(f"s{i}", render.rectangle(), m) for i, m in enumerate(materials)]
    scene = render.build_scene(objects)
    wo = jnp.array([0.3, -0.2, 0.93])
    wo = wo / jnp.linalg.norm(wo)
    wi = jnp.array([-0.1, 0.5, 0.86])
    wi = wi / jnp.linalg.norm(wi)
    u = jax.random.uniform(key, (3,))
    evaluate, density = jax.jit(render.material_eval), jax.jit(render.material_pdf)
    for index, material in enumerate(materials):
        np.testing.assert_allclose(evaluate(scene, index, wo, wi), material.eval(wo, wi), rtol=1e-6)
        np.testing.assert_allclose(density(scene, index, wo, wi), material.pdf(wo, wi), rtol=1e-6)
        sample = jax.jit(render.material_sample)(scene, index, wo, u)
        direct = material.sample(wo, u[: type(material).dimension])
        np.testing.assert_allclose(sample.wi, direct.wi, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(sample.weight, direct.weight, rtol=1e-5, atol=1e-6)


# --- Images --------------------------------------------------------------------------------------


def test_png_round_trip_srgb_exposure_and_clamp(tmp_path, key):
    image = jax.random.uniform(key, (5, 7, 3), minval=-0.1, maxval=1.3)
    path = render.write_png(tmp_path / "image.png", image)
    read = matplotlib.image.imread(path)
    assert read.shape == (5, 7, 3)
    np.testing.assert_array_equal(np.round(read * 255).astype(np.uint8), render.tonemap(image))
    # sRGB: 0.5 linear -> 0.7354 -> 188; 0.002 -> 12.92 * 0.002 -> 7; clamp below 0 and above 1.
    probe = np.array([[[0.5, 0.002, 1.0], [-1.0, 5.0, np.inf]]])
    np.testing.assert_array_equal(render.tonemap(probe), [[[188, 7, 255], [0, 255, 255]]])
    np.testing.assert_array_equal(render.tonemap(np.full((1, 1, 3), 0.25), exposure=1.0), 188)
    grey = render.write_png(tmp_path / "grey.png", np.linspace(0, 1, 12).reshape(3, 4))
    assert matplotlib.image.imread(grey).shape == (3, 4)
    with pytest.raises(ValueError):
        render.write_png(tmp_path / "nan.png", np.full((2, 2, 3), np.nan))


def test_pfm_round_trip_is_exact(tmp_path, key):
    image = np.array(jax.random.normal(key, (6, 5, 3)) * 100.0, np.float32)
    image[0, 0] = [np.inf, -0.0, 1e-30]
    path = render.write_pfm(tmp_path / "image.pfm", image)
    np.testing.assert_array_equal(render.read_pfm(path), image)
    raw = path.read_bytes()
    header = b"PF\n5 6\n-1.0\n"
    assert raw.startswith(header)
    first = np.frombuffer(raw[len(header) : len(header) + 12], "<f4")
    np.testing.assert_array_equal(first, image[-1, 0])  # PFM stores the bottom row first
    grey = image[:, :, 1]
    np.testing.assert_array_equal(render.read_pfm(render.write_pfm(tmp_path / "g.pfm", grey)), grey)
    np.testing.assert_array_equal(np.load(render.write_image(tmp_path / "x.npy", image)), image)
    with pytest.raises(ValueError):
        render.write_image(tmp_path / "x.jpg", image)


def test_estimate_images(tmp_path):
    from jaxmc.estimators import Estimate

    mean = np.full((2, 3, 3), 0.25, np.float32)
    deviation = np.full((2, 3, 3), 2.0, np.float32)
    estimate = Estimate(jnp.asarray(mean), jnp.asarray(deviation), jnp.asarray(16.0),
                        jnp.asarray(16.0), jnp.asarray(0.0))  # fmt: skip
    paths = render.write_estimate_images(tmp_path / "render", estimate)
    np.testing.assert_array_equal(render.read_pfm(paths["mean_pfm"]), mean)
    np.testing.assert_allclose(render.read_pfm(paths["standard_error_pfm"]), 0.5)
    assert paths["mean_png"].exists()


def test_scene_drives_the_irradiance_estimators(key):
    """Light-area sampling (through `visible`) and cosine sampling (through `incident_radiance`)
    agree on the Cornell box floor within 5 standard errors."""
    from jaxmc._render._irradiance import irradiance_cosine, irradiance_light_area

    scene = render.cornell_box()
    point, normal = jnp.array([0.5, -1.0, -0.5]), jnp.array([0.0, 1.0, 0.0])
    visible = lambda origin, target: render.visible(scene, origin, target, normal)
    incident = lambda origin, direction: render.incident_radiance(scene, origin, direction, normal)
    num = 2**16
    u = jax.random.uniform(key, (num, 3))
    area = jax.jit(jax.vmap(lambda u: irradiance_light_area(point, normal, scene.emitters,
                                                            visible, u)))(u)  # fmt: skip
    cosine = jax.jit(jax.vmap(lambda u: irradiance_cosine(point, normal, incident, u)))(u[:, :2])
    assert float(jnp.min(area.mean(0))) > 0.1  # the point sees the light
    error = jnp.sqrt(area.var(0, ddof=1) / num + cosine.var(0, ddof=1) / num)
    assert jnp.all(jnp.abs(area.mean(0) - cosine.mean(0)) < 5.0 * error)
