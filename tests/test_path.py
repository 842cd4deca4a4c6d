"""The path tracer: furnace unbiasedness per integrator and roulette rule, Mitsuba's Cornell box
image mean, options, point sets, and gradients."""

import functools
import json
import pathlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmc import points, render, warp

DATA = pathlib.Path(__file__).parent / "data"
ALBEDO = (0.3, 0.5, 0.7)  # per channel, so roulette on max(throughput) differs from each channel
EMISSION = 1.0
MAX_DEPTH = 6


def _fast_jit(function):
    """jit at XLA optimization level 0, one compilation per argument signature: these programs
    run in well under a second, so the seconds full optimization spends compiling them would be
    the tests' main cost."""
    compiled = {}

    def run(*args):
        leaves, structure = jax.tree.flatten(args)
        signature = (structure, tuple((leaf.shape, leaf.dtype) for leaf in leaves))
        if signature not in compiled:
            lowered = jax.jit(function).lower(*args)
            options = {"xla_backend_optimization_level": 0}
            compiled[signature] = lowered.compile(compiler_options=options)
        return compiled[signature](*args)

    return run


def _furnace_paths(integrator, rr, rr_depth, num_paths, key, dtype):
    scene = render.furnace_sphere(ALBEDO, EMISSION, subdivisions=1, dtype=dtype)
    dimension = render.path_dimension(scene, max_depth=MAX_DEPTH, integrator=integrator)

    def run(scene, u):
        def one(row):
            direction = warp.square_to_uniform_sphere(row[:2])
            return render.trace_path(
                scene, jnp.zeros(3, dtype), direction, row[2:], integrator=integrator,
                max_depth=MAX_DEPTH, rr=rr, rr_depth=rr_depth,
            )  # fmt: skip

        return jax.vmap(one)(u)

    u = points.independent(key, num_paths, dimension, dtype=dtype)
    return np.asarray(_fast_jit(run)(scene, u), np.float64)


def _furnace_exact() -> np.ndarray:
    # At most MAX_DEPTH vertices: Le (1 + a + ... + a^(D-1)) per channel.
    albedo = np.asarray(ALBEDO)
    return EMISSION * (1.0 - albedo**MAX_DEPTH) / (1.0 - albedo)


CASES = [
    ("path", "mitsuba", 2),
    ("path", "pbrt", None),
    ("path", "albedo", None),
    ("path", "none", None),
    ("implicit", "albedo", None),
    ("implicit", "mitsuba", 2),
    ("implicit", "pbrt", None),
]


@pytest.mark.parametrize("integrator, rr, rr_depth", CASES)
def test_furnace_within_five_sigma(integrator, rr, rr_depth, key):
    # Can fail: a missing 1/q after roulette, an MIS weight pair that does not sum to one, a
    # light sample counted twice (NEE and the BRDF hit) or an off-by-one in the depth would
    # move the mean by far more than 5 standard errors (about 0.3 % here).
    values = _furnace_paths(integrator, rr, rr_depth, 2**15, key, jnp.float32)
    assert np.all(np.isfinite(values))
    mean = values.mean(axis=0)
    error = values.std(axis=0, ddof=1) / np.sqrt(values.shape[0])
    exact = _furnace_exact()
    assert np.all(error < 0.01 * exact)
    np.testing.assert_array_less(np.abs(mean - exact), 5.0 * error + 1e-6 * exact)


@pytest.mark.parametrize("integrator, rr, rr_depth", CASES)
def test_furnace_float64(integrator, rr, rr_depth, key):
    with jax.enable_x64(True):
        values = _furnace_paths(integrator, rr, rr_depth, 2**13, key, jnp.float64)
    mean = values.mean(axis=0)
    error = values.std(axis=0, ddof=1) / np.sqrt(values.shape[0])
    np.testing.assert_array_less(np.abs(mean - _furnace_exact()), 5.0 * error)


def test_furnace_without_roulette_is_exact_for_implicit(key):
    # Lambertian cosine sampling has weight = albedo exactly, and every direction sees the
    # same emission: without roulette each implicit path returns the exact answer.
    values = _furnace_paths("implicit", "none", None, 256, key, jnp.float32)
    np.testing.assert_allclose(values, np.broadcast_to(_furnace_exact(), values.shape), rtol=1e-5)


def test_max_depth_one_is_the_emission_seen():
    scene = render.cornell_box(width=4, height=4)
    light = next(iter(scene.primitives_of("light")))
    # A ray from below the light straight up hits its emitting side.
    origin, direction = jnp.array([0.0, 0.5, 0.0]), jnp.array([0.0, 1.0, 0.0])
    value = render.trace_path(scene, origin, direction, jnp.zeros(0), max_depth=1)
    hit = render.closest_hit(scene, origin, direction)
    assert int(hit.primitive) == light
    np.testing.assert_allclose(value, render.emitted_radiance(scene, hit, direction))


def test_dimensions_and_bad_options():
    scene = render.cornell_box(width=4, height=4)
    # Lambertian only: 2 BRDF uniforms, 3 light uniforms, 1 roulette uniform per bounce.
    assert render.bounce_dimension(scene, "path") == 6
    assert render.bounce_dimension(scene, "implicit") == 3
    assert render.path_dimension(scene, max_depth=8) == 2 + 7 * 6
    assert render.path_dimension(scene, max_depth=1) == 2
    with pytest.raises(ValueError, match="integrator"):
        render.path_dimension(scene, max_depth=3, integrator="bidirectional")
    with pytest.raises(ValueError, match="max_depth"):
        render.path_dimension(scene, max_depth=0)
    with pytest.raises(ValueError, match="rr must be"):
        render.render_path(scene, 4, key=jax.random.key(0), rr="sometimes")
    with pytest.raises(ValueError, match="multiple of samples_per_pass"):
        render.render_path(scene, 6, key=jax.random.key(0), samples_per_pass=4)
    with pytest.raises(ValueError, match="u must have shape"):
        render.trace_path(scene, jnp.zeros(3), jnp.ones(3), jnp.zeros(5), max_depth=3)


def test_cornell_box_matches_mitsuba_away_from_the_light(key):
    # Mitsuba 3.9.1 `path` (max_depth 8, rr_depth 5, box filter, 8192 spp) reduced to 32 x 32
    # block means (tests/data/cornell_path_mitsuba_32.npy); a box-filtered pixel is the area
    # average of the radiance, so averaging blocks again gives the 16 x 16 reference exactly.
    # The four pixels that see the light (radiance ~ 17 against ~ 0.2, most of the image's
    # variance) are left out of the region mean. Can fail: a 1 % change of any wall's albedo, a
    # missing bounce, a biased roulette or MIS weights that do not sum to one move the region
    # mean by several of its standard errors (about 0.35 %).
    reference = json.loads((DATA / "cornell_path_mitsuba.json").read_text())
    blocks = np.load(DATA / reference["image_32"]).astype(np.float64)
    expected = blocks.reshape(16, 2, 16, 2, 3).mean(axis=(1, 3))
    region = expected.max(axis=-1) < 1.0
    assert region.sum() == 16 * 16 - 4
    scene = render.cornell_box(width=16, height=16)
    image = render.render_path(scene, 256, key=key, max_depth=8, rr="mitsuba", rr_depth=5)
    mean = np.asarray(image.mean, np.float64)
    error = np.asarray(image.standard_error, np.float64)
    assert np.all(np.isfinite(mean)) and int(np.asarray(image.num_invalid).sum()) == 0
    jaxmc_mean = mean[region].mean(axis=0)
    jaxmc_error = np.sqrt((error[region] ** 2).sum(axis=0)) / region.sum()
    assert np.all(jaxmc_error < 0.005 * jaxmc_mean)
    np.testing.assert_array_less(
        np.abs(jaxmc_mean - expected[region].mean(axis=0)), 3 * jaxmc_error
    )


def test_passes_continue_the_point_sequence(key):
    # Two passes of 8 with a `start`-aware point set equal one pass of 16 (same points).
    scene = render.cornell_box(width=4, height=4)
    options = dict(key=key, max_depth=3, points=points.sobol)
    one = render.render_path(scene, 16, samples_per_pass=16, **options)
    two = render.render_path(scene, 16, samples_per_pass=8, **options)
    np.testing.assert_allclose(two.mean, one.mean, rtol=2e-5, atol=1e-6)
    np.testing.assert_allclose(two.standard_deviation, one.standard_deviation, rtol=1e-3, atol=1e-6)
    np.testing.assert_array_equal(two.count, one.count)


@pytest.mark.parametrize(
    "integrator, rr, point_set, spp, per_pass, max_depth, pose",
    [
        ("path", "mitsuba", None, 8, 4, 8, ((0.3, 0.2, 3.6), (0.0, 0.6, 0.0), (0.0, 1.0, 0.0))),
        ("path", "pbrt", points.sobol, 12, 12, 5, ((-0.4, 0.1, 3.2), (0.1, 0.3, 0.0), (0, 1, 0))),
        ("implicit", "albedo", points.stratified, 36, 36, 6, ((0.3, 0.2, 3.6), (0, 0.85, 0), None)),
        ("path", "none", None, 2, 2, 1, None),  # Mitsuba's camera at 16²: it sees the light
    ],
)
def test_wavefront_loop_equals_the_per_pixel_loop(
    integrator, rr, point_set, spp, per_pass, max_depth, pose, key, monkeypatch
):
    # Path regeneration reorders the work, not the samples: every pixel must get the values
    # of the per-pixel loop (same uniforms, same steps). An odd image with chunks of 5 pixels
    # gives padded segments, several segments per queue and lanes crossing segment ends; a
    # pass count below the slot's capacity (4 of 64) and max_depth 1 (steps read no
    # uniforms) are covered. Can fail: a sample read from the wrong row, a value written to
    # the wrong pixel, a lane lost at a segment end.
    from jaxmc._render import _film

    if pose is None:
        scene = render.cornell_box(width=16, height=16)
    else:
        origin, target, up = pose
        up = (0.0, 1.0, 0.0) if up is None else up
        scene = render.cornell_box(width=7, height=3, look_at=(origin, target, up), fov=40.0)
    options = dict(
        key=key, integrator=integrator, rr=rr, max_depth=max_depth, points=point_set,
        samples_per_pass=per_pass, chunk_pixels=5,
    )  # fmt: skip
    monkeypatch.setattr(_film, "REGENERATION_MIN_SAMPLES", 1)  # small passes regenerate too
    images = {}
    for regeneration in (True, False):
        monkeypatch.setattr(_film, "REGENERATION", regeneration)
        images[regeneration] = render.render_path(scene, spp, **options)
    wavefront, per_pixel = images[True], images[False]
    assert float(jnp.max(wavefront.mean)) > 0.0
    np.testing.assert_allclose(wavefront.mean, per_pixel.mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(
        wavefront.standard_deviation, per_pixel.standard_deviation, rtol=1e-4, atol=1e-6
    )
    np.testing.assert_array_equal(wavefront.count, per_pixel.count)
    np.testing.assert_array_equal(wavefront.num_invalid, per_pixel.num_invalid)
    np.testing.assert_array_equal(wavefront.count, spp)


def test_gradients_match_central_differences(key):
    # d(image mean)/d(scale) for the white albedo and the light's radiance, with common random
    # numbers: the same uniforms for every evaluation, so the difference quotient has no noise
    # from resampling. Can fail: a stop_gradient or a `where` that blocks the path.
    scene = render.cornell_box(width=4, height=4)
    white = scene.materials[0]

    def loss(scales):
        albedo_scale, light_scale = scales[0], scales[1]
        changed = eqx.tree_at(
            lambda s: s.materials[0].reflectance, scene,
            white.reflectance.at[0].multiply(albedo_scale),
        )  # fmt: skip
        changed = eqx.tree_at(
            lambda s: s.emitters.rectangles.radiance, changed,
            scene.emitters.rectangles.radiance * light_scale,
        )  # fmt: skip
        image = render.render_path(changed, 8, key=key, max_depth=4, rr="none")
        return jnp.mean(image.mean)

    scales = jnp.array([1.0, 1.0])
    gradient = np.asarray(jax.grad(loss)(scales))
    assert np.all(np.isfinite(gradient)) and np.all(gradient > 0)
    step = 1e-2
    for axis in range(2):
        bump = jnp.zeros(2).at[axis].set(step)
        central = (float(loss(scales + bump)) - float(loss(scales - bump))) / (2 * step)
        np.testing.assert_allclose(gradient[axis], central, rtol=2e-2)


@functools.cache
def _furnace_tree(branching, max_depth):
    """The compiled furnace tree for one branching factor and depth (threshold is traced)."""

    def run(scene, u, threshold):
        def one(row):
            direction = warp.square_to_uniform_sphere(row[:2])
            return render.trace_distribution(
                scene, jnp.zeros(3), direction, row[2:], max_depth=max_depth,
                branching=branching, threshold=threshold,
            )  # fmt: skip

        return jax.vmap(one)(u)

    return _fast_jit(run)


def _furnace_distribution(branching, threshold, num_paths, key, max_depth=4):
    scene = render.furnace_sphere(ALBEDO, EMISSION, subdivisions=1)
    dimension = render.distribution_dimension(scene, max_depth=max_depth, branching=branching)
    # Threefry uniforms: the tree's program compiles several times faster with them than
    # with `points.independent`, whose hash XLA duplicates into every reader.
    u = jax.random.uniform(key, (num_paths, dimension + 2))
    values = _furnace_tree(branching, max_depth)(scene, u, jnp.asarray(threshold, jnp.float32))
    values = np.asarray(values, np.float64)
    albedo = np.asarray(ALBEDO)
    return values, EMISSION * (1.0 - albedo**max_depth) / (1.0 - albedo)


def test_distribution_ray_tracing_furnace(key):
    # Unbiased without the threshold. With threshold 0.2 the third level's rays (weight
    # max_c (a_c/2)^2 = 0.1225) are never traced, which drops the a^3 Le term: the estimate
    # must come out low by many standard errors (the bias the docs measure).
    values, exact = _furnace_distribution(2, 0.0, 2**13, key)
    mean = values.mean(axis=0)
    error = values.std(axis=0, ddof=1) / np.sqrt(values.shape[0])
    np.testing.assert_array_less(np.abs(mean - exact), 5.0 * error)
    biased, _ = _furnace_distribution(2, 0.2, 2**13, key)
    biased_mean = biased.mean(axis=0)
    assert np.all(biased_mean < exact - 5.0 * error), (biased_mean, exact, error)
    np.testing.assert_allclose(biased_mean, exact - np.asarray(ALBEDO) ** 3, atol=5 * error.max())


def test_distribution_options():
    scene = render.cornell_box(width=4, height=4)
    with pytest.raises(ValueError, match="no Russian roulette"):
        render.render_path(scene, 4, key=jax.random.key(0), integrator="distribution", rr="pbrt")
    with pytest.raises(ValueError, match="branching"):
        render.render_path(scene, 4, key=jax.random.key(0), integrator="distribution", branching=0)
    # Two levels of 5 uniforms (3 light + 2 BRDF) plus 2 x 2 secondary BRDF uniforms on level 1.
    assert render.distribution_dimension(scene, max_depth=3, branching=2) == 5 + 4 + 2 * 5
    # Through render_path (a small tree: its compilation is the cost).
    image = render.render_path(
        scene, 4, key=jax.random.key(0), integrator="distribution", max_depth=3, branching=1
    )
    assert np.all(np.isfinite(np.asarray(image.mean))) and image.mean.shape == (4, 4, 3)


def test_padded_stratified_has_one_point_per_cell_in_every_pair(key):
    u = np.asarray(render.padded_stratified(key, 16, 5))
    assert u.shape == (16, 5) and np.all((u >= 0) & (u < 1))
    for first in (0, 2):
        cells = np.floor(u[:, first : first + 2] * 4).astype(int)
        assert len({tuple(cell) for cell in cells}) == 16
    assert sorted(np.floor(u[:, 4] * 16).astype(int)) == list(range(16))
    # Groups are permuted independently: the pairs' strata are not matched row by row.
    assert not np.array_equal(np.floor(u[:, 0] * 4), np.floor(u[:, 2] * 4))
    with pytest.raises(ValueError, match="m²"):
        render.padded_stratified(key, 12, 2)


def test_cli_render_writes_png_hdr_and_error(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "cornell.png"
    result = subprocess.run(
        [sys.executable, "-m", "jaxmc", "render", "cornell-box", "--spp", "8", "--size", "8",
         "8", "--max-depth", "3", "--sampler", "sobol", "--samples-per-pass", "4",
         "--no-progress", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert out.stat().st_size > 0
    hdr = render.read_pfm(tmp_path / "cornell.pfm")
    error = render.read_pfm(tmp_path / "cornell_standard_error.pfm")
    assert hdr.shape == error.shape == (8, 8, 3) and np.all(np.isfinite(hdr))
    assert "M paths/s" in result.stdout and "image mean" in result.stdout


def test_cornell_path_example_smoke(tmp_path):
    import subprocess
    import sys

    root = pathlib.Path(__file__).resolve().parent.parent
    result = subprocess.run(
        [sys.executable, str(root / "examples" / "cornell_path.py"), "--fast", "--out",
         str(tmp_path)],
        capture_output=True, text=True, timeout=600, cwd=root,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    for name in ("cornell_path.png", "cornell_path_convergence.png", "cornell_path_sobol.pfm"):
        assert (tmp_path / name).stat().st_size > 0
    assert result.stdout.count("\n") >= 5 and "sobol" in result.stdout
