"""Path tracing with a fixed maximum depth and stochastic termination.

A path is a pure function of its primary-sample-space uniforms: `2` film coordinates, then one
block of `bounce_dimension` uniforms per bounce, `path_dimension = 2 + (max_depth - 1) *
bounce_dimension` in all. The depth loop is a `lax.scan` over the bounce blocks with an alive
mask, so any point set (iid, stratified, Sobol'/Owen) can drive the whole path.

Depth follows Mitsuba's `max_depth`: the number of path vertices. `max_depth = 1` returns the
emission the camera sees, `2` adds direct lighting, and so on; bounce k (k = 1 .. max_depth - 1)
samples a direction at vertex k and adds the emission found at vertex k + 1.

Integrators:
- `"path"`: next-event estimation (one light sample per vertex) and BRDF sampling combined by
  the power heuristic (Veach's multi-sample MIS, counts (1, 1)), as Mitsuba's `path`.
- `"implicit"`: the lecture's `getLi`: one BRDF-sampled secondary ray, emission added when the
  path hits a light (weight 1), no light sampling.

Russian roulette (`rr`, from vertex `rr_depth` on; survival uses the bounce's last uniform):
- `"mitsuba"`: survive with q = min(max_c throughput_c, 0.95), throughput /= q (Mitsuba 3's
  C++ `path`, which counts the vertex before the test, so roulette starts at vertex
  `rr_depth`; default `rr_depth = 5`).
- `"pbrt"`: when max_c throughput_c < 1, terminate with probability 1 - max_c throughput_c,
  else throughput /= max_c throughput_c (PBRT-v4's rule; default `rr_depth = 2`, PBRT's
  `depth > 1`).
- `"albedo"`: the lecture's rule: survive with probability rho = max_c of the material's albedo
  bound (the reflectance of a Lambertian surface), throughput /= rho (default `rr_depth = 1`).
- `"none"`: paths end only at `max_depth`.
All are unbiased for the depth-limited integral (the survival probability is positive wherever
the throughput is, and the weight divides by it).
"""

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .. import warp
from .._distributions._base import safe_divide
from ..estimators import Estimate
from ._distribution import (
    check_distribution_options,
    distribution_dimension,
    trace_distribution,
)
from ._film import padded_stratified as padded_stratified  # re-exported (jaxmc.render)
from ._film import render_passes
from ._geometry import offset_origin
from ._nee import LIGHT_DIMENSION, emission_weight_from, light_sample, vertex
from ._scene import Scene, apply_material, closest_hit, emitted_radiance, material_sample

INTEGRATORS = ("path", "implicit", "distribution")
"""`render_path` integrators: NEE + MIS path tracing, implicit (BRDF-only) paths, distribution
ray tracing."""
RUSSIAN_ROULETTE = ("mitsuba", "pbrt", "albedo", "none")
"""Russian roulette rules of `trace_path` (survival by throughput, PBRT's, by albedo, or none)."""
DEFAULT_RR_DEPTH = {"mitsuba": 5, "pbrt": 2, "albedo": 1, "none": 1}
DEFAULT_RR = {"path": "mitsuba", "implicit": "albedo", "distribution": "none"}
_MITSUBA_MAX_SURVIVAL = 0.95


def _has_lights(scene: Scene) -> bool:
    return scene.emitters is not None and scene.emitters.num_emitters > 0


def check_path_options(
    integrator: str, max_depth: int, rr: str | None, rr_depth: int | None
) -> tuple[str, int]:
    """Validates the options; returns the effective `(rr, rr_depth)` (static).

    `rr=None` picks the integrator's default (`DEFAULT_RR`): `"mitsuba"` for `"path"`,
    `"albedo"` (the lecture's rule) for `"implicit"`, `"none"` for `"distribution"` (which has
    no roulette: it raises for any other rule).
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}.")
    if not isinstance(max_depth, int) or isinstance(max_depth, bool) or max_depth < 1:
        raise ValueError(f"max_depth must be an int >= 1 (path vertices), got {max_depth!r}.")
    rr = DEFAULT_RR[integrator] if rr is None else rr
    if rr not in RUSSIAN_ROULETTE:
        raise ValueError(f"rr must be one of {RUSSIAN_ROULETTE}, got {rr!r}.")
    if integrator == "distribution" and rr != "none":
        raise ValueError("the distribution integrator has no Russian roulette: use rr='none'.")
    if rr_depth is None:
        return rr, DEFAULT_RR_DEPTH[rr]
    if not isinstance(rr_depth, int) or isinstance(rr_depth, bool) or rr_depth < 1:
        raise ValueError(f"rr_depth must be an int >= 1, got {rr_depth!r}.")
    return rr, rr_depth


def bounce_dimension(scene: Scene, integrator: str = "path") -> int:
    """Uniforms one bounce reads: light (3, `"path"` with lights only), BRDF, roulette (1)."""
    light = LIGHT_DIMENSION if integrator == "path" and _has_lights(scene) else 0
    return light + scene.material_dimension + 1


def path_dimension(
    scene: Scene, *, max_depth: int, integrator: str = "path", branching: int = 4
) -> int:
    """Primary-sample-space dimension of one camera sample (film coordinates included).

    `2 + (max_depth - 1) * bounce_dimension` for `"path"` and `"implicit"`; for
    `"distribution"`, 2 + the tree's uniforms (`distribution_dimension`).
    """
    check_path_options(integrator, max_depth, "none", None)
    if integrator == "distribution":
        return 2 + distribution_dimension(scene, max_depth=max_depth, branching=branching)
    return 2 + (max_depth - 1) * bounce_dimension(scene, integrator)


def trace_path(
    scene: Scene,
    origin: Float[ArrayLike, "3"],
    direction: Float[ArrayLike, "3"],
    u: Float[ArrayLike, " dimension"],
    *,
    integrator: str = "path",
    max_depth: int = 8,
    rr: str | None = None,
    rr_depth: int | None = None,
) -> Float[Array, "3"]:
    """One primary estimate of the radiance arriving at `origin` from `direction`, shape `(3,)`.

    Estimates the path-space integral over paths of at most `max_depth` vertices (the measure
    is the product of the solid-angle measures of the sampled directions; as a function of `u`
    it is an integral over the unit cube). See the module docstring for the integrators and the
    Russian-roulette rules.

    Args:
        scene: the `Scene`.
        origin: the camera ray's origin, shape `(3,)`.
        direction: the camera ray's direction, shape `(3,)`.
        u: bounce uniforms in [0, 1), shape `((max_depth - 1) * bounce_dimension(scene,
            integrator),)` (the film uniforms are not part of it).
        integrator: `"path"` or `"implicit"` (static; see `trace_distribution` for the third).
        max_depth: maximum number of path vertices (static).
        rr: Russian roulette rule, one of `RUSSIAN_ROULETTE` (static; None: the integrator's
            default).
        rr_depth: first depth at which roulette may end the path (static; None: the rule's
            default).
    """
    if integrator == "distribution":
        raise ValueError("use trace_distribution for the distribution integrator.")
    rr, rr_depth = check_path_options(integrator, max_depth, rr, rr_depth)
    origin = jnp.asarray(origin)
    dtype = origin.dtype
    direction = jnp.asarray(direction, dtype)
    per_bounce = bounce_dimension(scene, integrator)
    u = jnp.asarray(u, dtype)
    if u.shape != ((max_depth - 1) * per_bounce,):
        raise ValueError(
            f"u must have shape ({(max_depth - 1) * per_bounce},) for max_depth={max_depth}, "
            f"got {u.shape}."
        )
    steps = PathSteps(scene, integrator, max_depth, rr, rr_depth)
    state = steps.start(origin, direction)
    # One step per vertex (trace, emission, then shading); the last step only traces, so its
    # uniforms are a zero block. A finished path is frozen by `where` (its later steps run on
    # a finite state and are discarded), which keeps `trace_path` differentiable.
    blocks = jnp.concatenate([u, jnp.zeros(per_bounce, dtype)]).reshape(max_depth, per_bounce)

    def body(carry, u_step):
        state, alive = carry
        stepped, still = steps.step(state, u_step)
        state = jax.tree.map(lambda new, old: jnp.where(alive, new, old), stepped, state)
        return (state, alive & still), None

    (state, _), _ = jax.lax.scan(body, (state, jnp.asarray(True)), blocks)
    return state.radiance


class PathState(NamedTuple):
    """A path between two steps of `PathSteps`: the ray to trace next and what it carries.

    Attributes:
        origin, direction: the pending ray, `(3,)` each.
        throughput: path throughput up to the pending ray, `(3,)`.
        radiance: radiance gathered so far, `(3,)`.
        depth: path vertices found so far (0 before the camera ray is traced), int `()`.
        previous: the vertex the pending ray leaves (the camera for the first), `(3,)`.
        previous_delta: whether that vertex's material is a Dirac one (the camera counts as
            one: its ray's emission gets MIS weight 1), `()`.
        previous_pdf: the solid-angle density with which the pending direction was sampled,
            `()` (0 for the camera ray).
    """

    origin: Array
    direction: Array
    throughput: Array
    radiance: Array
    depth: Array
    previous: Array
    previous_delta: Array
    previous_pdf: Array


class PathSteps:
    """The `"path"` and `"implicit"` integrators as a sequence of steps, one per path vertex.

    A step traces the pending ray, adds the emission it finds (with the MIS weight of the BRDF
    sample that chose it, for `"path"`), and, unless the path ends there (a miss, `max_depth`
    vertices, a zero-density sample or Russian roulette), shades the new vertex: one light
    sample (`"path"`), one BRDF sample and the roulette test, reading `bounce_dimension`
    uniforms. `trace_path` runs the steps in a `scan`; the film (`_film.Wavefront`) runs them
    with path regeneration. Both give the same radiance for the same uniforms.
    """

    def __init__(self, scene: Scene, integrator: str, max_depth: int, rr: str, rr_depth: int):
        self.scene = scene
        self.max_depth = max_depth
        self.rr = rr
        self.rr_depth = rr_depth
        self.nee = integrator == "path" and _has_lights(scene)
        self.light_dimension = LIGHT_DIMENSION if self.nee else 0
        self.film_dimension = 2
        self.step_dimension = bounce_dimension(scene, integrator)
        self.max_steps = max_depth

    def start(self, origin: Array, direction: Array) -> PathState:
        """The state of a path whose camera ray is `(origin, direction)`, `(3,)` each."""
        dtype = origin.dtype
        one, zero = jnp.ones(3, dtype), jnp.zeros(3, dtype)
        return PathState(
            origin, direction.astype(dtype), one, zero, jnp.asarray(0, jnp.int32), origin,
            jnp.asarray(True), jnp.zeros((), dtype),
        )  # fmt: skip

    def begin(self, pixel: Array, u_film: Array) -> PathState:
        """`start` for the camera ray through `pixel` `(2,)` at film uniforms `u_film` `(2,)`."""
        from ._camera import camera_ray

        return self.start(*camera_ray(self.scene.camera, pixel, u_film))

    def value(self, state: PathState) -> Array:
        """The path's radiance estimate, `(3,)`."""
        return state.radiance

    def step(self, state: PathState, u_k: Array) -> tuple[PathState, Array]:
        """One vertex: `(next state, alive)`; `u_k` `(bounce_dimension,)` shades the vertex."""
        state, alive, _ = self.advance(state, u_k)
        return state, alive

    # The two hooks a guided integrator (`_guide.GuidedSteps`) replaces: how a direction is
    # drawn at a vertex, and the density of that technique (in the light sample's MIS weight).
    # Here: the material's own sampling.
    def sample_direction(self, at, u_k: Array):
        """`(wi local (3,), weight f cos / pdf (3,), solid-angle pdf (), the material's own
        density at wi (), f's channel mean ())` at vertex `at`."""
        scene = self.scene
        light_dim = self.light_dimension
        material_u = u_k[light_dim : light_dim + scene.material_dimension]
        sample = material_sample(scene, at.material, at.wo, material_u)
        f = safe_divide(jnp.mean(sample.weight) * sample.pdf, jnp.maximum(sample.wi[2], 0.0))
        return sample.wi, sample.weight, sample.pdf, sample.pdf, f

    def technique_pdf(self, at):
        """The solid-angle density `wi (3,) local -> ()` of `sample_direction` at `at`, or None
        for the material's own (`light_sample`'s default)."""
        return None

    def advance(self, state: PathState, u_k: Array) -> tuple[PathState, Array, "VertexRecord"]:
        """`step`, and the `VertexRecord` of the vertex it shaded (what guiding learns from)."""
        scene, dtype = self.scene, state.origin.dtype
        hit = closest_hit(scene, state.origin, state.direction)
        emitted = emitted_radiance(scene, hit, state.direction).astype(dtype)
        if self.nee:
            emitted = emitted * emission_weight_from(
                scene, state.previous, state.previous_delta, hit, state.previous_pdf
            )
        throughput = state.throughput
        radiance = state.radiance + throughput * emitted
        found = radiance - state.radiance
        depth = state.depth + 1
        alive = hit.valid & (depth < self.max_depth)

        material = scene.material_of[jnp.maximum(hit.primitive, 0)]
        # A path that ends here shades a harmless stand-in, so no NaN reaches even masked lanes.
        position = jnp.where(alive, hit.position, jnp.zeros_like(hit.position))
        normal = jnp.where(alive, hit.normal, jnp.array([0.0, 0.0, 1.0], dtype))
        at = vertex(scene, position, normal, -state.direction, material)
        light_dim = self.light_dimension
        if self.nee:
            value = light_sample(
                scene, at, u_k[:light_dim], mis=True, technique_pdf=self.technique_pdf(at)
            )
            radiance = radiance + jnp.where(alive, throughput * value, 0.0)

        wi, weight, pdf, brdf_pdf, f_mean = self.sample_direction(at, u_k)
        pdf = pdf.astype(dtype)
        shaded = alive & (pdf > 0.0)
        throughput = throughput * weight.astype(dtype)
        alive = shaded
        if self.rr != "none":
            largest = jnp.max(throughput)
            if self.rr == "mitsuba":
                q = jnp.minimum(largest, _MITSUBA_MAX_SURVIVAL)
            elif self.rr == "pbrt":
                q = jnp.where(largest < 1.0, largest, 1.0)
            else:
                bound = apply_material(scene, material, lambda m: m.albedo_bound())
                q = jnp.clip(jnp.max(bound).astype(dtype), 0.0, 1.0)
            active = depth >= self.rr_depth
            alive = alive & (~active | (u_k[-1] < q))
            throughput = jnp.where(
                active, throughput * safe_divide(jnp.ones((), dtype), q), throughput
            )
        alive = alive & (jnp.max(throughput) > 0.0)

        wi_world = warp.to_world(at.frame, wi.astype(dtype))
        record = VertexRecord(
            position, at.normal, wi_world, pdf, jnp.maximum(wi[2], 0.0).astype(dtype), throughput,
            radiance - state.radiance, found, brdf_pdf.astype(dtype), f_mean.astype(dtype),
            shaded & ~at.is_delta,
        )  # fmt: skip
        state = PathState(
            offset_origin(position, normal, wi_world), wi_world, throughput, radiance, depth,
            position, at.is_delta, pdf,
        )  # fmt: skip
        return state, alive, record


class VertexRecord(NamedTuple):
    """What one step of `PathSteps.advance` saw at the vertex it shaded (for learning).

    Attributes:
        position: the vertex, `(3,)`.
        normal: its unit geometric normal on the viewer's side, `(3,)`.
        direction: the world direction sampled there, `(3,)`.
        pdf: its solid-angle density, `()`.
        cosine: max(cos theta_i, 0) of it against the vertex's normal, `()`.
        throughput: the path throughput after the vertex (weight and roulette included), `(3,)`.
        increment: the radiance the step added (emission found at the vertex, MIS-weighted,
            and the vertex's light sample), `(3,)`.
        emitted: the part of `increment` that is the emission found at the vertex, `(3,)`.
        material_pdf: the material's own sampling density at `direction`, `()`.
        f: the BRDF's channel mean at (wo, direction), `()`.
        valid: whether a non-Dirac vertex was shaded and a direction sampled, `()`.
    """

    position: Array
    normal: Array
    direction: Array
    pdf: Array
    cosine: Array
    throughput: Array
    increment: Array
    emitted: Array
    material_pdf: Array
    f: Array
    valid: Array


def path_integrand(
    scene: Scene,
    *,
    integrator: str = "path",
    max_depth: int = 8,
    rr: str | None = None,
    rr_depth: int | None = None,
    branching: int = 4,
    threshold: float = 0.0,
) -> Callable[[Array, Array], Array]:
    """`f(pixel, u) -> (3,)`: the box-filtered pixel integrand over `u` in [0,1)^path_dimension.

    `pixel` is `(x, y)` int `(2,)`; `u[:2]` places the film point in the pixel, `u[2:]` drives
    `trace_path` (or `trace_distribution` with `branching` and `threshold`). Its mean over
    uniform `u` is the pixel's value (area average of radiance).
    """
    from ._camera import camera_ray

    if scene.camera is None:
        raise ValueError("the scene has no camera.")

    def integrand(pixel, u):
        origin, direction = camera_ray(scene.camera, pixel, u[:2])
        if integrator == "distribution":
            return trace_distribution(
                scene, origin, direction, u[2:], max_depth=max_depth, branching=branching,
                threshold=threshold,
            )  # fmt: skip
        return trace_path(
            scene, origin, direction, u[2:], integrator=integrator, max_depth=max_depth,
            rr=rr, rr_depth=rr_depth,
        )  # fmt: skip

    return integrand


@dataclasses.dataclass(frozen=True)
class PathIntegrand:
    """`render_path`'s pixel integrand (a `_film.PixelIntegrand`): static options of
    `path_integrand`."""

    integrator: str
    max_depth: int
    rr: str
    rr_depth: int
    branching: int
    threshold: float

    def dimension(self, scene: Scene) -> int:
        return path_dimension(
            scene, max_depth=self.max_depth, integrator=self.integrator, branching=self.branching
        )

    def build(self, scene: Scene) -> Callable[[Array, Array], Array]:
        return path_integrand(
            scene, integrator=self.integrator, max_depth=self.max_depth, rr=self.rr,
            rr_depth=self.rr_depth, branching=self.branching, threshold=self.threshold,
        )  # fmt: skip

    def wavefront(self, scene: Scene) -> PathSteps | None:
        """`PathSteps` for `"path"` and `"implicit"` (a `_film.Wavefront`); None for
        `"distribution"`, whose tree of rays is not one sequence of steps."""
        if self.integrator == "distribution":
            return None
        return PathSteps(scene, self.integrator, self.max_depth, self.rr, self.rr_depth)


def render_path(
    scene: Scene,
    samples_per_pixel: int,
    *,
    key,
    integrator: str = "path",
    max_depth: int = 8,
    rr: str | None = None,
    rr_depth: int | None = None,
    branching: int = 4,
    threshold: float = 0.0,
    points: Callable | None = None,
    samples_per_pass: int | None = None,
    chunk_pixels: int = 4096,
    progress: bool = False,
    on_pass: Callable[[int, float], None] | None = None,
    mesh=None,
) -> Estimate:
    """Path-traced image of the scene's camera, as one `Estimate` per pixel.

    Each pixel value is the box-filtered integral (pixel area average) of the radiance, as an
    integral over the path's primary-sample space [0,1)^path_dimension (Lebesgue measure; see
    `trace_path`). Per pixel, `points(key_pixel, n, path_dimension)` drives the whole path
    (film point first, then the bounces in order, so the best-distributed coordinates of a
    low-discrepancy set go to the film and the first bounce). `jaxmc.points.stratified` is
    taken as `padded_stratified` (2-D strata per coordinate pair; `samples_per_pass = m²`).
    The image is rendered in passes of `samples_per_pass` samples per pixel, merged with
    `jaxmc.combine`; a point set with a `start` argument (`independent`, `sobol`, `halton`)
    continues its per-pixel sequence from pass to pass, others get a fresh key per pass.
    `"path"` and `"implicit"` (passes of at least 8 spp) run with path regeneration:
    `chunk_pixels * 4` lanes trace one path each, one vertex per step, and a lane whose path
    ended takes the next sample of the pass (see docs/render_architecture.md); the points of
    two segments of `chunk_pixels` pixels are held at a time. Smaller passes, and
    `"distribution"`, evaluate `chunk_pixels` pixels at a time
    (`lax.map`), about `chunk_pixels * 4` camera samples at once (`chunk_pixels *
    samples_per_pass` for stratified designs). The image is the same either way up to
    rounding, and `jax.grad` of it goes through the per-pixel form.

    The reported standard error is that of iid samples (the spread of the contributions over
    the square root of their count); for stratified or QMC points it over-states the error.

    Args:
        scene: the `Scene`, with a camera.
        samples_per_pixel: total samples per pixel (a multiple of `samples_per_pass`).
        key: a typed key.
        integrator: `"path"` (NEE + MIS), `"implicit"` or `"distribution"` (static).
        max_depth: see `trace_path` (static).
        rr: see `trace_path` (static; None: the integrator's default).
        rr_depth: see `trace_path` (static).
        branching: the distribution integrator's secondary rays per vertex (see
            `trace_distribution`).
        threshold: the distribution integrator's termination threshold (see
            `trace_distribution`).
        points: point-set function `(key, num_points, dimension, ...)`; default
            `jaxmc.points.independent` (for every integrator: the distribution integrator's
            former threefry default compiled no faster with XLA's current emitters, 16.0 s
            both for a depth-3 tree).
        samples_per_pass: samples per pixel per compiled pass (default: all, at most 64).
        chunk_pixels: pixels per segment of the regenerating loop, or per `lax.map` step
            (default 4096: 16384 lanes; on the Cornell box at 256² 1.1x the paths/s of 1024
            and of 8192, measured interleaved in one process).
        progress: show a tqdm bar over passes.
        on_pass: called as `on_pass(index, seconds)` after each pass, with its wall time
            (`block_until_ready`; the first includes compilation).
        mesh: devices to split the pixels over (as in `jaxmc.integrate`: None, `"all"`,
            `"local"`, a sequence of devices or a `jax.sharding.Mesh`). Each device renders a
            contiguous block of pixels; a pixel's samples depend only on `key`, the pass and the
            pixel's index, so the image does not depend on the device count (up to rounding:
            see docs/scale.md). The result is replicated on every device.

    Returns:
        `Estimate` with `mean`, `standard_deviation` `(height, width, 3)` and `count`,
        `num_samples`, `num_invalid` `(height, width, 1)`.
    """
    if scene.camera is None:
        raise ValueError("render_path needs a scene with a camera.")
    rr, rr_depth = check_path_options(integrator, max_depth, rr, rr_depth)
    if integrator == "distribution":
        check_distribution_options(max_depth, branching, threshold)
    integrand = PathIntegrand(integrator, max_depth, rr, rr_depth, branching, float(threshold))
    return render_passes(
        scene, integrand, samples_per_pixel, key=key, points=points,
        samples_per_pass=samples_per_pass, chunk_pixels=chunk_pixels, progress=progress,
        on_pass=on_pass, mesh=mesh, name=f"render_path ({integrator})",
    )  # fmt: skip
