"""The white-furnace test: a closed scene of uniform albedo and emission has a known radiance."""

from collections.abc import Callable

import numpy as np

from .._estimators._estimate import Estimate
from ._unbiased import UnbiasednessResult, _unbiasedness


def white_furnace_radiance(albedo, emission, max_depth) -> np.ndarray:
    """Exact radiance seen anywhere inside a closed white furnace.

    Every surface of the closed scene emits radiance `emission` (Le) and reflects diffusely with
    albedo ρ (the integral of brdf · cos over the hemisphere), so every bounce sees the same
    radiance and the path sum is geometric: L = Le (1 + ρ + ... + ρ^(D-1)) = Le (1 - ρ^D) / (1 - ρ),
    with D = `max_depth` following Mitsuba: the largest number of path vertices, so D = 1 is the
    emission seen directly by the camera and D = 2 adds direct illumination. ρ = 1 gives Le · D.
    `max_depth` None or -1 is unbounded: Le / (1 - ρ), which needs ρ < 1.

    Args:
        albedo: ρ in [0, 1], a scalar or per channel (e.g. shape (3,) for RGB).
        emission: Le >= 0, broadcastable with `albedo`.
        max_depth: D >= 1, or None / -1 for unbounded paths.

    Returns:
        The radiance, float64 array of the broadcast shape of `albedo` and `emission`.
    """
    albedo = np.asarray(albedo, np.float64)
    emission = np.asarray(emission, np.float64)
    if np.any(~np.isfinite(albedo)) or np.any((albedo < 0.0) | (albedo > 1.0)):
        raise ValueError(f"albedo must lie in [0, 1], got {albedo}.")
    if np.any(~np.isfinite(emission)) or np.any(emission < 0.0):
        raise ValueError(f"emission must be finite and non-negative, got {emission}.")
    albedo, emission = np.broadcast_arrays(albedo, emission)
    if max_depth is None or max_depth == -1:
        if np.any(albedo >= 1.0):
            raise ValueError("an unbounded white furnace with albedo 1 has infinite radiance.")
        return np.asarray(emission / (1.0 - albedo))
    if not isinstance(max_depth, int | np.integer) or max_depth < 1:
        raise ValueError(f"max_depth must be a positive int, None or -1, got {max_depth!r}.")
    depth = float(max_depth)
    with np.errstate(divide="ignore", invalid="ignore"):
        # (1 - ρ^D) / (1 - ρ) through expm1/log so albedos near 1 keep their digits.
        log_albedo = np.log(albedo)
        series = np.where(
            albedo == 0.0,
            1.0,
            np.where(
                albedo == 1.0,
                depth,
                -np.expm1(depth * log_albedo) / -np.expm1(np.where(albedo > 0.0, log_albedo, -1.0)),
            ),
        )
    return np.asarray(emission * series)


def white_furnace(
    render: Callable | Estimate,
    *,
    albedo,
    emission,
    max_depth,
    key=None,
    num_replicates: int | None = None,
    significance: float = 0.01,
    num_tests: int = 1,
    jit: bool = True,
) -> UnbiasednessResult:
    """White-furnace test of a renderer: its radiance estimate must match the exact answer.

    `render` is any callable `key -> Estimate` of the radiance (one pixel, or channels such as
    RGB) of a closed scene whose surfaces all have albedo ρ = `albedo` and emit Le =
    `emission`, traced with at most `max_depth` path vertices (Mitsuba's convention; see
    `white_furnace_radiance`). The exact radiance Le (1 - ρ^D) / (1 - ρ) (Le · D for ρ = 1) does
    not depend on the geometry or the camera, so any bias (a missing 1/q after Russian
    roulette, a pdf off by a constant, an off-by-one depth, energy lost at grazing angles) shows
    up as a significant difference. The comparison is `unbiasedness`'s: a z-test with the
    renderer's own standard errors, pooled over `num_replicates` (default 32) independent keys,
    plus the F-test that those standard errors are honest. A zero-variance renderer (every path
    gives the same radiance up to rounding, e.g. albedo 1 and cosine sampling in float32) is
    judged against the rounding of its mean, as `unbiasedness` describes.

    Args:
        render: callable `key -> Estimate` (or an `Estimate` already computed).
        albedo: ρ in [0, 1], scalar or per channel.
        emission: Le, scalar or per channel.
        max_depth: D >= 1, or None / -1 for unbounded paths (needs ρ < 1).
        key: PRNG key for the replicates (default `jax.random.key(0)`).
        num_replicates: independent renders (>= 2 to check the error bars).
        significance: family-wise level of this call (default 0.01).
        num_tests: number of calls sharing `significance` (Šidák correction).
        jit: run the replicates under `jax.jit(jax.lax.map(...))`.

    Returns:
        An `UnbiasednessResult` against the exact radiance (truthy when passed; `.check()`
        raises `AssertionError`).
    """
    truth = white_furnace_radiance(albedo, emission, max_depth)
    depth = "unbounded" if max_depth is None or max_depth == -1 else f"max_depth {max_depth}"
    with np.printoptions(precision=4):
        label = (
            f"white furnace (albedo {np.asarray(albedo)}, emission {np.asarray(emission)}, "
            f"{depth}): "
        )
    return _unbiasedness(
        render,
        truth,
        key=key,
        num_replicates=num_replicates,
        significance=significance,
        num_tests=num_tests,
        jit=jit,
        label=label,
    )
