"""Path guiding: the spatial tree, the MAP EM step, the one-sample mixture's unbiasedness (furnace,
identity with the unguided tracer when the guide is off), the guided image against Mitsuba's
reference of the indirectly lit Cornell box, and bad input."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmc import points, render, warp
from jaxmc._render import _guide
from jaxmc.learn import VonMisesFisherMixture

DATA = Path(__file__).parent / "data"


def test_tree_splits_at_medians_into_equal_leaves(key):
    # Can fail: a split not at the median, children numbered off by one, or `leaf` disagreeing
    # with the build would give unequal or mismatched counts.
    points = jax.random.normal(key, (4096, 3)) * jnp.array([[3.0, 1.0, 0.2]])
    tree, centroids = render.build_tree(points, 4)
    leaves = np.asarray(jax.vmap(tree.leaf)(points))
    np.testing.assert_array_equal(np.bincount(leaves, minlength=16), np.full(16, 256))
    for leaf in range(16):
        np.testing.assert_allclose(points[leaves == leaf].mean(axis=0), centroids[leaf], atol=1e-5)
    assert int(tree.axis[0]) == 0  # the widest axis first
    with pytest.raises(ValueError, match="at least"):
        render.build_tree(points[:20], 4)
    # Ties (points of one plane) stay on one side, as `leaf` sends them: build and lookup agree.
    planar = points.at[:3000, 1].set(0.0)
    tree, _ = render.build_tree(planar, 4)
    counts = np.bincount(np.asarray(jax.vmap(tree.leaf)(planar)), minlength=16)
    assert counts.sum() == 4096 and counts.max() < 4096


def test_map_step_shrinks_a_lobe_fitted_to_one_sample(key):
    # One heavy sample among many light ones: plain EM would put a lobe on it at the kappa
    # bound; the MAP step (weights rescaled to the effective sample count) keeps it broad.
    u = jax.random.uniform(key, (512, 2))
    directions = jax.vmap(warp.square_to_uniform_sphere)(u)
    values = jnp.full(512, 1e-3).at[0].set(1e3)
    pdf = jnp.full(512, 1 / (4 * jnp.pi))
    mixture = render.default_directional(4)
    for _ in range(8):
        mixture = render.vmf_map_step(mixture, directions, values, pdf)
    assert float(jnp.max(mixture.kappa)) < 10.0
    # With plenty of agreeing samples the lobe does sharpen, toward the data's mean direction.
    axis = jnp.array([0.0, 0.0, 1.0])
    near = jax.vmap(lambda v: warp.to_world(warp.coordinate_system(axis), v))(
        jax.vmap(warp.square_to_uniform_cone, in_axes=(0, None))(u, 0.95)
    )
    fitted = render.default_directional(4)
    for _ in range(8):
        fitted = render.vmf_map_step(fitted, near, jnp.ones(512), pdf)
    top = int(jnp.argmax(fitted.weights))
    assert float(fitted.kappa[top]) > 20.0
    assert float(fitted.mean[top] @ axis) > 0.99


def _guided_steps(scene, guide, max_depth=8, rr="mitsuba", rr_depth=5):
    return _guide.GuidedSteps(scene, guide, max_depth, rr, rr_depth)


def test_guide_off_is_the_unguided_path_tracer(key):
    # With every selection probability 0 the guided integrator draws the same directions from
    # the same uniforms as `render_path`'s (the technique choice reuses the direction's first
    # uniform), so the radiance is bit for bit the same.
    scene = render.cornell_box(light_gap=0.1, width=8, height=8)
    guide = render.initial_guide(render.default_directional(), 3)
    guided = _guided_steps(scene, guide)
    assert guided.step_dimension == render.bounce_dimension(scene)
    u = jax.random.uniform(key, (512, render.path_dimension(scene, max_depth=8)))
    pixel = jnp.array([4, 4])
    f = render.path_integrand(scene)
    expected = jax.vmap(lambda v: f(pixel, v))(u)
    got = jax.vmap(lambda v: _guide.trace_recorded(guided, pixel, v)[0])(u)
    np.testing.assert_array_equal(got, expected)
    assert float(jnp.max(expected)) > 0


def _sharp_guide(key, depth=3, selection=0.8):
    # A deliberately wrong guide: sharp lobes in random directions, sampled 80 % of the time.
    leaves = 2**depth
    mean = jax.vmap(warp.square_to_uniform_sphere)(jax.random.uniform(key, (leaves * 4, 2)))
    directional = jax.vmap(
        lambda m: VonMisesFisherMixture.from_moments(jnp.full(4, 0.25), m, jnp.full(4, 50.0))
    )(mean.reshape(leaves, 4, 3))
    tree, _ = render.build_tree(
        jax.random.uniform(key, (leaves * 8, 3), minval=-1, maxval=1), depth
    )
    return render.Guide(tree, directional, jnp.full(leaves, selection))


def test_packed_lookup_matches_per_array_gathers(key):
    # `sampler_at` packs the cell's arrays into one row for speed; its unpacked member and
    # selection must equal gathering each array by the same leaf (a wrong offset or reshape
    # would mix one lobe's kappa with another's mean).
    tree, _ = render.build_tree(jax.random.uniform(key, (64, 4), minval=-1, maxval=1), 3)
    sharp = _sharp_guide(key)
    guide = render.Guide(tree, sharp.directional, jnp.linspace(0.0, 0.7, 8))
    table = _guide.pack_cells(guide.sampler, guide.selection)
    assert table is not None and table.shape == (8, 4 * 3 + 3 * 4 + 1)
    points = jax.random.uniform(jax.random.fold_in(key, 1), (256, 3), minval=-1, maxval=1)
    normals = jax.vmap(warp.square_to_uniform_sphere)(
        jax.random.uniform(jax.random.fold_in(key, 2), (256, 2))
    )
    packed = jax.vmap(guide.sampler_at)(points, normals)
    leaves = jax.vmap(lambda x, n: guide.tree.leaf(guide.key(x, n)))(points, normals)
    assert len(np.unique(np.asarray(leaves))) > 4
    expected = (jax.tree.map(lambda a: a[leaves], guide.sampler), guide.selection[leaves])
    jax.tree.map(np.testing.assert_array_equal, packed, expected)


def test_furnace_with_a_wrong_guide_within_five_sigma(key):
    # The material component keeps full support, so even a useless guide sampled 80 % of the
    # time leaves the furnace's radiance unbiased. Can fail: a weight divided by the guide's or
    # the material's density alone, or an MIS weight using the material's density while the
    # direction came from the mixture, move the mean by many standard errors.
    albedo, emission, depth = 0.5, 1.0, 6
    scene = render.furnace_sphere(albedo, emission, subdivisions=1)
    steps = _guided_steps(scene, _sharp_guide(key), max_depth=depth, rr="none", rr_depth=1)
    n = 2**14
    u = jax.random.uniform(jax.random.fold_in(key, 1), (n, (depth - 1) * steps.step_dimension))
    d = jax.vmap(warp.square_to_uniform_sphere)(jax.random.uniform(key, (n, 2)))

    def one(direction, row):
        state = steps.start(jnp.zeros(3), direction)
        blocks = jnp.concatenate([row, jnp.zeros(steps.step_dimension)]).reshape(depth, -1)

        def body(carry, u_step):
            state, alive = carry
            new, still = steps.step(state, u_step)
            state = jax.tree.map(lambda a, b: jnp.where(alive, a, b), new, state)
            return (state, alive & still), None

        return jax.lax.scan(body, (state, jnp.asarray(True)), blocks)[0][0].radiance

    values = np.asarray(jax.jit(jax.vmap(one))(d, u), np.float64)
    exact = emission * (1 - albedo**depth) / (1 - albedo)
    mean = values.mean(axis=0)
    error = values.std(axis=0, ddof=1) / np.sqrt(n)
    assert np.all(error < 0.02 * exact)
    np.testing.assert_array_less(np.abs(mean - exact), 5 * error)


@pytest.mark.parametrize("point_set", [None, points.sobol])
def test_guided_furnace_render_within_five_sigma(key, point_set):
    # The whole renderer (training passes, refits, inverse-variance merge) on the furnace, with
    # iid points and with one Sobol' stream per pixel through training and rendering.
    albedo, emission = 0.5, 1.0
    scene = render.furnace_sphere(albedo, emission, subdivisions=1, width=8, height=8)
    result = render.render_guided(
        scene, 64, key=key, max_depth=6, rr="none", training_passes=2, training_spp=8, depth=3,
        points=point_set,
    )  # fmt: skip
    exact = emission * (1 - albedo**6) / (1 - albedo)
    mean = np.asarray(result.image.mean, np.float64).mean(axis=(0, 1))
    error = np.sqrt(np.sum(np.asarray(result.image.standard_error, np.float64) ** 2, (0, 1))) / 64
    np.testing.assert_array_less(np.abs(mean - exact), 5 * error)
    assert [kind for kind, _, _ in result.passes] == ["train", "train", "render"]


@pytest.mark.parametrize("rectangle_sampling", ["area", "spherical"])
def test_indirect_cornell_box_matches_mitsuba(key, rectangle_sampling):
    # Mitsuba 3.9.1 llvm_ad_rgb `path` of cornell_box(light_gap=0.1) at 128 x 128, 24 576 spp,
    # reduced to 4 x 4 block means (tests/data/cornell_indirect_mitsuba_32.npy): the 32 x 32
    # box-filtered image. The guided render's image mean must lie within 3 standard errors of
    # it (both errors counted), and its per-pixel squared errors must match the standard
    # errors it reports. Can fail: a biased mixture weight, the wrong density in either MIS
    # weight, a training pass merged with the wrong weight, or the scene export and the jaxmc
    # scene disagreeing (the reference was rendered from `render.mitsuba_dict`). With
    # spherical rectangles (Mitsuba samples area) also a wrong solid-angle density in NEE or in
    # the emission's MIS weight.
    meta = json.loads((DATA / "cornell_indirect_mitsuba.json").read_text())
    reference = np.load(DATA / meta["image_32"]).astype(np.float64)
    reference_error = np.asarray(meta["mean_standard_error"])
    scene = render.cornell_box(
        light_gap=0.1, width=32, height=32, rectangle_sampling=rectangle_sampling
    )
    result = render.render_guided(scene, 256, key=key, training_passes=3, training_spp=8, depth=5)
    image = np.asarray(result.image.mean, np.float64)
    error = np.asarray(result.image.standard_error, np.float64)
    assert np.all(np.isfinite(image)) and int(np.asarray(result.image.num_invalid).sum()) == 0
    assert float(np.max(np.asarray(result.guide.selection))) > 0  # the guide is in use
    mean_error = np.sqrt(np.sum(error**2, axis=(0, 1))) / 1024
    assert np.all(mean_error < 0.02 * image.mean(axis=(0, 1)))  # power: 3 sigma = 6 %
    np.testing.assert_array_less(
        np.abs(image.mean(axis=(0, 1)) - reference.mean(axis=(0, 1))),
        3 * np.sqrt(mean_error**2 + reference_error**2),
    )
    # Per pixel: z = (jaxmc - reference) / sigma (the reference's per-pixel variance is 16x
    # smaller at 32 x 32 than at 128 x 128). The median of z^2 is chi-square(1)'s, 0.455, for
    # normal errors with the right scale; heavy-tailed pixels (rare bright paths, so sample
    # deviations that are mostly too small) put it at 0.56-0.65 for the unguided tracer too
    # (seeds 0-2, 256 spp), and 0.54-0.66 guided. A standard error half the true one gives 1.8.
    sigma2 = error**2 + meta["pixel_variance_of_reference"] / 16
    lit = reference.max(axis=-1) > 0
    z2 = ((image - reference) ** 2 / sigma2)[lit]
    assert 0.3 < float(np.median(z2)) < 0.8


def test_bad_input(key):
    scene = render.cornell_box(light_gap=0.1, width=4, height=4)
    with pytest.raises(ValueError, match="training_passes"):
        render.render_guided(scene, 8, key=key, training_passes=-1)
    with pytest.raises(ValueError, match="at least"):
        render.render_guided(scene, 3, key=key, training_passes=2, training_spp=2)
    with pytest.raises(ValueError, match="guide="):
        render.render_guided(scene, 8, key=key, training_passes=0)
    with pytest.raises(ValueError, match="include 0"):
        render.render_guided(scene, 8, key=key, selections=(0.5,))
    with pytest.raises(ValueError, match="lights"):
        render.render_guided(render.build_scene(
            [render.SceneObject("floor", render.rectangle(), render.Lambertian(jnp.ones(3)))],
            camera=scene.camera,
        ), 8, key=key)  # fmt: skip
