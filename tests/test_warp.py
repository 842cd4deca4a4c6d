"""Tests of jaxmc.warp: chi-square fits, round trips, domains, extremes, gradients, transforms."""

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest

from jaxmc import testing, warp
from jaxmc._warp._common import check_shape

NUM_SAMPLES = 1 << 16
INCIDENT = (0.6, 0.0, 0.8)
GRAZING_INCIDENT = (float(np.sqrt(1.0 - 0.05**2)), 0.0, 0.05)
TRIANGLE = ((0.1, 0.2), (1.9, 0.5), (0.7, 1.6))
PARALLELOGRAM = ((0.2, 0.1), (1.5, 0.3), (-0.4, 1.2))
SQUARE = ((0.0, 0.0), (1.0, 1.0))
# (reference, corner, edge1, edge2): a lamp 0.1 below a ceiling point (3.9 sr), and a tilted
# rectangle seen obliquely (0.26 sr).
SPHERICAL_RECTANGLES = {
    "near": ((0.1, 0.9, 0.0), (-0.25, 0.99, -0.2), (0.5, 0.0, 0.0), (0.0, 0.0, 0.4)),
    "tilted": ((0.0, 0.0, 0.0), (0.3, 0.2, 1.0), (0.3, 0.4, 0.0), (-0.8, 0.6, 0.0)),
}


def jit_vmap(function, in_axes=0):
    # Compiled once: eager op-by-op dispatch is ~10x slower than jit for these small programs.
    return jax.jit(jax.vmap(function, in_axes))


def _arrays(values, dtype):
    return tuple(jnp.asarray(value, dtype) for value in values)


def _unit(x):
    return np.abs(np.linalg.norm(x, axis=-1) - 1.0) < 1e-5


def _upper_unit(x):
    return _unit(x) & (x[..., 2] >= 0.0)


def _disk(x):
    return np.sum(x * x, axis=-1) <= 1.0 + 1e-6


def _in_box(low, high, slack=1e-6):
    # The slack absorbs float32 rounding of the vertices themselves (0.1 is 0.100000001).
    return lambda x: np.all(
        (x >= np.asarray(low) - slack) & (x <= np.asarray(high) + slack), axis=-1
    )


def _spherical_rectangle_case(name, rectangle) -> "Case":
    """The spherical-rectangle warp seen as a direction from the reference (its density is per
    unit solid angle there), so that the sphere's chi-square bins test it."""

    def parts(dtype):
        reference, corner, edge1, edge2 = _arrays(rectangle, dtype)
        return reference, corner, edge1, edge2

    def sample(u):
        reference, *light = parts(u.dtype)
        offset = warp.square_to_spherical_rectangle(u, reference, *light) - reference
        return offset / jnp.linalg.norm(offset)

    def point(v):
        # Where the ray from the reference along v meets the rectangle's plane.
        reference, corner, edge1, edge2 = parts(v.dtype)
        normal = jnp.cross(edge1, edge2)
        t = jnp.dot(corner - reference, normal) / jnp.dot(v, normal)
        return reference, reference + jnp.where(t > 0.0, t, jnp.inf) * v

    def pdf(v):
        reference, x = point(v)
        return warp.square_to_spherical_rectangle_pdf(x, reference, *parts(v.dtype)[1:])

    def inverse(v):
        reference, x = point(v)
        return warp.spherical_rectangle_to_square(x, reference, *parts(v.dtype)[1:])

    return Case(f"spherical_rectangle_{name}", sample, pdf, inverse, "sphere", _unit)


def _triangle(b):
    return (b[..., 0] >= 0.0) & (b[..., 1] >= 0.0) & (b[..., 0] + b[..., 1] <= 1.0)


@dataclasses.dataclass(frozen=True)
class Case:
    """One warp with fixed parameters: `sample(u)`, `pdf(x)`, `inverse(x)` (or None)."""

    name: str
    sample: Callable
    pdf: Callable
    inverse: Callable | None
    domain: object
    in_domain: Callable
    dimension: int = 2


def _cases() -> list[Case]:
    def with_vertices(function, vertices):
        return lambda x: function(x, *_arrays(vertices, x.dtype))

    cases = [
        Case(
            "box",
            lambda u: warp.square_to_box(u, *_arrays(((-1.0, 2.0), (3.0, 2.5)), u.dtype)),
            lambda x: warp.square_to_box_pdf(x, *_arrays(((-1.0, 2.0), (3.0, 2.5)), x.dtype)),
            lambda x: warp.box_to_square(x, *_arrays(((-1.0, 2.0), (3.0, 2.5)), x.dtype)),
            ((-1.0, 2.0), (3.0, 2.5)),
            _in_box((-1.0, 2.0), (3.0, 2.5)),
        ),
        Case(
            "disk",
            warp.square_to_uniform_disk,
            warp.square_to_uniform_disk_pdf,
            warp.uniform_disk_to_square,
            ((-1.0, -1.0), (1.0, 1.0)),
            _disk,
        ),
        Case(
            "disk_concentric",
            warp.square_to_uniform_disk_concentric,
            warp.square_to_uniform_disk_concentric_pdf,
            warp.uniform_disk_concentric_to_square,
            ((-1.0, -1.0), (1.0, 1.0)),
            _disk,
        ),
        Case(
            "uniform_triangle",
            warp.square_to_uniform_triangle,
            warp.square_to_uniform_triangle_pdf,
            warp.uniform_triangle_to_square,
            SQUARE,
            _triangle,
        ),
        Case(
            "triangle",
            with_vertices(warp.square_to_triangle, TRIANGLE),
            with_vertices(warp.square_to_triangle_pdf, TRIANGLE),
            with_vertices(warp.triangle_to_square, TRIANGLE),
            ((0.0, 0.0), (2.0, 2.0)),
            _in_box((0.1, 0.2), (1.9, 1.6)),
        ),
        Case(
            "parallelogram",
            with_vertices(warp.square_to_parallelogram, PARALLELOGRAM),
            with_vertices(warp.square_to_parallelogram_pdf, PARALLELOGRAM),
            with_vertices(warp.parallelogram_to_square, PARALLELOGRAM),
            ((-0.2, 0.1), (1.7, 1.6)),
            _in_box((-0.2, 0.1), (1.7, 1.6)),
        ),
        Case(
            "std_normal",
            warp.square_to_std_normal,
            warp.square_to_std_normal_pdf,
            warp.std_normal_to_square,
            ((-6.0, -6.0), (6.0, 6.0)),
            lambda x: np.all(np.abs(x) < 9.0, axis=-1),
        ),
        Case(
            "interval_std_normal",
            lambda u: warp.interval_to_std_normal(u[0]),
            warp.interval_to_std_normal_pdf,
            lambda x: warp.std_normal_to_interval(x)[None],
            ((-6.0,), (6.0,)),
            lambda x: np.abs(x) < 9.0,
            dimension=1,
        ),
        Case(
            "exponential",
            lambda u: warp.interval_to_exponential(u[0], 2.5),
            lambda x: warp.interval_to_exponential_pdf(x, 2.5),
            lambda x: warp.exponential_to_interval(x, 2.5)[None],
            ((0.0,), (8.0,)),
            lambda x: (x >= 0.0) & (x < 20.0),
            dimension=1,
        ),
        Case(
            "sphere",
            warp.square_to_uniform_sphere,
            warp.square_to_uniform_sphere_pdf,
            warp.uniform_sphere_to_square,
            "sphere",
            _unit,
        ),
        Case(
            "hemisphere",
            warp.square_to_uniform_hemisphere,
            warp.square_to_uniform_hemisphere_pdf,
            warp.uniform_hemisphere_to_square,
            "hemisphere",
            _upper_unit,
        ),
        Case(
            "cosine_hemisphere",
            warp.square_to_cosine_hemisphere,
            warp.square_to_cosine_hemisphere_pdf,
            warp.cosine_hemisphere_to_square,
            "hemisphere",
            _upper_unit,
        ),
        Case(
            "cone_0.5",
            lambda u: warp.square_to_uniform_cone(u, 0.5),
            lambda v: warp.square_to_uniform_cone_pdf(v, 0.5),
            lambda v: warp.uniform_cone_to_square(v, 0.5),
            "hemisphere",
            lambda v: _unit(v) & (v[..., 2] >= 0.5 - 1e-6),
        ),
        Case(
            "cone_wide",
            lambda u: warp.square_to_uniform_cone(u, one_minus_cos_cutoff=1.7),
            lambda v: warp.square_to_uniform_cone_pdf(v, one_minus_cos_cutoff=1.7),
            lambda v: warp.uniform_cone_to_square(v, one_minus_cos_cutoff=1.7),
            "sphere",
            lambda v: _unit(v) & (v[..., 2] >= -0.7 - 1e-6),
        ),
    ]
    cases += [_spherical_rectangle_case(*item) for item in SPHERICAL_RECTANGLES.items()]
    for exponent in (1.0, 10.0, 1e3):
        cases.append(
            Case(
                f"power_cosine_{exponent:g}",
                lambda u, n=exponent: warp.square_to_power_cosine_hemisphere(u, n),
                lambda v, n=exponent: warp.square_to_power_cosine_hemisphere_pdf(v, n),
                lambda v, n=exponent: warp.power_cosine_hemisphere_to_square(v, n),
                testing.SphericalDomain(upper_only=True, concentration=1.0 / (exponent + 1.0)),
                _upper_unit,
            )
        )
    for alpha in (0.05, 0.5, 1.0, (0.1, 0.4)):
        concentration = float(np.prod(alpha) if isinstance(alpha, tuple) else alpha**2)
        domain = testing.SphericalDomain(upper_only=True, concentration=concentration)
        cases.append(
            Case(
                f"ggx_{alpha}",
                lambda u, a=alpha: warp.square_to_ggx(u, jnp.asarray(a, u.dtype)),
                lambda m, a=alpha: warp.square_to_ggx_pdf(m, jnp.asarray(a, m.dtype)),
                lambda m, a=alpha: warp.ggx_to_square(m, jnp.asarray(a, m.dtype)),
                domain,
                _upper_unit,
            )
        )
        for incident in (INCIDENT, GRAZING_INCIDENT) if alpha == 0.5 else (INCIDENT,):
            cases.append(
                Case(
                    f"ggx_visible_{alpha}_{incident[2]}",
                    lambda u, a=alpha, i=incident: warp.square_to_ggx_visible(
                        u, jnp.asarray(i, u.dtype), jnp.asarray(a, u.dtype)
                    ),
                    lambda m, a=alpha, i=incident: warp.square_to_ggx_visible_pdf(
                        m, jnp.asarray(i, m.dtype), jnp.asarray(a, m.dtype)
                    ),
                    lambda m, a=alpha, i=incident: warp.ggx_visible_to_square(
                        m, jnp.asarray(i, m.dtype), jnp.asarray(a, m.dtype)
                    ),
                    domain,
                    _upper_unit,
                )
            )
    return cases


CASES = _cases()
CASE_IDS = [case.name for case in CASES]
# Family-wise level 0.01 over the chi-square cases (plus the tiny-cone angle test).
SIGNIFICANCE = testing.sidak_significance(0.01, len(CASES) + 1)


def _samples(case: Case, key, dtype=jnp.float32, num_samples=NUM_SAMPLES):
    u = jax.random.uniform(key, (num_samples, case.dimension), dtype)
    return u, jax.jit(jit_vmap(case.sample))(u)


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_chi_square(case, key):
    _, samples = _samples(case, jax.random.fold_in(key, CASE_IDS.index(case.name)))
    result = testing.chi2_test(samples, case.pdf, case.domain, significance=SIGNIFICANCE)
    assert result.passed, result.message
    assert abs(result.pdf_integral - 1.0) < 1e-3


def _boundary_uniforms(dimension):
    edge = np.array([0.0, 1e-7, 0.5, 1.0 - 1e-7, 1.0])
    grid = np.stack(np.meshgrid(*[edge] * dimension, indexing="ij"), -1)
    return grid.reshape(-1, dimension)


NUM_INTERIOR = 256
_PROPERTY_RESULTS = {}


def _property_results(dtype):
    """Samples, pdfs, inverses (and, in float32, gradients) of every case at interior and
    boundary uniforms. All cases are compiled as one program per dtype: XLA compiles one large
    program faster than thirty small ones."""
    name = jnp.dtype(dtype).name
    if name in _PROPERTY_RESULTS:
        return _PROPERTY_RESULTS[name]
    with_gradients = dtype == jnp.float32  # gradients once; compiling them twice is slow
    key = jax.random.key(20261215)
    # Interior uniforms keep away from the azimuth seam (u[1] = 0 ~ 1) and the closed edges;
    # the boundary grid includes u = 0 and u = 1 exactly.
    uniforms = [
        jnp.concatenate(
            [
                jax.random.uniform(
                    jax.random.fold_in(key, index),
                    (NUM_INTERIOR, case.dimension),
                    dtype,
                    minval=0.01,
                    maxval=0.99,
                ),
                jnp.asarray(_boundary_uniforms(case.dimension), dtype),
            ]
        )
        for index, case in enumerate(CASES)
    ]

    def check(case, u):
        def one(u):
            x = case.sample(u)
            return x, case.pdf(x), case.inverse(x)

        values = jax.vmap(one)(u)
        if not with_gradients:
            return values, None, None
        jacobian = jax.vmap(jax.jacfwd(case.sample))(u[:NUM_INTERIOR])
        pdf_gradient = jax.vmap(jax.grad(case.pdf))(values[0][:NUM_INTERIOR])
        return values, jacobian, pdf_gradient

    results = jax.jit(lambda all_u: [check(case, u) for case, u in zip(CASES, all_u)])(uniforms)
    _PROPERTY_RESULTS[name] = dict(zip(CASE_IDS, zip(uniforms, results)))
    return _PROPERTY_RESULTS[name]


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_round_trip_domain_boundary_gradient(case, dtype):
    u, ((x_all, density_all, back_all), jacobian, pdf_gradient) = _property_results(dtype)[
        case.name
    ]
    count = NUM_INTERIOR
    interior = u[:count]
    x, density, back = x_all[:count], density_all[:count], back_all[:count]
    x_edge, density_edge, back_edge = x_all[count:], density_all[count:], back_all[count:]
    assert x.dtype == dtype and density.dtype == dtype
    assert np.all(case.in_domain(np.asarray(x, np.float64)))
    assert np.all(np.isfinite(density)) and np.all(density > 0.0)
    # float32 warps round to ~1e-7; the inverse's conditioning costs at most ~100x more.
    tolerance = 2e-4 if dtype == jnp.float32 else 1e-9
    np.testing.assert_allclose(back, interior, atol=tolerance)
    assert np.all(np.isfinite(x_edge))
    assert np.all(case.in_domain(np.asarray(x_edge, np.float64)))
    assert np.all(np.isfinite(density_edge))
    assert np.all(np.isfinite(back_edge)) and np.all((back_edge >= 0.0) & (back_edge <= 1.0))
    if jacobian is not None:
        assert np.all(np.isfinite(jacobian)) and np.all(np.isfinite(pdf_gradient))


@pytest.mark.parametrize("case", CASES[::6], ids=CASE_IDS[::6])
def test_eager_jit_vmap_agree(case, key):
    u = jax.random.uniform(key, (3, case.dimension))
    batched = jax.jit(jit_vmap(case.sample))(u)
    eager = case.sample(u[1])
    jitted = jax.jit(case.sample)(u[1])
    np.testing.assert_allclose(eager, batched[1], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(jitted, batched[1], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(case.pdf(eager), jit_vmap(case.pdf)(batched)[1], rtol=1e-5)


# --- Parameters: gradients, extremes ------------------------------------------------------------


def test_parameter_gradients_finite_and_match_differences():
    with jax.enable_x64(True):
        u = jnp.asarray([0.3, 0.6], jnp.float64)
        direction = jnp.asarray([0.3, -0.2, np.sqrt(1 - 0.13)], jnp.float64)
        functions = {
            "power_cosine_pdf": lambda n: warp.square_to_power_cosine_hemisphere_pdf(
                warp.square_to_power_cosine_hemisphere(u, n), n
            ),
            "ggx_pdf": lambda a: warp.square_to_ggx_pdf(direction, a),
            "ggx_sample": lambda a: warp.square_to_ggx(u, a)[0],
            "ggx_visible_pdf": lambda a: warp.square_to_ggx_visible_pdf(
                direction, jnp.asarray(INCIDENT, jnp.float64), a
            ),
            "cone_sample": lambda c: warp.square_to_uniform_cone(u, c)[0],
            "triangle_pdf": lambda s: warp.square_to_triangle_pdf(
                jnp.array([0.5, 0.5]), jnp.zeros(2), jnp.array([s, 0.0]), jnp.array([0.0, 2.0])
            ),
        }
        points = {
            "power_cosine_pdf": 20.0,
            "ggx_pdf": 0.3,
            "ggx_sample": 0.3,
            "ggx_visible_pdf": 0.3,
            "cone_sample": 0.7,
            "triangle_pdf": 1.5,
        }
        for name, function in functions.items():
            point = jnp.asarray(points[name], jnp.float64)
            function = jax.jit(function)
            gradient = jax.jit(jax.grad(function))(point)
            step = 1e-6 * float(point)
            difference = (function(point + step) - function(point - step)) / (2 * step)
            assert np.isfinite(gradient), name
            np.testing.assert_allclose(gradient, difference, rtol=1e-5, err_msg=name)


def test_parameter_gradients_finite_at_extremes():
    u = jnp.array([0.37, 0.61])
    incident = jnp.asarray(INCIDENT)

    def pdf_of_sample(sample, pdf):
        return lambda parameter: pdf(sample(parameter), parameter)

    functions = {
        1e5: [
            lambda n: warp.square_to_power_cosine_hemisphere(u, n).sum(),
            pdf_of_sample(
                lambda n: warp.square_to_power_cosine_hemisphere(u, n),
                warp.square_to_power_cosine_hemisphere_pdf,
            ),
        ],
        1e-4: [
            lambda a: warp.square_to_ggx(u, a).sum(),
            pdf_of_sample(lambda a: warp.square_to_ggx(u, a), warp.square_to_ggx_pdf),
            lambda a: warp.square_to_ggx_visible(u, incident, a).sum(),
            lambda a: warp.square_to_ggx_visible_pdf(
                warp.square_to_ggx_visible(u, incident, a), incident, a
            ),
        ],
        5e-11: [
            lambda t: warp.square_to_uniform_cone(u, one_minus_cos_cutoff=t).sum(),
            lambda t: warp.square_to_uniform_cone_pdf(
                warp.square_to_uniform_cone(u, one_minus_cos_cutoff=t), one_minus_cos_cutoff=t
            ),
        ],
    }
    for point, group in functions.items():
        for function in group:
            value, gradient = jax.jit(jax.value_and_grad(function))(jnp.asarray(point))
            assert np.isfinite(value) and np.isfinite(gradient), point


def test_power_cosine_extreme_exponent(dtype):
    exponent = jnp.asarray(1e5, dtype)
    u = jnp.stack([jnp.linspace(0.0, 1.0, 101, dtype=dtype), jnp.full(101, 0.3, dtype)], -1)
    v = jit_vmap(warp.square_to_power_cosine_hemisphere, (0, None))(u, exponent)
    assert np.all(np.isfinite(v)) and np.all(_upper_unit(np.asarray(v, np.float64)))
    density = jit_vmap(warp.square_to_power_cosine_hemisphere_pdf, (0, None))(v, exponent)
    assert np.all(np.isfinite(density))
    # pdf(sample(u)) = (n + 1) / (2 pi) u0^(n / (n + 1)) for u0 > 0.
    u0 = np.asarray(u[1:, 0], np.float64)
    expected = (1e5 + 1.0) / (2 * np.pi) * u0 ** (1e5 / (1e5 + 1.0))
    rtol = 2e-2 if dtype == jnp.float32 else 1e-8
    np.testing.assert_allclose(density[1:], expected, rtol=rtol)
    back = jit_vmap(warp.power_cosine_hemisphere_to_square, (0, None))(v, exponent)
    np.testing.assert_allclose(back[1:, 0], u0, rtol=rtol, atol=1e-6)
    result = testing.pdf_integral(
        lambda w: warp.square_to_power_cosine_hemisphere_pdf(w, exponent),
        testing.SphericalDomain(upper_only=True, concentration=1e-5),
    )
    assert abs(result.value - 1.0) < 1e-4


def test_ggx_tiny_roughness(dtype):
    alpha = jnp.asarray(1e-4, dtype)
    u = jnp.stack([jnp.linspace(0.0, 1.0, 101, dtype=dtype), jnp.full(101, 0.7, dtype)], -1)
    m = jit_vmap(warp.square_to_ggx, (0, None))(u, alpha)
    assert np.all(np.isfinite(m)) and np.all(_upper_unit(np.asarray(m, np.float64)))
    density = jit_vmap(warp.square_to_ggx_pdf, (0, None))(m, alpha)
    assert np.all(np.isfinite(density))
    # D(m) cos = (1 - u0)^2 / (pi alpha^2 cos^3), cos^2 = (1 - u0) / (1 - u0 + alpha^2 u0).
    u0 = np.asarray(u[1:-1, 0], np.float64)
    cos_squared = (1 - u0) / (1 - u0 + 1e-8 * u0)
    expected = (1 - u0) ** 2 / (np.pi * 1e-8 * cos_squared**1.5)
    rtol = 1e-3 if dtype == jnp.float32 else 1e-8
    np.testing.assert_allclose(density[1:-1], expected, rtol=rtol)
    back = jit_vmap(warp.ggx_to_square, (0, None))(m, alpha)
    np.testing.assert_allclose(back[1:-1, 0], u0, rtol=rtol, atol=1e-6)
    incident = jnp.asarray(INCIDENT, dtype)
    visible = jit_vmap(warp.square_to_ggx_visible, (0, None, None))(u, incident, alpha)
    assert np.all(np.isfinite(visible)) and np.all(_upper_unit(np.asarray(visible, np.float64)))
    visible_density = jit_vmap(warp.square_to_ggx_visible_pdf, (0, None, None))(
        visible, incident, alpha
    )
    assert np.all(np.isfinite(visible_density)) and np.all(visible_density[:-1] > 0.0)
    result = testing.pdf_integral(
        lambda w: warp.square_to_ggx_pdf(w, alpha),
        testing.SphericalDomain(upper_only=True, concentration=1e-8),
    )
    assert abs(result.value - 1.0) < 1e-3


def test_tiny_cone(key, dtype):
    radius = 1e-5  # sphere light of radius 1e-5 at distance 1: cos(cutoff) rounds to 1 in float32
    sin_squared = radius**2
    extent = sin_squared / (1.0 + np.sqrt(1.0 - sin_squared))
    u = jax.random.uniform(key, (NUM_SAMPLES, 2), dtype)
    v = jit_vmap(lambda w: warp.square_to_uniform_cone(w, one_minus_cos_cutoff=extent))(u)
    v64 = np.asarray(v, np.float64)
    assert np.all(np.isfinite(v64)) and np.all(_upper_unit(v64))
    sin_theta_squared = v64[:, 0] ** 2 + v64[:, 1] ** 2
    assert np.all(sin_theta_squared <= sin_squared * (1 + 1e-5))
    density = jit_vmap(lambda w: warp.square_to_uniform_cone_pdf(w, one_minus_cos_cutoff=extent))(v)
    np.testing.assert_allclose(density, 1.0 / (np.pi * radius**2), rtol=1e-5)
    assert (
        warp.square_to_uniform_cone_pdf(
            jnp.array([2e-5, 0.0, 1.0], dtype), one_minus_cos_cutoff=extent
        )
        == 0.0
    )
    # The cone's own angle: (sin theta / sin alpha)^2 and the azimuth are uniform on [0, 1]^2.
    coordinates = np.stack(
        [
            sin_theta_squared / sin_squared,
            np.mod(np.arctan2(v64[:, 1], v64[:, 0]) / (2 * np.pi), 1.0),
        ],
        -1,
    )
    uniform_pdf = lambda y: jnp.ones((), y.dtype)
    result = testing.chi2_test(
        np.clip(coordinates, 0.0, 1.0), uniform_pdf, SQUARE, significance=SIGNIFICANCE
    )
    assert result.passed, result.message


def test_grazing_directions(dtype):
    grazing = jnp.asarray([np.sqrt(1.0 - 1e-16), 0.0, 1e-8], dtype)
    alpha = jnp.asarray(0.3, dtype)
    values = jax.jit(
        lambda grazing: [
            warp.square_to_cosine_hemisphere_pdf(grazing),
            warp.square_to_power_cosine_hemisphere_pdf(grazing, jnp.asarray(10.0, dtype)),
            warp.square_to_ggx_pdf(grazing, alpha),
            warp.ggx_distribution(grazing, alpha),
            warp.ggx_smith_g1(grazing, jnp.asarray([0.0, 0.0, 1.0], dtype), alpha),
            warp.square_to_ggx_visible_pdf(jnp.asarray([0.0, 0.0, 1.0], dtype), grazing, alpha),
            *warp.cosine_hemisphere_to_square(grazing),
            *warp.ggx_to_square(grazing, alpha),
            *warp.uniform_hemisphere_to_square(grazing),
            *warp.power_cosine_hemisphere_to_square(grazing, jnp.asarray(10.0, dtype)),
        ]
    )(grazing)
    assert all(np.isfinite(value) for value in values)
    assert values[0] > 0.0 and values[5] > 0.0
    u = jnp.asarray([[0.0, 0.0], [0.5, 0.5], [1.0, 1.0], [0.999, 0.2]], dtype)
    normals = jit_vmap(warp.square_to_ggx_visible, (0, None, None))(u, grazing, alpha)
    assert np.all(np.isfinite(normals)) and np.all(_upper_unit(np.asarray(normals, np.float64)))
    assert np.all(
        np.isfinite(
            jit_vmap(warp.square_to_ggx_visible_pdf, (0, None, None))(normals, grazing, alpha)
        )
    )


def test_ggx_visible_normalization_and_masking_identity():
    # The projected area of visible microfacets equals the projected area of the surface:
    # integral of G1(wi, m) max(0, wi . m) D(m) dm = cos(theta_i).
    alpha = 0.4
    for incident in (INCIDENT, GRAZING_INCIDENT, (0.0, 0.0, 1.0)):
        wi = jnp.asarray(incident)
        result = testing.pdf_integral(
            lambda m: (
                warp.ggx_smith_g1(wi, m, alpha)
                * jnp.maximum(jnp.dot(wi, m), 0.0)
                * warp.ggx_distribution(m, alpha)
                / wi[2]
            ),
            testing.SphericalDomain(upper_only=True, concentration=alpha**2),
        )
        assert abs(result.value - 1.0) < 2e-3, incident


# --- Shapes, degenerate cases, frames -----------------------------------------------------------


def test_degenerate_triangle_and_parallelogram(dtype):
    p0, p1 = jnp.asarray([0.0, 0.0, 0.0], dtype), jnp.asarray([1.0, 1.0, 1.0], dtype)
    p2 = jnp.asarray([2.0, 2.0, 2.0], dtype)  # collinear: area 0
    u = jnp.asarray([0.3, 0.4], dtype)

    @jax.jit
    def evaluate(u, p0, p1, p2):
        x = warp.square_to_triangle(u, p0, p1, p2)
        y = warp.square_to_parallelogram(u, p0, p1, p2)
        low = p0[:2]
        return (
            x,
            warp.square_to_triangle_pdf(x, p0, p1, p2),
            jax.grad(lambda p: warp.square_to_triangle_pdf(x, p0, p, p2))(p1),
            warp.square_to_parallelogram_pdf(y, p0, p1, p2),
            warp.triangle_to_square(x, p0, p1, p2),
            warp.square_to_box_pdf(low, low, low),
        )

    x, triangle_pdf, gradient, parallelogram_pdf, back, box_pdf = evaluate(u, p0, p1, p2)
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(back)) and np.all(np.isfinite(gradient))
    assert triangle_pdf == 0.0 and parallelogram_pdf == 0.0 and box_pdf == 0.0


def test_tilted_triangle_and_rectangle_in_3d(key, dtype):
    p0 = jnp.asarray([0.2, -0.3, 1.0], dtype)
    p1 = jnp.asarray([1.2, 0.1, 0.4], dtype)
    p2 = jnp.asarray([-0.5, 0.9, 1.3], dtype)
    # A rectangle is the parallelogram with orthogonal edges.
    edge0, edge1 = jnp.asarray([2.0, 0.0, 0.0], dtype), jnp.asarray([0.0, 0.0, 0.5], dtype)
    area = 0.5 * np.linalg.norm(np.cross(np.asarray(p1 - p0), np.asarray(p2 - p0)))
    u = jax.random.uniform(key, (256, 2), dtype, minval=0.01, maxval=0.99)

    @jax.jit
    def evaluate(u):
        def one(u):
            x = warp.square_to_triangle(u, p0, p1, p2)
            y = warp.square_to_parallelogram(u, p0, edge0, edge1)
            return (
                warp.square_to_triangle_pdf(x, p0, p1, p2),
                warp.triangle_to_square(x, p0, p1, p2),
                warp.square_to_parallelogram_pdf(y, p0, edge0, edge1),
                warp.parallelogram_to_square(y, p0, edge0, edge1),
            )

        normal = jnp.cross(p1 - p0, p2 - p0)
        outside = jnp.stack(
            [
                warp.square_to_triangle_pdf(
                    warp.square_to_triangle(u[0], p0, p1, p2) + 0.01 * normal, p0, p1, p2
                ),
                warp.square_to_triangle_pdf(p1 + (p1 - p0) * 0.1, p0, p1, p2),
                warp.square_to_parallelogram_pdf(p0 - 0.01 * edge0, p0, edge0, edge1),
            ]
        )
        return jax.vmap(one)(u), outside

    (triangle_pdf, triangle_back, rectangle_pdf, rectangle_back), outside = evaluate(u)
    np.testing.assert_allclose(triangle_pdf, 1.0 / area, rtol=1e-5)
    np.testing.assert_allclose(triangle_back, u, atol=2e-4 if dtype == jnp.float32 else 1e-9)
    np.testing.assert_allclose(rectangle_pdf, 1.0, rtol=1e-6)
    np.testing.assert_allclose(rectangle_back, u, atol=1e-5 if dtype == jnp.float32 else 1e-12)
    np.testing.assert_array_equal(outside, 0.0)


def test_pdf_zero_outside_support():
    below = jnp.array([0.6, 0.0, -0.8])
    alpha = jnp.asarray(0.3)
    assert warp.square_to_uniform_hemisphere_pdf(below) == 0.0
    assert warp.square_to_cosine_hemisphere_pdf(below) == 0.0
    assert warp.square_to_power_cosine_hemisphere_pdf(below, 5.0) == 0.0
    assert warp.square_to_ggx_pdf(below, alpha) == 0.0
    assert warp.square_to_ggx_visible_pdf(below, jnp.asarray(INCIDENT), alpha) == 0.0
    assert warp.square_to_ggx_visible_pdf(jnp.array([0.0, 0.0, 1.0]), below, alpha) == 0.0
    assert warp.square_to_uniform_cone_pdf(jnp.array([0.8, 0.0, 0.6]), 0.7) == 0.0
    assert warp.square_to_uniform_disk_pdf(jnp.array([0.8, 0.7])) == 0.0
    assert warp.square_to_uniform_triangle_pdf(jnp.array([0.6, 0.5])) == 0.0
    assert warp.interval_to_exponential_pdf(-0.1, 2.0) == 0.0
    for function in (warp.square_to_uniform_hemisphere_pdf, warp.square_to_cosine_hemisphere_pdf):
        assert np.all(np.isfinite(jax.grad(function)(below)))
    assert np.all(np.isfinite(jax.grad(warp.square_to_ggx_pdf)(below, alpha)))


def test_scalar_warps_clamp_the_closed_interval(dtype):
    zero, one = jnp.asarray(0.0, dtype), jnp.asarray(1.0, dtype)
    low, high = warp.interval_to_std_normal(zero), warp.interval_to_std_normal(one)
    assert np.isfinite(low) and np.isfinite(high) and low == -high
    assert (high > 5.0) and (high < 9.0)
    assert np.isfinite(warp.interval_to_exponential(one, jnp.asarray(3.0, dtype)))
    assert warp.interval_to_exponential(zero, jnp.asarray(3.0, dtype)) == 0.0
    assert np.all(np.isfinite(warp.square_to_std_normal(jnp.asarray([1.0, 1.0], dtype))))
    np.testing.assert_allclose(
        warp.std_normal_to_interval(warp.interval_to_std_normal(jnp.asarray(0.975, dtype))),
        0.975,
        rtol=1e-6,
    )


# Under the test suite's jaxtyping hook a shape mismatch may already fail the annotation check;
# without it (as users run the library) the warps' own trace-time ValueError fires.
SHAPE_ERRORS = (ValueError, jaxtyping.TypeCheckError)


def test_wrong_shapes_raise():
    with pytest.raises(SHAPE_ERRORS):
        warp.square_to_uniform_disk(jnp.zeros(3))
    with pytest.raises(SHAPE_ERRORS):
        warp.square_to_cosine_hemisphere_pdf(jnp.zeros(2))
    with pytest.raises(ValueError, match="alpha"):
        warp.square_to_ggx(jnp.zeros(2), jnp.ones(3))
    with pytest.raises(SHAPE_ERRORS):
        warp.square_to_box(jnp.zeros(2), jnp.zeros(3), jnp.ones(3))
    with pytest.raises(ValueError, match="shape"):
        warp.square_to_triangle(jnp.zeros(2), jnp.zeros(4), jnp.zeros(4), jnp.zeros(4))
    with pytest.raises(ValueError, match="cos_cutoff"):
        warp.square_to_uniform_cone(jnp.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        check_shape("u", jnp.zeros(3), (2,))


def test_coordinate_system(key, dtype):
    normals = jax.random.normal(key, (64, 3), dtype)
    normals = jnp.concatenate(
        [normals, jnp.asarray([[0, 0, 1], [0, 0, -1], [1, 0, 0], [1, 0, -0.0]], dtype)]
    )
    normals = normals / jnp.linalg.norm(normals, axis=-1, keepdims=True)
    frames = jit_vmap(warp.coordinate_system)(normals)
    identity = jnp.einsum("nij,nkj->nik", frames, frames)
    tolerance = 1e-5 if dtype == jnp.float32 else 1e-12
    np.testing.assert_allclose(identity, np.broadcast_to(np.eye(3), identity.shape), atol=tolerance)
    np.testing.assert_allclose(jnp.cross(frames[:, 0], frames[:, 1]), frames[:, 2], atol=tolerance)
    local = jnp.asarray([0.3, -0.4, np.sqrt(0.75)], dtype)
    world = jit_vmap(warp.to_world, (0, None))(frames, local)
    np.testing.assert_allclose(jnp.einsum("ni,ni->n", world, normals), local[2], atol=tolerance)
    np.testing.assert_allclose(
        jit_vmap(warp.to_local)(frames, world), jnp.broadcast_to(local, world.shape), atol=tolerance
    )
