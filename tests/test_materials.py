"""Materials: sampling vs pdf (chi-square), normalization, energy bounds, reciprocity, weights.

Significance: the chi-square family (every non-delta material at every tested wo) shares a
family-wise level of 0.01 (Šidák-corrected per test). Monte Carlo checks use 5 standard errors.
All seeds are fixed.
"""

import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest

from jaxmc import testing, warp
from jaxmc._render._materials import (
    GGX,
    AbstractMaterial,
    GGXConductor,
    Lambertian,
    Mirror,
    Phong,
    conductor_fresnel,
    directional_albedo,
    reflect,
    schlick_fresnel,
    select_material,
    stack_materials,
)

GOLD_ETA = (0.143, 0.374, 1.442)
GOLD_K = (3.983, 2.385, 1.603)

MATERIALS = {
    "lambertian": lambda: Lambertian([0.8, 0.5, 0.2]),
    "phong": lambda: Phong([0.3, 0.2, 0.1], [0.6, 0.7, 0.8], 12.0),
    "ggx": lambda: GGX(0.35, [0.95, 0.64, 0.54]),
    "ggx_anisotropic": lambda: GGX([0.15, 0.5], 1.0),
    "conductor": lambda: GGXConductor(0.2, GOLD_ETA, GOLD_K),
}
NON_DELTA = sorted(MATERIALS)
POLAR_DEGREES = (0.0, 50.0, 85.0)  # chi-square incidence angles (normal, oblique, grazing)
ALBEDO_DEGREES = (0.0, 45.0, 80.0, 89.9)
CHI2_FAMILY = len(NON_DELTA) * len(POLAR_DEGREES) + 2  # + the two sharp lobes


def direction(theta_degrees: float, phi: float = 0.7, dtype=None) -> jax.Array:
    theta = np.radians(theta_degrees)
    value = [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]
    return jnp.asarray(value, dtype if dtype is not None else jnp.zeros(()).dtype)


def _fast_jit(function):
    """jit compiled at XLA optimization level 0: these programs run for milliseconds, so the
    seconds that full optimization spends compiling them are the tests' main cost."""

    def run(*args):
        lowered = jax.jit(function).lower(*args)
        return lowered.compile(compiler_options={"xla_backend_optimization_level": 0})(*args)

    return run


@_fast_jit
def _sample_batch(material, wo, points):
    return jax.vmap(lambda u: material.sample(wo, u))(points)


def _failure_density(material: AbstractMaterial, wo, wi):
    """Density of the samples that fall below the horizon (failed samples), built from the warps
    independently of the material's own pdf code."""
    if isinstance(material, Phong):
        frame = warp.coordinate_system(reflect(wo))
        lobe = warp.square_to_power_cosine_hemisphere_pdf(
            warp.to_local(frame, wi), material.exponent.astype(wo.dtype)
        )
        return material.glossy_probability(wo.dtype) * lobe
    if isinstance(material, GGX | GGXConductor):
        total = wo + wi
        half = total / jnp.maximum(jnp.linalg.norm(total), 1e-30)
        visible = warp.square_to_ggx_visible_pdf(half, wo, material.alpha.astype(wo.dtype))
        cosine = jnp.dot(wo, half)
        return jnp.where(cosine > 0.0, visible / (4.0 * jnp.where(cosine > 0.0, cosine, 1.0)), 0.0)
    return jnp.zeros((), wo.dtype)


def _sphere_pdf(material, wo):
    """The density of `sample` on the whole sphere: the material's pdf above the horizon and the
    failed samples' density below it."""

    def pdf(wi):
        return jnp.where(wi[2] > 0.0, material.pdf(wo, wi), _failure_density(material, wo, wi))

    return pdf


def _chi2(material, wo, key, *, num_samples=200_000, domain=None, bins=(64, 64)):
    points = jax.random.uniform(key, (num_samples, material.dimension))
    samples = _sample_batch(material, wo, points)
    wi = np.asarray(samples.wi)
    pdf = np.asarray(samples.pdf)
    # Failed samples (below the horizon) have pdf 0; every sample above has a positive pdf.
    assert np.all(pdf[wi[:, 2] > 0.0] > 0.0)
    assert np.all(pdf[wi[:, 2] <= 0.0] == 0.0)
    lookup = jax.jit(jax.vmap(lambda w: material.pdf(wo, w)))(samples.wi)
    np.testing.assert_allclose(np.asarray(lookup), pdf, rtol=2e-4, atol=1e-6)
    return testing.chi2_test(
        wi,
        _sphere_pdf(material, wo),
        domain if domain is not None else "sphere",
        bins=bins,
        num_tests=CHI2_FAMILY,
        integral_tolerance=2e-4,
    )


@pytest.mark.parametrize("theta", POLAR_DEGREES)
@pytest.mark.parametrize("name", NON_DELTA)
def test_sampling_matches_pdf(name, theta, key):
    """Histogram of sampled wi (including failed samples below the horizon) vs the pdf."""
    material = MATERIALS[name]()
    key = jax.random.fold_in(key, NON_DELTA.index(name) * 10 + POLAR_DEGREES.index(theta))
    domain = "hemisphere" if name == "lambertian" else "sphere"
    bins = (32, 64) if name == "lambertian" else (64, 64)
    result = _chi2(material, direction(theta), key, domain=domain, bins=bins)
    assert result.passed, result.message


@pytest.mark.parametrize(
    "material",
    [Phong(0.0, 0.9, 400.0), GGX(0.04, 0.9)],
    ids=["phong_n400", "ggx_alpha0.04"],
)
def test_sharp_lobes_at_normal_incidence(material, key):
    """Sharp lobes about +z, binned with cells concentrated near the pole."""
    width = 1.0 / 400.0 if isinstance(material, Phong) else 0.04**2
    domain = testing.SphericalDomain(upper_only=False, concentration=width)
    result = _chi2(material, direction(0.0), jax.random.fold_in(key, 99), domain=domain)
    assert result.passed, result.message


@pytest.mark.parametrize("theta", (0.0, 80.0))
@pytest.mark.parametrize("name", ["lambertian", "phong", "ggx", "conductor"])
def test_pdf_normalization(name, theta):
    """The sampling density integrates to 1 over the sphere; over the hemisphere the material's
    pdf integrates to 1 exactly for Lambertian (and Phong at normal incidence) and to at most 1
    otherwise (the rest is the failed samples' mass)."""
    with jax.enable_x64(True):
        material = MATERIALS[name]()
        wo = direction(theta)
        full = testing.pdf_normalization(_sphere_pdf(material, wo), "sphere", tolerance=1e-4)
        assert full.passed, full.message
        upper = testing.pdf_integral(lambda wi: material.pdf(wo, wi), "hemisphere")
        if name == "lambertian" or (name == "phong" and theta == 0.0):
            assert abs(upper.value - 1.0) < 1e-4, upper
        else:
            assert upper.value <= 1.0 + 1e-4, upper


def _upper_directions(key, count, dtype):
    u = jax.random.uniform(key, (count, 2), dtype)
    return jax.vmap(warp.square_to_uniform_hemisphere)(u)


AWKWARD = {
    "normal": (0.0, 0.0, 1.0),
    "grazing": (float(np.sqrt(1.0 - 1e-12)), 0.0, 1e-6),
    "horizon": (1.0, 0.0, 0.0),
    "below": (0.6, 0.0, -0.8),
}
AWKWARD_WO = np.repeat(list(AWKWARD), len(AWKWARD))
AWKWARD_WI = np.tile(list(AWKWARD), len(AWKWARD))


@_fast_jit
def _forward(material, wo_batch, points, uniform, pair_wo, pair_wi, awkward_wo, awkward_wi):
    """Everything the consistency test needs, in one compiled program per material and dtype:
    samples and the eval at them (per wo), a uniform-hemisphere albedo contribution, eval in
    both orders of random pairs, and eval / pdf / sample at awkward directions."""

    def per_wo(wo):
        samples = jax.vmap(lambda u: material.sample(wo, u))(points)
        at_samples = jax.vmap(lambda wi: material.eval(wo, wi))(samples.wi)
        pdf_at_samples = jax.vmap(lambda wi: material.pdf(wo, wi))(samples.wi)

        def uniform_contribution(u):
            wi = warp.square_to_uniform_hemisphere(u)
            return material.eval(wo, wi) * wi[2] / warp.square_to_uniform_hemisphere_pdf(wi)

        return samples, at_samples, pdf_at_samples, jax.vmap(uniform_contribution)(uniform)

    forward = jax.vmap(material.eval)(pair_wo, pair_wi)
    backward = jax.vmap(material.eval)(pair_wi, pair_wo)
    u = points[0]
    awkward = jax.vmap(
        lambda wo, wi: (material.eval(wo, wi), material.pdf(wo, wi), material.sample(wo, u))
    )(awkward_wo, awkward_wi)
    return jax.vmap(per_wo)(wo_batch), (forward, backward), awkward


def _mean_and_error(values):
    """Mean and standard error over axis 1 (samples), host float64."""
    values = np.asarray(values, np.float64)
    return values.mean(axis=1), values.std(axis=1, ddof=1) / np.sqrt(values.shape[1])


CONSISTENCY = ["lambertian", "phong", "ggx", "conductor"]  # anisotropy: chi-square only


@pytest.mark.parametrize("name", CONSISTENCY)
def test_material_consistency(name, key, dtype):
    """For each material, in float32 and float64:

    - weight == eval cos / pdf where pdf > 0, weight == 0 elsewhere, and pdf(wo, sample.wi)
      equals the sample's pdf;
    - albedo <= 1 (one-sided, 5 sigma) at several wo including grazing ones, and <= albedo_bound;
    - the albedo estimated by `sample` weights agrees with the uniform-hemisphere estimate of
      ∫ f cos dω (two independent estimators, 5 sigma); Lambertian gives rho exactly (cosine
      sampling) and within 5 sigma (uniform); Phong gives kd + ks at normal incidence;
    - reciprocity f(wo, wi) = f(wi, wo) on random pairs;
    - no NaN at normal, grazing, horizon and below-horizon directions, where (on or below the
      horizon) the value, pdf and weight are 0.
    """
    material = MATERIALS[name]()
    num_samples = 1 << 16
    keys = jax.random.split(jax.random.fold_in(key, CONSISTENCY.index(name)), 4)
    points = jax.random.uniform(keys[0], (num_samples, material.dimension), dtype)
    uniform = jax.random.uniform(keys[1], (num_samples, 2), dtype)
    pair_wo = _upper_directions(keys[2], 2048, dtype)
    pair_wi = _upper_directions(keys[3], 2048, dtype)
    wo_batch = jnp.stack([direction(theta, dtype=dtype) for theta in ALBEDO_DEGREES])
    awkward_wo = jnp.asarray([AWKWARD[label] for label in AWKWARD_WO], dtype)
    awkward_wi = jnp.asarray([AWKWARD[label] for label in AWKWARD_WI], dtype)
    per_wo, (forward, backward), awkward = _forward(
        material, wo_batch, points, uniform, pair_wo, pair_wi, awkward_wo, awkward_wi
    )
    samples, at_samples, pdf_at_samples, uniform_values = per_wo
    float32 = dtype == jnp.float32
    assert samples.wi.dtype == dtype and samples.weight.dtype == dtype and at_samples.dtype == dtype

    # weight == eval cos / pdf, and the sample's pdf is the material's pdf.
    pdf = np.asarray(samples.pdf)
    weight = np.asarray(samples.weight)
    valid = pdf > 0.0
    assert np.all(np.mean(valid, axis=1) > 0.5)
    cosine = np.asarray(samples.wi)[..., 2:3]
    expected = np.asarray(at_samples) * cosine / np.where(valid, pdf, 1.0)[..., None]
    rtol = 2e-4 if float32 else 1e-9
    np.testing.assert_allclose(weight[valid], expected[valid], rtol=rtol, atol=1e-6)
    assert np.all(weight[~valid] == 0.0)
    np.testing.assert_allclose(np.asarray(pdf_at_samples), pdf, rtol=rtol, atol=1e-6)
    assert not np.any(np.asarray(samples.delta))

    # Energy: two independent albedo estimators, each <= 1 and <= albedo_bound.
    mean_s, error_s = _mean_and_error(weight)
    mean_u, error_u = _mean_and_error(uniform_values)
    assert np.all(np.isfinite(mean_s)) and np.all(np.isfinite(mean_u))
    assert np.all(mean_s <= 1.0 + 5.0 * error_s + 1e-6), mean_s
    assert np.all(mean_u <= 1.0 + 5.0 * error_u + 1e-6), mean_u
    bound = np.asarray(material.albedo_bound())
    assert np.all(mean_s <= bound + 5.0 * error_s + 1e-6)
    combined = np.sqrt(error_s**2 + error_u**2)
    assert np.all(np.abs(mean_s - mean_u) <= 5.0 * combined + 1e-6), (mean_s, mean_u, combined)
    if name == "lambertian":
        rho = np.asarray(material.reflectance)
        np.testing.assert_allclose(mean_s, np.broadcast_to(rho, mean_s.shape), rtol=1e-6)
        assert np.all(np.abs(mean_u - rho) <= 5.0 * error_u), (mean_u, rho)
    if name == "phong":
        # At normal incidence the glossy lobe lies inside the hemisphere: albedo = kd + ks.
        expected = np.asarray(material.diffuse + material.specular)
        assert np.all(np.abs(mean_s[0] - expected) <= 5.0 * error_s[0]), (mean_s[0], expected)

    # Reciprocity.
    np.testing.assert_allclose(
        np.asarray(forward), np.asarray(backward), rtol=1e-4 if float32 else 1e-10, atol=1e-6
    )

    # Awkward directions: finite everywhere, zero on or below the horizon.
    value, pdf, sample = np.asarray(awkward[0]), np.asarray(awkward[1]), awkward[2]
    for leaf in (value, pdf, sample.wi, sample.pdf, sample.weight):
        assert np.all(np.isfinite(np.asarray(leaf)))
    below = np.isin(AWKWARD_WO, ["horizon", "below"]) | np.isin(AWKWARD_WI, ["horizon", "below"])
    assert np.all(value[below] == 0.0) and np.all(pdf[below] == 0.0)
    wo_below = np.isin(AWKWARD_WO, ["horizon", "below"])
    assert np.all(np.asarray(sample.pdf)[wo_below] == 0.0)
    assert np.all(np.asarray(sample.weight)[wo_below] == 0.0)
    # Eager evaluation (no jit, no vmap) agrees with the compiled one.
    np.testing.assert_allclose(
        np.asarray(material.eval(awkward_wo[1], awkward_wi[1])), value[1], rtol=1e-6
    )


@pytest.mark.parametrize("name", ["lambertian", "phong", "ggx", "conductor", "mirror"])
def test_gradients_are_finite(name):
    """Gradients of eval + pdf + sample weight with respect to the parameters, wo and wi are
    finite at normal, grazing, horizon and below-horizon directions (float32, the default)."""
    material = Mirror([0.9, 0.8, 0.7]) if name == "mirror" else MATERIALS[name]()
    u = jnp.full((material.dimension,), 0.37)
    awkward_wo = jnp.asarray([AWKWARD[label] for label in AWKWARD_WO])
    awkward_wi = jnp.asarray([AWKWARD[label] for label in AWKWARD_WI])

    def loss(material, wo, wi):
        sample = material.sample(wo, u)
        return jnp.sum(material.eval(wo, wi)) + material.pdf(wo, wi) + jnp.sum(sample.weight)

    gradient = jax.vmap(jax.grad(loss, argnums=(0, 1, 2)), in_axes=(None, 0, 0))
    for leaf in jax.tree.leaves(_fast_jit(gradient)(material, awkward_wo, awkward_wi)):
        assert np.all(np.isfinite(np.asarray(leaf)))


def test_directional_albedo_helper(key):
    material = Lambertian([0.8, 0.5, 0.2])
    points = jax.random.uniform(key, (1024, 2))
    estimate = directional_albedo(material, direction(30.0), points)
    np.testing.assert_allclose(np.asarray(estimate.mean), [0.8, 0.5, 0.2], rtol=1e-6)
    with pytest.raises(ValueError, match="points"):
        directional_albedo(material, direction(30.0), points[:, :1])


def test_smooth_white_ggx_reflects_almost_everything(key):
    """GGX with F = 1 and small roughness at normal incidence loses almost no energy (a check of
    the absolute scale of the weights independent of the other materials)."""
    estimate = directional_albedo(
        GGX(0.05, 1.0), direction(0.0), jax.random.uniform(key, (1 << 14, 2))
    )
    assert np.all(np.asarray(estimate.mean) > 0.99)
    assert np.all(np.asarray(estimate.mean) <= 1.0 + 1e-6)


def _textbook_ggx(wo, wi, alpha, fresnel):
    """D F G2 / (4 cos_o cos_i) with G2 = 1 / (1 + Lambda_o + Lambda_i), isotropic, numpy."""
    half = (wo + wi) / np.linalg.norm(wo + wi, axis=1, keepdims=True)
    cos_h = half[:, 2]
    tan2_h = (1.0 - cos_h**2) / cos_h**2
    distribution = 1.0 / (np.pi * alpha**2 * cos_h**4 * (1.0 + tan2_h / alpha**2) ** 2)

    def smith_lambda(v):
        tan2 = (1.0 - v[:, 2] ** 2) / v[:, 2] ** 2
        return 0.5 * (np.sqrt(1.0 + alpha**2 * tan2) - 1.0)

    g2 = 1.0 / (1.0 + smith_lambda(wo) + smith_lambda(wi))
    cos_d = np.sum(wo * half, axis=1)
    return distribution[:, None] * fresnel(cos_d) * g2[:, None] / (4.0 * wo[:, 2:3] * wi[:, 2:3])


def _complex_fresnel(eta, k, cos_i):
    """Unpolarized Fresnel reflectance from the complex Fresnel equations (numpy complex)."""
    n = np.asarray(eta)[None, :] + 1j * np.asarray(k)[None, :]
    cos_i = cos_i[:, None]
    cos_t = np.sqrt(1.0 - (1.0 - cos_i**2) / n**2)
    r_s = (cos_i - n * cos_t) / (cos_i + n * cos_t)
    r_p = (n * cos_i - cos_t) / (n * cos_i + cos_t)
    return 0.5 * (np.abs(r_s) ** 2 + np.abs(r_p) ** 2)


def test_ggx_matches_textbook_formula(key):
    with jax.enable_x64(True):
        first_key, second_key = jax.random.split(key)
        wo = _upper_directions(first_key, 1000, jnp.float64)
        wi = _upper_directions(second_key, 1000, jnp.float64)
        f0 = np.array([0.9, 0.5, 0.1])
        material = GGX(0.3, f0)
        expected = _textbook_ggx(
            np.asarray(wo),
            np.asarray(wi),
            0.3,
            lambda c: f0 + (1.0 - f0) * (1.0 - c[:, None]) ** 5,
        )
        np.testing.assert_allclose(
            np.asarray(_fast_jit(jax.vmap(material.eval))(wo, wi)), expected, rtol=1e-9
        )
        conductor = GGXConductor(0.3, GOLD_ETA, GOLD_K)
        expected = _textbook_ggx(
            np.asarray(wo), np.asarray(wi), 0.3, lambda c: _complex_fresnel(GOLD_ETA, GOLD_K, c)
        )
        np.testing.assert_allclose(
            np.asarray(_fast_jit(jax.vmap(conductor.eval))(wo, wi)), expected, rtol=1e-9
        )


def test_fresnel_terms():
    with jax.enable_x64(True):
        cosines = jnp.linspace(0.0, 1.0, 101)
        batched = jax.jit(jax.vmap(conductor_fresnel, in_axes=(None, None, 0)))
        for eta, k in [
            (GOLD_ETA, GOLD_K),
            ((1.5, 1.5, 1.5), (0.0, 0.0, 0.0)),
            ((0.2,) * 3, (3.0,) * 3),
        ]:
            values = batched(jnp.asarray(eta), jnp.asarray(k), cosines)
            expected = _complex_fresnel(eta, k, np.asarray(cosines))
            np.testing.assert_allclose(np.asarray(values), expected, rtol=1e-9, atol=1e-12)
        f0 = jnp.asarray([0.04, 0.5, 1.0])
        np.testing.assert_allclose(np.asarray(schlick_fresnel(f0, 1.0)), np.asarray(f0))
        np.testing.assert_allclose(np.asarray(schlick_fresnel(f0, 0.0)), 1.0)
    # Grazing incidence is total reflection; the degenerate eta = 1, k = 0 (no interface) is 0.
    np.testing.assert_allclose(
        np.asarray(conductor_fresnel(jnp.asarray(GOLD_ETA), jnp.asarray(GOLD_K), 0.0)),
        1.0,
        rtol=1e-6,
    )
    values = conductor_fresnel(jnp.ones(3), jnp.zeros(3), 0.0)
    np.testing.assert_allclose(np.asarray(values), 0.0)


def test_mirror(dtype):
    mirror = Mirror([0.9, 0.8, 0.7])
    wo = direction(40.0, dtype=dtype)
    sample = mirror.sample(wo, jnp.zeros(2, dtype))
    np.testing.assert_allclose(np.asarray(sample.wi), np.asarray(reflect(wo)))
    np.testing.assert_allclose(np.asarray(sample.weight), [0.9, 0.8, 0.7], rtol=1e-6)
    assert bool(sample.delta) and float(sample.pdf) == 1.0 and mirror.is_delta
    assert np.all(np.asarray(mirror.eval(wo, sample.wi)) == 0.0)
    assert float(mirror.pdf(wo, sample.wi)) == 0.0


def test_stack_and_select(dtype):
    materials = [Phong(0.1 * i, 0.5, 5.0 + i) for i in range(3)]
    stacked = stack_materials(materials)
    assert isinstance(stacked, Phong) and stacked.diffuse.shape == (3, 3)
    assert stacked.exponent.shape == (3,)
    wo, wi = direction(30.0, dtype=dtype), direction(20.0, phi=2.0, dtype=dtype)

    def value(index):
        return select_material(stacked, index).eval(wo, wi)

    batched = jax.jit(jax.vmap(value))(jnp.arange(3))
    for index, material in enumerate(materials):
        single = select_material(stacked, index)
        np.testing.assert_array_equal(np.asarray(single.exponent), np.asarray(material.exponent))
        np.testing.assert_allclose(
            np.asarray(batched[index]), np.asarray(material.eval(wo, wi)), rtol=1e-6
        )
    with pytest.raises(ValueError, match="one kind"):
        stack_materials([Lambertian(0.5), Mirror(0.5)])
    with pytest.raises(ValueError, match="shape"):
        stack_materials([GGX(0.3, 0.5), GGX([0.3, 0.2], 0.5)])
    with pytest.raises(ValueError):
        stack_materials([])
    with pytest.raises(ValueError):
        select_material(stacked, 1.0)


def test_bad_input():
    with pytest.raises(ValueError, match="energy"):
        Phong(0.6, 0.6, 10.0)
    with pytest.raises(ValueError):
        Lambertian([-0.1, 0.2, 0.3])
    with pytest.raises(ValueError):
        Lambertian([0.1, 0.2])
    with pytest.raises(ValueError):
        GGX(0.0, 0.5)
    with pytest.raises(ValueError):
        Phong(0.1, 0.1, -1.0)
    # The test run type-checks jaxmc: an annotation may reject a shape before the library does.
    clear_errors = (ValueError, jaxtyping.TypeCheckError)
    material = Lambertian(0.5)
    with pytest.raises(clear_errors, match="shape|wo"):
        material.eval(jnp.zeros(2), jnp.zeros(3))
    with pytest.raises(clear_errors):
        material.sample(jnp.array([0.0, 0.0, 1.0]), jnp.zeros(3))
    with pytest.raises(clear_errors):
        Phong(0.1, 0.1, 3.0).sample(jnp.array([0.0, 0.0, 1.0]), jnp.zeros(2))


def test_albedo_gradient_matches_finite_differences(key):
    """With common random numbers the sample-weight albedo estimate is a smooth function of the
    GGX roughness (reparameterized visible-normal sampling); its gradient matches central
    finite differences (float64)."""
    with jax.enable_x64(True):
        points = jax.random.uniform(key, (4096, 2))
        wo = direction(40.0)

        def albedo(alpha):
            material = GGXConductor(alpha, GOLD_ETA, GOLD_K)
            weights = jax.vmap(lambda u: material.sample(wo, u).weight)(points)
            return jnp.mean(weights[:, 0])

        alpha, step = jnp.asarray(0.3), 1e-5
        value_and_gradient = _fast_jit(jax.value_and_grad(albedo))
        _, gradient = value_and_gradient(alpha)
        evaluate = _fast_jit(albedo)
        central = (evaluate(alpha + step) - evaluate(alpha - step)) / (2.0 * step)
        assert np.isfinite(float(gradient)) and abs(float(gradient)) > 1e-3
        np.testing.assert_allclose(float(gradient), float(central), rtol=1e-5)
