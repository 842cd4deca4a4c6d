"""Emitters (sampling, pdfs, one-sided radiance) and the four irradiance estimators.

Statistical checks compare a `jaxmc.integrate` estimate with an analytic answer within 5 standard
errors (fixed keys). A zero-variance estimator (cosine sampling of a constant sky) is compared
to rounding accuracy instead.
"""

import importlib.util
import pathlib
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmc
from jaxmc._render._emitters import (
    AreaEmitters,
    DiskLights,
    RectangleLights,
    SphereLights,
    TriangleLights,
    emitted_radiance_along,
    emitter_pdf,
    emitter_radiance,
    incident_radiance_function,
    intersect_emitters,
    sample_emitter,
    selection_distribution,
)
from jaxmc._render._irradiance import (
    METHODS,
    disk_irradiance_on_axis,
    irradiance_contribution,
    irradiance_cosine,
    irradiance_light_area,
    irradiance_light_solid_angle,
    irradiance_uniform_hemisphere,
    polygon_irradiance,
    polygon_solid_angle,
    sphere_light_irradiance,
    sphere_solid_angle,
    uniform_sky_irradiance,
)
from jaxmc.estimators import Contribution, estimate
from jaxmc.testing import SphericalDomain, chi2_test

NUM_SAMPLES = 2**15
OPTIONS = [(s, p, "area") for s in ("power", "uniform") for p in ("cone", "area")] + [
    ("power", "cone", "spherical"),
    ("uniform", "area", "spherical"),
]
EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "irradiance.py"


def _unit(v):
    v = jnp.asarray(v)
    return v / jnp.linalg.norm(v)


def _frame_point(dtype):
    """A shading point off the origin with a tilted normal (no axis-aligned luck)."""
    point = jnp.asarray([0.3, -0.2, 0.1], dtype)
    normal = _unit(jnp.asarray([0.2, -0.3, 0.9], dtype))
    return point, normal


def _rounding(dtype):
    return 64.0 * float(jnp.finfo(dtype).eps)


def _assert_within(estimate, truth, sigmas=5.0):
    mean, error = np.asarray(estimate.mean), np.asarray(estimate.standard_error)
    truth = np.broadcast_to(np.asarray(truth, np.float64), mean.shape)
    tolerance = sigmas * error + _rounding(mean.dtype) * np.abs(truth)
    assert np.all(np.abs(mean - truth) <= tolerance), (mean, truth, error)
    assert estimate.num_invalid == 0


def _integrate(contribution, key, num_samples=NUM_SAMPLES):
    return jaxmc.integrate(contribution, num_samples, key=key)


def _rectangle_vertices(origin, edge1, edge2):
    return jnp.stack([origin, origin + edge1, origin + edge1 + edge2, origin + edge2])


# --- Analytic irradiance -------------------------------------------------------------------


def test_uniform_sky(dtype, key):
    sky = jnp.asarray([0.5, 1.0, 2.0], dtype)
    emitters = AreaEmitters(environment=sky)
    point, normal = _frame_point(dtype)
    truth = uniform_sky_irradiance(sky)
    np.testing.assert_allclose(truth, np.pi * np.asarray(sky), rtol=1e-6)
    uniform = _integrate(
        irradiance_contribution(point, normal, "uniform_hemisphere", emitters=emitters), key
    )
    _assert_within(uniform, truth)
    assert np.all(np.asarray(uniform.standard_error) > 0)
    contribution = irradiance_contribution(point, normal, "cosine", emitters=emitters)
    cosine = jax.jit(lambda points: estimate(contribution, points))(
        jax.random.uniform(key, (1024, 2), dtype)
    )
    # cos / pdf = pi exactly: zero variance, equal to pi L up to rounding.
    np.testing.assert_allclose(cosine.mean, truth, rtol=_rounding(dtype))
    assert cosine.mean.dtype == dtype


def _all_methods(point, normal, emitters, key, dtype):
    """Estimates of E by the four methods from one jitted program (one compilation)."""
    contributions = {
        method: irradiance_contribution(point, normal, method, emitters=emitters)
        for method in METHODS
    }
    points = jax.random.uniform(key, (NUM_SAMPLES, 3), dtype)

    @jax.jit
    def run(points):
        return {
            method: estimate(contribution, points[:, : contribution.dimension])
            for method, contribution in contributions.items()
        }

    return run(points)


def test_sphere_light_facing(dtype, key):
    point, normal = _frame_point(dtype)
    radius, distance = 0.8, 2.5
    radiance = jnp.asarray([1.0, 0.5, 0.25], dtype)
    emitters = AreaEmitters(
        spheres=SphereLights(
            (point + distance * normal)[None], jnp.asarray([radius], dtype), radiance[None]
        )
    )
    truth = sphere_light_irradiance(radiance, radius, distance)
    estimates = _all_methods(point, normal, emitters, key, dtype)
    for estimate_ in estimates.values():
        _assert_within(estimate_, truth)
    # Cone sampling beats area sampling of the sphere, which wastes the far side.
    assert np.all(
        np.asarray(estimates["light_solid_angle"].variance)
        < 0.5 * np.asarray(estimates["light_area"].variance)
    )


def test_disk_on_axis(dtype, key):
    point, normal = _frame_point(dtype)
    radius, height = 1.2, 0.9
    radiance = jnp.asarray([2.0, 1.0, 1.0], dtype)
    emitters = AreaEmitters(
        disks=DiskLights(
            (point + height * normal)[None],
            -normal[None],
            jnp.asarray([radius], dtype),
            radiance[None],
        )
    )
    truth = disk_irradiance_on_axis(radiance, radius, height)
    for estimate_ in _all_methods(point, normal, emitters, key, dtype).values():
        _assert_within(estimate_, truth)


def _tilted_rectangle(dtype):
    origin = jnp.asarray([0.4, -0.6, 1.5], dtype)
    edge1 = jnp.asarray([1.1, 0.2, 0.3], dtype)
    edge2 = jnp.asarray([-0.1, 0.8, 0.4], dtype)
    if jnp.dot(jnp.cross(edge1, edge2), jnp.asarray([0.3, -0.2, 0.1], dtype) - origin) < 0:
        edge1, edge2 = edge2, edge1  # make it face the shading point
    return origin, edge1, edge2


def _tilted_triangle(dtype):
    v0 = jnp.asarray([-0.8, 0.2, 1.2], dtype)
    v1 = jnp.asarray([0.9, -0.4, 1.9], dtype)
    v2 = jnp.asarray([0.1, 1.1, 1.4], dtype)
    if jnp.dot(jnp.cross(v1 - v0, v2 - v0), jnp.asarray([0.3, -0.2, 0.1], dtype) - v0) < 0:
        v1, v2 = v2, v1
    return v0, v1, v2


@pytest.mark.parametrize("shape", ["rectangle", "triangle"])
def test_polygon_lights(dtype, key, shape):
    point, normal = _frame_point(dtype)
    radiance = jnp.asarray([1.0, 2.0, 3.0], dtype)
    if shape == "rectangle":
        origin, edge1, edge2 = _tilted_rectangle(dtype)
        emitters = AreaEmitters(
            rectangles=RectangleLights(origin[None], edge1[None], edge2[None], radiance[None])
        )
        vertices = _rectangle_vertices(origin, edge1, edge2)
    else:
        v0, v1, v2 = _tilted_triangle(dtype)
        emitters = AreaEmitters(
            triangles=TriangleLights(v0[None], v1[None], v2[None], radiance[None])
        )
        vertices = jnp.stack([v0, v1, v2])
    truth = polygon_irradiance(point, normal, vertices, radiance)
    assert np.all(np.asarray(truth) > 0.05)
    for estimate_ in _all_methods(point, normal, emitters, key, dtype).values():
        _assert_within(estimate_, truth)


def test_polygon_formula_against_quadrature():
    """Lambert's formula against Gauss-Legendre quadrature of L cos cos' / d^2 over the area."""
    with jax.enable_x64(True):
        dtype = jnp.float64
        point, normal = _frame_point(dtype)
        nodes, weights = jaxmc.quadrature.gauss_legendre_rule(48, 0.0, 1.0, dtype)
        s, t = jnp.meshgrid(nodes, nodes, indexing="ij")
        w = weights[:, None] * weights[None, :]

        def kernel(positions, light_normal):
            offsets = positions - point[None, None]
            distance_squared = jnp.sum(offsets * offsets, axis=-1)
            cos_receiver = offsets @ normal / jnp.sqrt(distance_squared)
            cos_light = -(offsets @ light_normal) / jnp.sqrt(distance_squared)
            return cos_receiver * cos_light / distance_squared

        origin, edge1, edge2 = _tilted_rectangle(dtype)
        cross = jnp.cross(edge1, edge2)
        positions = (
            origin[None, None] + s[..., None] * edge1[None, None] + t[..., None] * edge2[None, None]
        )
        area = jnp.linalg.norm(cross)
        quadrature = jnp.sum(w * kernel(positions, cross / area)) * area
        lambert = polygon_irradiance(point, normal, _rectangle_vertices(origin, edge1, edge2), 1.0)
        np.testing.assert_allclose(lambert, quadrature, rtol=1e-9)

        # Triangle by the collapsed square x = v0 + s (v1 - v0) + s t (v2 - v1), |J| = 2 A s.
        v0, v1, v2 = _tilted_triangle(dtype)
        cross = jnp.cross(v1 - v0, v2 - v0)
        positions = (
            v0[None, None]
            + s[..., None] * (v1 - v0)[None, None]
            + (s * t)[..., None] * (v2 - v1)[None, None]
        )
        jacobian = jnp.linalg.norm(cross) * s
        quadrature = jnp.sum(w * jacobian * kernel(positions, cross / jnp.linalg.norm(cross)))
        lambert = polygon_irradiance(point, normal, jnp.stack([v0, v1, v2]), 1.0)
        np.testing.assert_allclose(lambert, quadrature, rtol=1e-9)
        # Reversing the winding turns the light's back to the point: one-sided, so 0.
        assert polygon_irradiance(point, normal, jnp.stack([v0, v2, v1]), 1.0) == 0.0


# --- Occlusion -----------------------------------------------------------------------------

_OCCLUDER_Z, _OCCLUDER_LOW, _OCCLUDER_HIGH = 1.0, (-1.0, -0.4), (0.2, 0.5)


def _blocked(origin, target):
    """Whether the segment origin -> target crosses the occluding rectangle z = 1 (a square
    patch [-1, 0.2] x [-0.4, 0.5])."""
    height = target[2] - origin[2]
    fraction = (_OCCLUDER_Z - origin[2]) / jnp.where(height != 0.0, height, 1.0)
    crossing = origin + fraction * (target - origin)
    inside = (
        (crossing[0] >= _OCCLUDER_LOW[0])
        & (crossing[0] <= _OCCLUDER_HIGH[0])
        & (crossing[1] >= _OCCLUDER_LOW[1])
        & (crossing[1] <= _OCCLUDER_HIGH[1])
    )
    return (height != 0.0) & (fraction > 0.0) & (fraction < 1.0) & inside


def test_partly_occluded_rectangle(key):
    dtype = jnp.float32
    radiance = jnp.asarray([1.0, 1.0, 1.0], dtype)
    origin = jnp.asarray([-1.0, 1.0, 2.0], dtype)
    edge1, edge2 = jnp.asarray([2.0, 0.0, 0.0], dtype), jnp.asarray([0.0, -2.0, 0.0], dtype)
    emitters = AreaEmitters(
        rectangles=RectangleLights(origin[None], edge1[None], edge2[None], radiance[None])
    )
    point, normal = jnp.zeros(3, dtype), jnp.asarray([0.0, 0.0, 1.0], dtype)

    def visible(origin, target):
        return ~_blocked(origin, target)

    def incident_radiance(origin, direction):
        far = origin + 10.0 * direction  # past the light: the segment crosses z = 1 first
        return jnp.where(
            _blocked(origin, far), 0.0, emitted_radiance_along(emitters, origin, direction)
        )

    cosine = irradiance_contribution(point, normal, "cosine", incident_radiance=incident_radiance)
    light_area = irradiance_contribution(
        point, normal, "light_area", emitters=emitters, visible=visible
    )
    reference_key, light_key = jax.random.split(key)

    @jax.jit
    def run(reference_points, light_points):
        return estimate(cosine, reference_points), estimate(light_area, light_points)

    reference, light = run(
        jax.random.uniform(reference_key, (2**19, 2)),
        jax.random.uniform(light_key, (NUM_SAMPLES, 3)),
    )
    combined = np.sqrt(
        np.asarray(reference.standard_error) ** 2 + np.asarray(light.standard_error) ** 2
    )
    assert np.all(np.abs(np.asarray(reference.mean) - np.asarray(light.mean)) <= 5.0 * combined)
    unoccluded = polygon_irradiance(
        point, normal, _rectangle_vertices(origin, edge1, edge2), radiance
    )
    # The occluder removes a good part of the light, so the check can see visibility errors.
    assert np.all(np.asarray(light.mean) < 0.8 * np.asarray(unoccluded))
    assert np.all(np.asarray(light.mean) > 0.2 * np.asarray(unoccluded))


# --- Emitter sampling and pdfs -------------------------------------------------------------


def _mixed_emitters(dtype):
    """Two rectangles (one facing away from the reference at the origin), a triangle, a disk on
    the z axis and two spheres, no two overlapping as seen from the origin."""
    f = lambda value: jnp.asarray(value, dtype)  # noqa: E731
    rectangles = RectangleLights(
        f([[2.0, -0.5, -0.5], [-0.5, -0.5, -2.0]]),
        f([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
        f([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]),
        f([[1.0, 1.0, 1.0], [4.0, 4.0, 4.0]]),
    )
    triangles = TriangleLights(
        f([[-2.0, 0.0, 0.0]]), f([[-2.0, 1.0, 0.0]]), f([[-2.0, 0.0, 1.0]]), f([[2.0, 1.0, 0.5]])
    )
    disks = DiskLights(f([[0.0, 0.0, 3.0]]), f([[0.0, 0.0, -1.0]]), f([0.7]), f([[0.5, 0.5, 0.5]]))
    spheres = SphereLights(
        f([[0.0, 3.0, 0.0], [0.0, -4.0, 1.0]]), f([0.5, 1.5]), f([[1.0, 2.0, 3.0], [0.2, 0.2, 0.2]])
    )
    return AreaEmitters(rectangles, triangles, disks, spheres)


def _mixed_solid_angles(emitters, reference, sphere_sampling):
    r, t = emitters.rectangles, emitters.triangles
    angles = [
        polygon_solid_angle(reference, _rectangle_vertices(r.origin[i], r.edge1[i], r.edge2[i]))
        for i in range(r.count)
    ]
    angles.append(polygon_solid_angle(reference, jnp.stack([t.v0[0], t.v1[0], t.v2[0]])))
    h, radius = emitters.disks.center[0, 2], emitters.disks.radius[0]
    angles.append(2.0 * jnp.pi * (1.0 - h / jnp.sqrt(h * h + radius * radius)))
    spheres = emitters.spheres
    for i in range(spheres.count):
        distance = jnp.linalg.norm(spheres.center[i] - reference)
        # Area sampling covers the sphere's far side too: each direction is reached twice.
        factor = 1.0 if sphere_sampling == "cone" else 2.0
        angles.append(factor * sphere_solid_angle(spheres.radius[i], distance))
    return jnp.stack(angles)


def test_sample_pdf_matches_emitter_pdf(key):
    emitters = _mixed_emitters(jnp.float32)
    reference = jnp.zeros(3, jnp.float32)

    def both(u, selection, sphere_sampling, rectangle_sampling):
        options = dict(
            selection=selection,
            sphere_sampling=sphere_sampling,
            rectangle_sampling=rectangle_sampling,
        )
        sample = sample_emitter(emitters, reference, u, **options)
        pdf = emitter_pdf(emitters, reference, sample.emitter, sample.point, **options)
        hit = intersect_emitters(emitters, reference, sample.direction)
        return sample, pdf, hit

    @jax.jit
    def run(u):
        return {options: jax.vmap(lambda u, o=options: both(u, *o))(u) for options in OPTIONS}

    u = jax.random.uniform(key, (8192, 3))
    for (selection, _, _), (samples, pdfs, hits) in run(u).items():
        np.testing.assert_allclose(pdfs, samples.pdf, rtol=2e-4)
        # Every emitter is chosen with its selection probability (5 sigma, binomial counts).
        probabilities = np.asarray(selection_distribution(emitters, selection).probabilities)
        counts = np.bincount(np.asarray(samples.emitter), minlength=emitters.num_emitters)
        expected = probabilities * u.shape[0]
        spread = np.sqrt(expected * (1.0 - probabilities))
        assert np.all(np.abs(counts - expected) <= 5.0 * spread + 1)
        # The sampled points lie on their emitters: a ray toward a point hits that emitter there.
        front = np.asarray(jnp.any(samples.radiance > 0, axis=-1))
        np.testing.assert_array_equal(
            np.asarray(hits.emitter)[front], np.asarray(samples.emitter)[front]
        )
        np.testing.assert_allclose(
            np.asarray(hits.distance)[front], np.asarray(samples.distance)[front], rtol=1e-4
        )
        np.testing.assert_allclose(jnp.linalg.norm(samples.direction, axis=-1), 1.0, rtol=1e-5)


def test_light_sampling_integrates_solid_angle(dtype, key):
    """E[1 / pdf] over light samples is the total solid angle the lights subtend (for every
    selection rule, sphere and rectangle sampling)."""
    emitters = _mixed_emitters(dtype)
    reference = jnp.zeros(3, dtype)

    def inverse_pdf(u, selection, sphere_sampling, rectangle_sampling):
        pdf = sample_emitter(
            emitters, reference, u, selection=selection, sphere_sampling=sphere_sampling,
            rectangle_sampling=rectangle_sampling,
        ).pdf  # fmt: skip
        return jnp.where(pdf > 0, 1.0 / jnp.where(pdf > 0, pdf, 1.0), 0.0)

    @jax.jit
    def run(points):
        return {
            options: estimate(Contribution(lambda u, o=options: inverse_pdf(u, *o), 3), points)
            for options in OPTIONS
        }

    estimates = run(jax.random.uniform(key, (NUM_SAMPLES, 3), dtype))
    for (selection, sphere_sampling, _), estimate_ in estimates.items():
        truth = jnp.sum(_mixed_solid_angles(emitters, reference, sphere_sampling))
        _assert_within(estimate_, truth)


def test_sphere_cone_sampling_chi2(key):
    """Directions of cone-sampled sphere points against the pdf emitter_pdf gives the first
    hit of a ray in that direction (0 where the ray misses the sphere)."""
    center, radius = jnp.asarray([1.0, 2.0, -2.0]), 1.3
    reference = jnp.asarray([0.2, -0.1, 0.3])
    emitters = AreaEmitters(
        spheres=SphereLights(center[None], jnp.asarray([radius]), jnp.ones((1, 3)))
    )
    axis = _unit(center - reference)
    frame = jaxmc.warp.coordinate_system(axis)
    u = jax.random.uniform(key, (2**16, 3))
    samples = jax.jit(jax.vmap(lambda u: sample_emitter(emitters, reference, u)))(u)
    local = jax.vmap(lambda d: jaxmc.warp.to_local(frame, d))(samples.direction)

    def pdf(local_direction):
        direction = jaxmc.warp.to_world(frame, local_direction)
        hit = intersect_emitters(emitters, reference, direction)
        point = reference + jnp.where(hit.valid, hit.distance, 0.0) * direction
        density = emitter_pdf(emitters, reference, jnp.asarray(0), point)
        return jnp.where(hit.valid, density, 0.0)

    distance = float(jnp.linalg.norm(center - reference))
    extent = float(sphere_solid_angle(radius, distance)) / (2.0 * np.pi)
    result = chi2_test(local, pdf, SphericalDomain(concentration=extent), bins=(32, 32))
    result.check()


def test_spherical_rectangle_sampling_near_a_light(dtype, key):
    """A ceiling point 0.1 above a lamp facing it (Mitsuba's Cornell light turned up): sampling
    the lamp's spherical rectangle agrees with Lambert's formula within 5 sigma and leaves under
    a tenth of area sampling's variance (measured: relative variance 0.07 against 1.7)."""
    origin = jnp.asarray([-0.24, 0.89, -0.2], dtype)
    edge1, edge2 = jnp.asarray([0.0, 0.0, 0.4], dtype), jnp.asarray([0.47, 0.0, 0.0], dtype)
    radiance = jnp.asarray([17.0, 12.0, 4.0], dtype)
    emitters = AreaEmitters(
        rectangles=RectangleLights(origin[None], edge1[None], edge2[None], radiance[None])
    )
    point, normal = jnp.asarray([0.05, 0.99, 0.03], dtype), jnp.asarray([0.0, -1.0, 0.0], dtype)
    truth = polygon_irradiance(point, normal, _rectangle_vertices(origin, edge1, edge2), radiance)
    estimates = _all_methods(point, normal, emitters, key, dtype)
    spherical, area = estimates["light_solid_angle"], estimates["light_area"]
    _assert_within(spherical, truth)
    _assert_within(area, truth)
    assert np.all(np.asarray(spherical.standard_error) < np.asarray(area.standard_error) / 3.0)


def test_rectangle_sampling_falls_back_to_area(key):
    """Where the spherical rectangle cannot be used (non-orthogonal edges, or a solid angle
    below `min_solid_angle`), `rectangle_sampling="spherical"` is area sampling, bit for bit."""
    f = lambda value: jnp.asarray(value, jnp.float32)  # noqa: E731
    cases = {
        "parallelogram": (f([0.0, 0.0, 1.0]), f([1.0, 0.0, 0.0]), f([0.6, 0.8, 0.0])),
        "far": (f([0.0, 0.0, 5.0]), f([0.3, 0.0, 0.0]), f([0.0, 0.3, 0.0])),
    }
    u = jax.random.uniform(key, (256, 3))
    reference = f([0.2, 0.1, 0.0])
    for name, (origin, edge1, edge2) in cases.items():
        emitters = AreaEmitters(
            rectangles=RectangleLights(origin[None], edge1[None], edge2[None], jnp.ones((1, 3)))
        )
        omega = jaxmc.warp.rectangle_solid_angle(reference, origin, edge1, edge2)
        assert name == "parallelogram" or omega < jaxmc.warp.min_solid_angle(jnp.float32)

        def both(u, emitters=emitters):
            return [
                sample_emitter(emitters, reference, u, rectangle_sampling=mode)
                for mode in ("area", "spherical")
            ]

        area, spherical = jax.vmap(both)(u)
        np.testing.assert_array_equal(np.asarray(spherical.point), np.asarray(area.point))
        np.testing.assert_array_equal(np.asarray(spherical.pdf), np.asarray(area.pdf))
    with pytest.raises(ValueError, match="rectangle_sampling"):
        sample_emitter(emitters, reference, u[0], rectangle_sampling="cone")


# --- One-sidedness and degenerate geometry -------------------------------------------------


def test_back_facing_lights_give_zero(key):
    dtype = jnp.float32
    point, normal = jnp.zeros(3, dtype), jnp.asarray([0.0, 0.0, 1.0], dtype)
    origin = jnp.asarray([-1.0, -1.0, 2.0], dtype)
    edge1, edge2 = jnp.asarray([2.0, 0.0, 0.0], dtype), jnp.asarray([0.0, 2.0, 0.0], dtype)
    ones = jnp.ones((1, 3), dtype)
    # cross(edge1, edge2) = +z: the light emits upward, away from the point below it.
    emitters = AreaEmitters(
        rectangles=RectangleLights(origin[None], edge1[None], edge2[None], ones),
        triangles=TriangleLights(
            origin[None], (origin + edge1)[None], (origin + edge2)[None], ones
        ),
        disks=DiskLights(
            jnp.asarray([[0.0, 0.0, 1.0]], dtype), normal[None], jnp.ones(1, dtype), ones
        ),
    )
    incident = incident_radiance_function(emitters)

    @jax.jit
    @jax.vmap
    def run(u):
        always = lambda a, b: jnp.asarray(True)  # noqa: E731
        return (
            irradiance_light_area(point, normal, emitters, always, u),
            irradiance_light_solid_angle(point, normal, emitters, always, u),
            irradiance_uniform_hemisphere(point, normal, incident, u[:2]),
            irradiance_cosine(point, normal, incident, u[:2]),
            sample_emitter(emitters, point, u),
        )

    *values, samples = run(jax.random.uniform(key, (512, 3)))
    for value in values:
        assert np.all(np.asarray(value) == 0.0)
    assert np.all(np.asarray(samples.radiance) == 0.0)
    assert np.all(np.asarray(samples.pdf) > 0.0)
    vertices = _rectangle_vertices(origin, edge1, edge2)
    assert polygon_irradiance(point, normal, vertices, 1.0) == 0.0
    light_point = jnp.asarray([0.0, 0.0, 2.0], dtype)
    up = jnp.asarray([0.0, 0.0, 1.0], dtype)
    assert np.all(np.asarray(emitter_radiance(emitters, jnp.asarray(0), light_point, -up)) == 0)
    assert np.all(np.asarray(emitter_radiance(emitters, jnp.asarray(0), light_point, up)) == 1)
    # From above, the same lights are seen: the estimator is positive there.
    above = jnp.asarray([0.1, 0.2, 4.0], dtype)
    value = irradiance_light_area(
        above, -up, emitters, lambda a, b: True, jnp.asarray([0.1, 0.5, 0.5])
    )
    assert np.all(np.asarray(value) > 0.0)


def test_no_nan_on_light_plane_or_inside_sphere(dtype, key):
    ones = jnp.ones((1, 3), dtype)
    origin = jnp.asarray([[-1.0, -1.0, 0.0]], dtype)
    edge1, edge2 = jnp.asarray([[2.0, 0.0, 0.0]], dtype), jnp.asarray([[0.0, 2.0, 0.0]], dtype)
    emitters = AreaEmitters(
        rectangles=RectangleLights(origin, edge1, edge2, ones),
        disks=DiskLights(
            jnp.asarray([[3.0, 0.0, 0.0]], dtype),
            jnp.asarray([[0.0, 0.0, 1.0]], dtype),
            jnp.ones(1, dtype),
            ones,
        ),
        spheres=SphereLights(
            jnp.asarray([[0.0, 0.0, 0.0]], dtype), jnp.asarray([5.0], dtype), ones
        ),
    )
    normal = jnp.asarray([0.0, 0.0, 1.0], dtype)
    incident = incident_radiance_function(emitters)
    always = lambda a, b: jnp.asarray(True)  # noqa: E731

    @jax.jit
    def run(point, u):
        def one(u):
            return (
                irradiance_light_area(point, normal, emitters, always, u),
                irradiance_light_solid_angle(point, normal, emitters, always, u),
                irradiance_cosine(point, normal, incident, u[:2]),
                sample_emitter(emitters, point, u),
            )

        gradient = jax.grad(
            lambda p: jnp.sum(irradiance_light_area(p, normal, emitters, always, u[0]))
        )(point)
        return jax.vmap(one)(u), gradient

    u = jax.random.uniform(key, (512, 3), dtype)
    # On the plane of both planar lights (on the rectangle, at the disk's centre), inside the
    # sphere light at its centre, and on the sphere itself.
    for point in ([0.2, 0.3, 0.0], [3.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 5.0]):
        (area, solid_angle, cosine, samples), gradient = run(jnp.asarray(point, dtype), u)
        # Inside the outward-emitting sphere nothing arrives; in-plane lights add nothing.
        for value in (area, solid_angle, cosine):
            assert np.all(np.asarray(value) == 0.0)
        for leaf in (*jax.tree.leaves(samples), gradient):
            assert np.all(np.isfinite(np.asarray(leaf)))


def test_emitters_compile_only_present_kinds():
    """Absent groups are static: a rectangle-only set traces no sphere (cone) sampling."""
    rectangles = RectangleLights(
        jnp.zeros((1, 3)), jnp.eye(3)[:1], jnp.eye(3)[1:2], jnp.ones((1, 3))
    )
    spheres = SphereLights(jnp.zeros((1, 3)), jnp.ones(1), jnp.ones((1, 3)))

    def program(emitters):
        function = lambda u: sample_emitter(emitters, jnp.ones(3), u).pdf  # noqa: E731
        return str(jax.make_jaxpr(function)(jnp.zeros(3)))

    trigonometry = re.compile(r"\b(cos|sin)\b")  # the azimuth of sphere sampling
    assert AreaEmitters(rectangles=rectangles).num_emitters == 1
    assert not trigonometry.search(program(AreaEmitters(rectangles=rectangles)))
    assert trigonometry.search(program(AreaEmitters(rectangles=rectangles, spheres=spheres)))


def test_bad_input():
    ones = jnp.ones((1, 3))
    with pytest.raises(ValueError, match="shape"):
        RectangleLights(jnp.zeros(3), ones, ones, ones)
    with pytest.raises(ValueError, match="same number"):
        SphereLights(jnp.zeros((2, 3)), jnp.ones(1), ones)
    with pytest.raises(ValueError, match="environment"):
        AreaEmitters(environment=jnp.ones(2))
    emitters = AreaEmitters(spheres=SphereLights(jnp.zeros((1, 3)), jnp.ones(1), ones))
    with pytest.raises(ValueError, match="selection"):
        sample_emitter(emitters, jnp.ones(3), jnp.zeros(3), selection="closest")
    with pytest.raises(ValueError, match=r"\(3,\)"):
        sample_emitter(emitters, jnp.ones(3), jnp.zeros(2))
    with pytest.raises(ValueError, match="no area light"):
        irradiance_light_area(
            jnp.ones(3), ones[0], AreaEmitters(environment=ones[0]), lambda a, b: True, jnp.zeros(3)
        )
    with pytest.raises(ValueError, match="method"):
        irradiance_contribution(jnp.ones(3), ones[0], "bidirectional", emitters=emitters)
    with pytest.raises(ValueError, match="needs"):
        irradiance_contribution(jnp.ones(3), ones[0], "cosine")
    with pytest.raises(ValueError, match="power"):
        dark = SphereLights(jnp.zeros((1, 3)), jnp.ones(1), jnp.zeros((1, 3)))
        sample_emitter(AreaEmitters(spheres=dark), jnp.ones(3) * 3.0, jnp.zeros(3))


def test_example_smoke(tmp_path):
    spec = importlib.util.spec_from_file_location("irradiance_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    rows = module.main(["--fast", "--out", str(tmp_path)])
    assert (tmp_path / "irradiance_efficiency.png").exists()
    assert {row["estimator"] for row in rows} == set(METHODS)
    assert all(np.isfinite(row["variance"]) and row["seconds_per_sample"] > 0 for row in rows)
