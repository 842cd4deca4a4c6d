"""Built-in scenes take a camera (`camera=`, or `look_at=`/`to_world=` + `fov=`), `image_mean`
gives an image's mean with its standard error, and the CLI's `--points` names the point set."""

import functools
import subprocess
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmc import render
from jaxmc._render import _scenes
from jaxmc.estimators import Estimate

SCENES = {
    "cornell_box": render.cornell_box,
    "soft_shadow_scene": render.soft_shadow_scene,
    "furnace_sphere": render.furnace_sphere,
}


def _assert_same_tree(first, second):
    first_leaves, first_def = jax.tree.flatten(first)
    second_leaves, second_def = jax.tree.flatten(second)
    assert first_def == second_def
    for a, b in zip(first_leaves, second_leaves):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


def _side_camera(width=6, height=4):
    return render.Camera(render.look_at((0.5, 0.2, 3.5), (0, 0, 0), (0, 1, 0)), 45.0, width, height)


def _tiny_render(scene):
    return render.render_path(scene, 2, key=jax.random.key(3), max_depth=2, rr="none")


@functools.cache
def _side_render():
    """The Cornell box through `_side_camera(4, 3)`, rendered once for the tests that need it."""
    return _tiny_render(render.cornell_box(camera=_side_camera(4, 3)))


def test_default_cameras_are_unchanged():
    # The defaults the scenes had before `camera=` existed, written out.
    box = render.cornell_box()
    expected = render.Camera(_scenes.CORNELL_BOX_CAMERA, _scenes.CORNELL_BOX_FOV, 256, 256)
    _assert_same_tree(box.camera, expected)
    shadow = render.soft_shadow_scene(width=10, height=6)
    pose = render.look_at((0, 2.5, 4), (0, 0.4, 0), (0, 1, 0))
    _assert_same_tree(shadow.camera, render.Camera(pose, 50.0, 10, 6))
    assert (render.soft_shadow_scene().camera.width, render.soft_shadow_scene().camera.height) == (
        256,
        192,
    )
    _assert_same_tree(render.furnace_sphere().camera, render.Camera(np.eye(4), 60.0, 32, 32))


@pytest.mark.parametrize("name", sorted(SCENES))
def test_camera_argument_equals_the_tree_at_swap(name):
    camera = _side_camera()
    given = SCENES[name](camera=camera)
    swapped = eqx.tree_at(lambda scene: scene.camera, SCENES[name](), camera)
    _assert_same_tree(given, swapped)
    assert given.camera is camera


def test_camera_argument_renders_the_swapped_image():
    camera = _side_camera(4, 3)
    given = _side_render()
    swapped = _tiny_render(eqx.tree_at(lambda s: s.camera, render.cornell_box(), camera))
    assert given.mean.shape == (3, 4, 3)
    np.testing.assert_array_equal(given.mean, swapped.mean)
    np.testing.assert_array_equal(given.standard_deviation, swapped.standard_deviation)


@pytest.mark.parametrize("name", sorted(SCENES))
def test_look_at_and_fov(name):
    origin, target, up = (1.0, 2.0, 3.0), (0.0, 0.5, 0.0), (0.0, 1.0, 0.0)
    scene = SCENES[name](look_at=(origin, target, up), fov=30.0, width=5, height=3)
    expected = render.Camera(render.look_at(origin, target, up), 30.0, 5, 3)
    _assert_same_tree(scene.camera, expected)
    # The centre of the film looks at the target.
    _, direction = render.camera_ray(scene.camera, jnp.array([2, 1]), jnp.array([0.5, 0.5]))
    toward = np.subtract(target, origin)
    np.testing.assert_allclose(direction, toward / np.linalg.norm(toward), atol=1e-6)
    # to_world is the same pose as a matrix; fov alone keeps the default pose.
    matrix = SCENES[name](to_world=render.look_at(origin, target, up), fov=30.0, width=5, height=3)
    _assert_same_tree(matrix.camera, expected)
    narrow = SCENES[name](fov=20.0)
    np.testing.assert_array_equal(narrow.camera.to_world, SCENES[name]().camera.to_world)
    assert float(narrow.camera.fov_degrees) == 20.0


def test_width_and_height_agreeing_with_the_camera_are_accepted():
    camera = _side_camera(6, 4)
    assert render.cornell_box(camera=camera, width=6, height=4).camera is camera


@pytest.mark.parametrize(
    "arguments, error, match",
    [
        (dict(camera=_side_camera(), look_at=((0, 0, 3), (0, 0, 0), (0, 1, 0))), ValueError,
         "either camera= or look_at="),
        (dict(camera=_side_camera(), fov=30.0), ValueError, "not both"),
        (dict(camera=_side_camera(), to_world=np.eye(4)), ValueError, "not both"),
        (dict(camera=_side_camera(6, 4), width=8), ValueError, "width=8 disagrees"),
        (dict(camera=_side_camera(6, 4), height=5), ValueError, "height=5 disagrees"),
        (dict(look_at=((0, 0, 3), (0, 0, 0), (0, 1, 0)), to_world=np.eye(4)), ValueError,
         "not both"),
        (dict(look_at=((0, 0, 3), (0, 0, 0))), ValueError, r"\(origin, target, up\)"),
        (dict(look_at=((0, 0, 3), (0, 0, 3), (0, 1, 0))), ValueError, "coincide"),
        (dict(fov=200.0), ValueError, "fov_degrees"),
        (dict(camera=np.eye(4)), TypeError, "Camera"),
    ],
)  # fmt: skip
@pytest.mark.parametrize("name", sorted(SCENES))
def test_bad_camera_arguments(name, arguments, error, match):
    with pytest.raises(error, match=match):
        SCENES[name](**arguments)


def test_camera_dtype_must_match_the_scene():
    with jax.enable_x64(True):
        camera = render.Camera(np.eye(4), 45.0, 4, 4, dtype=jnp.float32)
        with pytest.raises(ValueError, match="dtype"):
            render.furnace_sphere(camera=camera, dtype=jnp.float64)


def _by_hand(mean, deviation, count):
    """Image mean and its standard error from numpy, pixels independent."""
    pixels = mean.shape[0] * mean.shape[1]
    error = deviation / np.sqrt(count)
    return mean.mean(axis=(0, 1)), np.sqrt((error**2).sum(axis=(0, 1))) / pixels


def test_image_mean_matches_a_hand_computation():
    generator = np.random.default_rng(0)
    height, width = 3, 5
    mean = generator.uniform(0.0, 2.0, (height, width, 3)).astype(np.float32)
    deviation = generator.uniform(0.1, 1.0, (height, width, 3)).astype(np.float32)
    count = generator.integers(2, 40, (height, width, 1)).astype(np.float32)
    invalid = np.zeros((height, width, 1), np.float32)
    invalid[1, 2] = 3.0
    image = Estimate(
        jnp.asarray(mean), jnp.asarray(deviation), jnp.asarray(count), jnp.asarray(2 * count),
        jnp.asarray(invalid),
    )  # fmt: skip
    result = render.image_mean(image)
    expected_mean, expected_error = _by_hand(mean, deviation, count)
    assert result.mean.shape == result.standard_error.shape == (3,) and result.count.shape == ()
    np.testing.assert_allclose(result.mean, expected_mean, rtol=1e-6)
    np.testing.assert_allclose(result.standard_error, expected_error, rtol=1e-5)
    assert float(result.count) == count.sum() and float(result.num_samples) == 2 * count.sum()
    assert float(result.num_invalid) == 3.0
    # Traceable: the same under jit.
    jitted = jax.jit(render.image_mean)(image)
    np.testing.assert_allclose(jitted.standard_error, result.standard_error, rtol=1e-6)


def test_image_mean_of_a_grey_image_and_extreme_errors():
    # A (height, width) image gives scalar fields; errors of 1e30 do not overflow float32.
    mean = jnp.ones((2, 2))
    deviation = jnp.full((2, 2), 1e30)
    count = jnp.full((2, 2), 4.0)
    zero = jnp.zeros((2, 2))
    result = render.image_mean(Estimate(mean, deviation, count, count, zero))
    assert result.mean.shape == ()
    # Four pixels of standard error 5e29: sqrt(4) * 5e29 / 4 = 2.5e29.
    np.testing.assert_allclose(result.standard_error, 2.5e29, rtol=1e-6)


def test_image_mean_of_a_render():
    image = _side_render()
    result = render.image_mean(image)
    expected_mean, expected_error = _by_hand(
        np.asarray(image.mean, np.float64),
        np.asarray(image.standard_deviation, np.float64),
        np.asarray(image.count, np.float64),
    )
    np.testing.assert_allclose(result.mean, expected_mean, rtol=1e-5)
    np.testing.assert_allclose(result.standard_error, expected_error, rtol=1e-5)
    assert float(result.count) == 4 * 3 * 2
    lower, upper = result.confidence_interval(0.95)
    assert np.all(lower < result.mean) and np.all(result.mean < upper)


def test_image_mean_rejects_non_images():
    with pytest.raises(TypeError, match="Estimate"):
        render.image_mean(np.ones((2, 2, 3)))
    scalar = Estimate(*(jnp.zeros(()) for _ in range(5)))
    with pytest.raises(ValueError, match="per-pixel"):
        render.image_mean(scalar)


def test_cli_points_flag(tmp_path):
    out = tmp_path / "furnace.png"
    result = subprocess.run(
        [sys.executable, "-m", "jaxmc", "render", "furnace", "--spp", "4", "--size", "4", "4",
         "--max-depth", "2", "--points", "halton", "--samples-per-pass", "4", "--no-progress",
         "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "path/halton:" in result.stdout and "deprecated" not in result.stderr
    assert render.read_pfm(tmp_path / "furnace.pfm").shape == (4, 4, 3)


def test_cli_sampler_is_a_hidden_alias_of_points():
    from jaxmc._cli import _parser

    parser = _parser()
    old = parser.parse_args(["render", "cornell-box", "--sampler", "sobol"])
    new = parser.parse_args(["render", "cornell-box", "--points", "sobol"])
    assert old.points == new.points == "sobol"
    assert old.deprecated_options == ["--sampler"]
    assert not getattr(new, "deprecated_options", [])
    assert parser.parse_args(["render", "cornell-box"]).points == "independent"
    with pytest.raises(SystemExit):
        parser.parse_args(["render", "cornell-box", "--points", "lattice"])
    render_parser = parser._subparsers._group_actions[0].choices["render"]
    help_text = render_parser.format_help()
    assert "--points" in help_text and "--sampler" not in help_text
