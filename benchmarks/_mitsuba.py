"""Helpers to render a jaxmc `Scene` with Mitsuba 3 (through `render.mitsuba_dict`).

    from _mitsuba import load_variant, render_mitsuba   # benchmarks/ on sys.path
    load_variant()                       # llvm_ad_rgb, with DRJIT_LIBLLVM_PATH set
    image, seconds = render_mitsuba(render.cornell_box(light_gap=0.1), 64, seed=0)

The LLVM variants need libLLVM 19: `eval "$(../shared/tools/mitsuba-llvm-env)"` (see
`bench_cornell.py`); without it `load_variant` falls back to `scalar_rgb` and warns. Needs
`pip install -e ".[bench]"`.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_cornell import resolve_variants  # noqa: E402

from jaxmc import render  # noqa: E402

DEFAULT_VARIANT = "llvm_ad_rgb"
_LOADED: dict[tuple[str, str], object] = {}


def load_variant(variant: str = DEFAULT_VARIANT) -> str:
    """Imports Mitsuba and sets `variant` (an LLVM one falls back to `scalar_rgb` when libLLVM
    is missing, as in `bench_cornell.resolve_variants`); returns the variant set."""
    (resolved,), _ = resolve_variants([variant])
    import mitsuba as mi

    if mi.variant() != resolved:
        mi.set_variant(resolved)
    return resolved


def render_mitsuba(
    scene: render.Scene,
    spp: int,
    *,
    seed: int,
    sampler: str = "independent",
    max_depth: int = 8,
    rr_depth: int = 5,
    variant: str = DEFAULT_VARIANT,
    details: bool = False,
):
    """Renders `scene` with Mitsuba's `path` integrator at `spp` samples per pixel.

    The loaded Mitsuba scene is cached per (variant, scene dictionary), so only a scene's first
    call pays for `mi.load_dict` and the JIT compilation of the render kernel: its time is
    reported as is (`details=True` says whether it was the first).

    Returns:
        `(image, seconds)`: the image, float64 `(height, width, 3)`, and the seconds of
        `mi.render` with the result forced to numpy. With `details=True`, `(image, seconds,
        info)` where info has `first_call` (bool), `load_seconds` (0 when cached), `spp` (the
        count Mitsuba used: stratified and multijitter round up to a square, ldsampler to a
        power of two), `variant` and the Mitsuba `version`.
    """
    variant = load_variant(variant)
    import mitsuba as mi

    kwargs = dict(max_depth=max_depth, rr_depth=rr_depth, spp=spp, sampler=sampler, seed=seed)
    key = (variant, json.dumps(render.mitsuba_dict(scene, **{**kwargs, "seed": 0})))
    first = key not in _LOADED
    load_seconds = 0.0
    if first:
        start = time.perf_counter()
        description = render.mitsuba_dict(scene, **kwargs, transform=mi.ScalarTransform4f)
        _LOADED[key] = mi.load_dict(description)
        load_seconds = time.perf_counter() - start
    loaded = _LOADED[key]
    start = time.perf_counter()
    image = np.asarray(mi.render(loaded, seed=seed), np.float64)[..., :3]
    seconds = time.perf_counter() - start
    if not details:
        return image, seconds
    info = {
        "first_call": first,
        "load_seconds": load_seconds,
        "spp": int(loaded.sensors()[0].sampler().sample_count()),
        "variant": variant,
        "version": mi.__version__,
    }
    return image, seconds, info
