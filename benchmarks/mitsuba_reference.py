"""Mitsuba 3 reference image of the indirectly lit Cornell box, `cornell_box(light_gap=0.1)`.

Renders `render.cornell_box(light_gap=0.1, width=128, height=128)` (exported with
`render.mitsuba_dict`) with Mitsuba's `path` integrator (max_depth 8, rr_depth 5), the
independent sampler and a box pixel filter, in `--passes` passes of `--spp` samples per pixel
with seeds 0, 1, ..., and writes to `tests/data/` (`--out`):

- `cornell_indirect_mitsuba_128.npy`: the mean image, float16 `(128, 128, 3)` (relative
  rounding at most 2^-11 = 4.9e-4 above 6.1e-5, float16's smallest normal, and absolute at most
  3e-8 below it: far below the reference's own per-pixel noise);
- `cornell_indirect_mitsuba_32.npy`: its 4x4-pixel block means, float32 `(32, 32, 3)`;
- `cornell_indirect_mitsuba.json`: the settings, `mean_rgb`, `mean_standard_error` (per channel,
  from the spread of the pass means of the image mean), `pixel_variance_of_reference` (mean over
  pixels and channels of the per-pixel variance of the mean image, pass spread / passes: subtract
  it from an MSE measured against the reference), `per_pixel_rmse_1spp` (pass spread x
  sqrt(spp per pass)) and `mitsuba_mpaths_per_s` (passes after the first).

Needs Mitsuba (`pip install -e ".[bench]"`) and, for `llvm_ad_rgb`, libLLVM 19:

    eval "$(../shared/tools/mitsuba-llvm-env)"
    python benchmarks/mitsuba_reference.py [--passes 64] [--spp 384]
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _mitsuba import load_variant, render_mitsuba  # noqa: E402

from jaxmc import render  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENE_CALL = "render.cornell_box(light_gap=0.1, width=128, height=128)"
MAX_DEPTH, RR_DEPTH = 8, 5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=64)
    parser.add_argument("--spp", type=int, default=384, help="samples per pixel per pass")
    parser.add_argument("--variant", default="llvm_ad_rgb")
    parser.add_argument("--out", type=Path, default=ROOT / "tests" / "data")
    args = parser.parse_args()
    if args.passes < 2:
        parser.error("--passes must be at least 2 (the error estimates need a spread).")
    variant = load_variant(args.variant)
    scene = render.cornell_box(light_gap=0.1, width=128, height=128)
    total = np.zeros((128, 128, 3))
    squares = np.zeros((128, 128, 3))
    pass_means, seconds = [], []
    start = time.perf_counter()
    for seed in range(args.passes):
        image, elapsed, info = render_mitsuba(
            scene, args.spp, seed=seed, max_depth=MAX_DEPTH, rr_depth=RR_DEPTH,
            variant=variant, details=True,
        )  # fmt: skip
        total += image
        squares += image**2
        pass_means.append(image.mean(axis=(0, 1)))
        seconds.append(elapsed)
        print(f"pass {seed + 1}/{args.passes}: {elapsed:.2f} s, mean {pass_means[-1]}", flush=True)
    passes, spp = args.passes, args.spp
    mean = total / passes
    # Unbiased per-pixel variance of one pass image, from the spread of the passes.
    pass_variance = np.maximum(squares - passes * mean**2, 0.0) / (passes - 1)
    pass_means = np.asarray(pass_means)
    later = seconds[1:]
    rate = 128 * 128 * spp * len(later) / sum(later)
    stored = mean.astype(np.float16)
    positive = mean > 0
    rounding = np.abs(stored.astype(np.float64) - mean)[positive] / mean[positive]
    args.out.mkdir(parents=True, exist_ok=True)
    np.save(args.out / "cornell_indirect_mitsuba_128.npy", stored)
    blocks = mean.reshape(32, 4, 32, 4, 3).mean(axis=(1, 3)).astype(np.float32)
    np.save(args.out / "cornell_indirect_mitsuba_32.npy", blocks)
    record = {
        "source": (
            f"Mitsuba {info['version']} {variant}, path integrator (max_depth {MAX_DEPTH}, "
            f"rr_depth {RR_DEPTH}), independent sampler, box pixel filter, {SCENE_CALL} exported "
            f"with render.mitsuba_dict, {passes * spp} spp ({passes} passes x {spp} spp, seeds "
            f"0-{passes - 1}); benchmarks/mitsuba_reference.py"
        ),
        "scene": SCENE_CALL,
        "variant": variant,
        "mitsuba_version": info["version"],
        "width": 128,
        "height": 128,
        "max_depth": MAX_DEPTH,
        "rr_depth": RR_DEPTH,
        "sampler": "independent",
        "spp": passes * spp,
        "passes": passes,
        "spp_per_pass": spp,
        "mean_rgb": mean.mean(axis=(0, 1)).tolist(),
        "mean_standard_error": (pass_means.std(axis=0, ddof=1) / np.sqrt(passes)).tolist(),
        "pixel_variance_of_reference": float(np.mean(pass_variance) / passes),
        "per_pixel_rmse_of_reference": float(np.sqrt(np.mean(pass_variance) / passes)),
        "per_pixel_rmse_1spp": float(np.sqrt(np.mean(pass_variance) * spp)),
        "mitsuba_mpaths_per_s": rate / 1e6,
        "render_seconds": float(sum(seconds)),
        "first_pass_seconds": float(seconds[0]),
        "float16_max_relative_rounding": float(rounding.max()) if rounding.size else 0.0,
        "float16_max_absolute_rounding": float(np.abs(stored.astype(np.float64) - mean).max()),
        "image_128": "cornell_indirect_mitsuba_128.npy",
        "note_image_128": (
            "the mean image in float16: relative rounding <= 2^-11 = 4.9e-4 (values below "
            "float16's smallest normal 6.1e-5 round by <= 3e-8), far below the per-pixel noise"
        ),
        "image_32": "cornell_indirect_mitsuba_32.npy",
        "note_image_32": "4x4-pixel block means of the 128x128 mean (float64 sums), float32",
        "note": (
            "mean_standard_error: standard deviation of the passes' image means / sqrt(passes); "
            "pixel_variance_of_reference: mean over pixels and channels of the per-pixel "
            "variance of the mean image (pass variance / passes), to subtract from an MSE "
            "measured against it; per_pixel_rmse_1spp: sqrt(mean pass variance x spp_per_pass)"
        ),
    }
    (args.out / "cornell_indirect_mitsuba.json").write_text(json.dumps(record, indent=1) + "\n")
    print(json.dumps(record, indent=1))
    print(f"total {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
