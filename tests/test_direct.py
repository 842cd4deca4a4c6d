"""Direct illumination: light, BRDF and MIS estimators, `render_direct` and the example."""

import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmc import points, render
from jaxmc.render import direct_dimension, direct_illumination, render_direct

ROOT = Path(__file__).resolve().parents[1]
POSITION = (0.0, 0.0, 1.5)
NORMAL = (0.0, 1.0, 0.0)


def _mirror_of_light_center():
    """wo at the mirror direction of the light's centre (0, 3, 0) seen from POSITION."""
    wo = np.array([0.0, 3.0, 1.5])
    return wo / np.linalg.norm(wo)


def _samples(scene, wo, strategy, num, seed, light_samples=1, heuristic="balance"):
    dimension = direct_dimension(scene, strategy=strategy, light_samples=light_samples)
    u = points.independent(jax.random.key(seed), num, dimension)
    material = scene.material_of[scene.primitives_of("ground")[0]]

    def one(x):
        return direct_illumination(
            scene, jnp.asarray(POSITION), jnp.asarray(NORMAL), jnp.asarray(wo), material, x,
            strategy=strategy, heuristic=heuristic, light_samples=light_samples,
        )  # fmt: skip

    return np.asarray(jax.jit(jax.vmap(one))(u), np.float64)


def _light_vertices(scene):
    lights = scene.emitters.rectangles
    origin, edge1, edge2 = lights.origin[0], lights.edge1[0], lights.edge2[0]
    return jnp.stack([origin, origin + edge1, origin + edge1 + edge2, origin + edge2])


@pytest.mark.parametrize(
    ("strategy", "light_samples", "heuristic"),
    [("light", 1, "balance"), ("light", 4, "balance"), ("brdf", 1, "balance"),
     ("mis", 1, "balance"), ("mis", 3, "power")],
)  # fmt: skip
def test_lambertian_matches_polygon_irradiance(strategy, light_samples, heuristic):
    scene = render.soft_shadow_scene(width=4, height=4)
    wo = np.array([0.0, 0.6, 0.8])
    vertices = _light_vertices(scene)
    lights = scene.emitters.rectangles
    exact = np.asarray(
        render.polygon_irradiance(jnp.asarray(POSITION), jnp.asarray(NORMAL), vertices,
                                  lights.radiance[0]) * 0.5 / np.pi
    )  # fmt: skip
    # The point sees the whole light (the occluder's shadow falls around the origin).
    assert render.visible(scene, jnp.asarray(POSITION), vertices.mean(0), jnp.asarray(NORMAL))
    values = _samples(scene, wo, strategy, 2**14, 1, light_samples, heuristic)
    mean = values.mean(0)
    error = values.std(0, ddof=1) / np.sqrt(len(values))
    assert np.all(np.isfinite(values))
    assert np.all(np.abs(mean - exact) <= 5 * error + 1e-6 * exact), (mean, exact, error)


@pytest.mark.parametrize(
    "material", [render.Phong(0.1, 0.8, 40.0), render.GGX(0.3, 0.9)], ids=["phong", "ggx"]
)
def test_glossy_strategies_agree(material):
    scene = render.soft_shadow_scene(light_size=1.5, ground_material=material, width=4, height=4)
    wo = _mirror_of_light_center()
    estimates = {}
    for seed, strategy in enumerate(["light", "brdf", "mis"]):
        values = _samples(scene, wo, strategy, 2**15, 10 + seed)
        estimates[strategy] = (values.mean(0), values.std(0, ddof=1) / np.sqrt(len(values)))
    for first in estimates:
        for second in estimates:
            (a, sa), (b, sb) = estimates[first], estimates[second]
            assert np.all(np.abs(a - b) <= 5 * np.hypot(sa, sb)), (first, second, estimates)


@pytest.mark.parametrize("size", [0.1, 4.0], ids=["small_light", "large_light"])
@pytest.mark.parametrize(
    "material", [render.Lambertian(0.5), render.Phong(0.0, 0.9, 200.0)], ids=["diffuse", "glossy"]
)
def test_veach_bound_balance_heuristic(material, size):
    """Veach's thesis, Theorem 9.2, for n_light = n_brdf = 1:

    Var(balance MIS) <= Var(any other weighting with the same counts) + (1/min n_i - 1/sum n_i) mu^2
    = min(Var(light only), Var(BRDF only)) + mu^2 / 2,

    since using one technique alone is the weighting (1, 0) or (0, 1). The variances are sample
    variances of 2^15 one-sample estimates; the bound gets 5 standard errors of the variance
    estimates as slack. MIS must also stay below a quarter of the worse technique's variance.
    """
    scene = render.soft_shadow_scene(light_size=size, ground_material=material, width=4, height=4)
    wo = _mirror_of_light_center()
    stats = {}
    for strategy in ["light", "brdf", "mis"]:
        values = _samples(scene, wo, strategy, 2**15, 7)[:, 0]
        centred = values - values.mean()
        variance = centred.var()
        variance_error = np.sqrt(max(np.mean(centred**4) - variance**2, 0.0) / len(values))
        stats[strategy] = (values.mean(), variance, variance_error)
    mean = stats["mis"][0]
    best = min(("light", "brdf"), key=lambda s: stats[s][1])
    worst = "brdf" if best == "light" else "light"
    slack = 5 * np.hypot(stats["mis"][2], stats[best][2])
    assert stats["mis"][1] <= stats[best][1] + 0.5 * mean**2 + slack, stats
    assert stats["mis"][1] <= 0.25 * stats[worst][1], stats


def test_dtypes_mis_and_render(dtype):
    """MIS matches Lambert's formula in float32 and float64; a float64 4 x 3 render is finite."""
    scene = render.soft_shadow_scene(width=4, height=3, dtype=dtype)
    material = scene.material_of[scene.primitives_of("ground")[0]]
    u = points.independent(jax.random.key(5), 2**13, direct_dimension(scene), dtype=dtype)
    position, normal = jnp.asarray(POSITION, dtype), jnp.asarray(NORMAL, dtype)
    wo = jnp.asarray([0.0, 0.6, 0.8], dtype)
    values = jax.jit(
        jax.vmap(lambda x: direct_illumination(scene, position, normal, wo, material, x))
    )(u)
    assert values.dtype == dtype
    lights = scene.emitters.rectangles
    exact = np.asarray(
        render.polygon_irradiance(position, normal, _light_vertices(scene), lights.radiance[0])
    ) * (0.5 / np.pi)
    values = np.asarray(values, np.float64)
    error = values.std(0, ddof=1) / np.sqrt(len(values))
    assert np.all(np.abs(values.mean(0) - exact) <= 5 * error), (values.mean(0), exact)
    if dtype != jnp.float64:
        return  # float32 renders are covered by test_render_direct_small_image
    image = render_direct(scene, 4, key=jax.random.key(2), light_samples=2)
    assert image.mean.dtype == dtype
    assert np.all(np.isfinite(np.asarray(image.mean)))


def test_delta_material_takes_brdf_sample_only():
    scene = render.soft_shadow_scene(ground_material=render.Mirror(0.9), width=4, height=4)
    wo = _mirror_of_light_center()
    mis = _samples(scene, wo, "mis", 64, 2)
    brdf = _samples(scene, wo, "brdf", 64, 2)
    light = _samples(scene, wo, "light", 64, 2)
    # A mirror pointed at the light centre sees the light's radiance times the reflectance.
    np.testing.assert_allclose(mis, brdf, rtol=1e-6)
    np.testing.assert_allclose(mis, 0.9 * 4.0, rtol=1e-5)
    assert np.all(light == 0.0)


def test_bad_options():
    scene = render.soft_shadow_scene(width=4, height=4)
    with pytest.raises(ValueError, match="strategy"):
        direct_dimension(scene, strategy="path")
    with pytest.raises(ValueError, match="light_samples"):
        direct_dimension(scene, light_samples=0)
    with pytest.raises(ValueError, match="u must have shape"):
        direct_illumination(scene, jnp.zeros(3), jnp.asarray(NORMAL), jnp.asarray(NORMAL), 0,
                            jnp.zeros(4))  # fmt: skip
    with pytest.raises(ValueError, match="stratified"):
        render_direct(scene, 8, key=jax.random.key(0), points=points.stratified)


def test_render_direct_small_image():
    scene = render.soft_shadow_scene(width=8, height=6)
    first = render_direct(scene, 9, key=jax.random.key(0), points=points.stratified,
                          light_samples=2, chunk_pixels=20)  # fmt: skip
    second = render_direct(scene, 16, key=jax.random.key(1), strategy="light")
    for estimate in (first, second):
        assert estimate.mean.shape == (6, 8, 3)
        assert estimate.standard_error.shape == (6, 8, 3)
        assert np.all(np.isfinite(np.asarray(estimate.mean)))
        assert np.all(np.asarray(estimate.num_invalid) == 0)
    mean = np.asarray(first.mean, np.float64)
    error = np.asarray(first.standard_error, np.float64)
    # Lit pixels (non-zero mean) show a positive error.
    lit = mean > 0
    assert lit.sum() > 0.5 * mean.size
    assert np.all(error[lit] > 0)
    other = np.asarray(second.mean, np.float64)
    other_error = np.asarray(second.standard_error, np.float64)
    # Image means agree: the errors of independent pixels add in quadrature.
    difference = mean.mean() - other.mean()
    combined = np.sqrt(np.sum(error**2) + np.sum(other_error**2)) / mean.size
    assert abs(difference) <= 5 * combined, (difference, combined)


def test_soft_shadows_example_smoke(tmp_path):
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "soft_shadows.py"), "--fast", "--out",
         str(tmp_path)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "soft_shadows.png").stat().st_size > 0
    assert (tmp_path / "soft_shadows_standard_error.png").stat().st_size > 0
    assert "mean standard error" in result.stdout


def test_cornell_direct_example_smoke(tmp_path):
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "cornell_direct.py"), "--fast", "--spp", "4",
         "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    for name in (
        "cornell_direct.png",
        "cornell_direct_standard_error.png",
        "cornell_direct_mis.pfm",
    ):
        assert (tmp_path / name).stat().st_size > 0
    image = render.read_pfm(tmp_path / "cornell_direct_mis.pfm")
    assert image.shape == (32, 32, 3) and np.all(np.isfinite(image)) and image.max() > 1.0
    assert result.stdout.count("efficiency") == 3
