"""jaxmc's path tracer against Mitsuba 3 on the Cornell box: paths/s, compile time, RMSE.

Both render `cornell_box()` / `mi.cornell_box()` at `--size`² with a box pixel filter and the
NEE + MIS path tracer (max_depth 8, Russian roulette from depth 5: Mitsuba's `path` with its
defaults). Reported, all in one process:

- jaxmc: first-pass time (compilation included) and paths/s of the later passes, for
  independent, padded-stratified and Sobol'-Owen points; per-pixel RMSE against the 8192-spp
  Mitsuba reference at `--spp`;
- Mitsuba (`--variants`, default `scalar_rgb`; `llvm_ad_rgb` aborts the process inside LLVM code
  generation on this machine, so it is opt-in): warm-up time, paths/s, RMSE at the same spp with
  the box filter;
- ratios: jaxmc / Mitsuba paths/s, and the RMSE each reaches in the *same wall time* (RMSE x
  sqrt(time), i.e. extrapolated with the 1/sqrt(N) law from the measured spp).

The reference is Mitsuba's 8192-spp image (`--reference`, default the team's shared
`cornell_box_ref.npy`; the library itself never reads it). Needs `pip install -e ".[bench]"`.

    python benchmarks/bench_cornell.py [--size 256] [--spp 64] [--variants scalar_rgb]
"""

import argparse
import json
import pathlib
import time

import jax
import numpy as np

from jaxmc import points, render

ROOT = pathlib.Path(__file__).resolve().parent.parent
DEFAULT_REFERENCE = ROOT.parent / "shared" / "data" / "cornell_box_ref.npy"


def rmse(image: np.ndarray, reference: np.ndarray) -> float:
    """Per-pixel RMSE over all pixels and channels."""
    return float(np.sqrt(np.mean((np.asarray(image, np.float64) - reference) ** 2)))


def bench_jaxmc(size: int, spp: int, sampler: str, per_pass: int, max_depth: int) -> dict:
    scene = render.cornell_box(width=size, height=size)
    point_set = {"independent": None, "stratified": points.stratified, "sobol": points.sobol}
    passes: list[float] = []
    start = time.perf_counter()
    image = render.render_path(
        scene, spp, key=jax.random.key(7), max_depth=max_depth, rr="mitsuba", rr_depth=5,
        points=point_set[sampler], samples_per_pass=per_pass,
        on_pass=lambda index, seconds: passes.append(seconds),
    )  # fmt: skip
    mean = np.asarray(jax.block_until_ready(image.mean), np.float64)
    total = time.perf_counter() - start
    later = passes[1:] or passes
    rate = size * size * per_pass * len(later) / sum(later)
    return {
        "image": mean,
        "first_pass_seconds": passes[0],
        "paths_per_second": rate,
        "seconds_per_spp": 1.0 / (rate / (size * size)),
        "total_seconds": total,
    }


def bench_mitsuba(variant: str, size: int, spp: int, max_depth: int) -> dict:
    import mitsuba as mi

    mi.set_variant(variant)
    scene = mi.cornell_box()
    scene["integrator"] = {"type": "path", "max_depth": max_depth, "rr_depth": 5}
    scene["sensor"]["film"]["width"] = size
    scene["sensor"]["film"]["height"] = size
    scene["sensor"]["film"]["rfilter"] = {"type": "box"}
    scene["sensor"]["sampler"] = {"type": "independent", "sample_count": spp}
    loaded = mi.load_dict(scene)
    start = time.perf_counter()
    np.asarray(mi.render(loaded, spp=spp, seed=1000))
    warmup = time.perf_counter() - start
    seconds, image = [], None
    for seed in range(3):
        start = time.perf_counter()
        image = np.asarray(mi.render(loaded, spp=spp, seed=seed), np.float64)[..., :3]
        seconds.append(time.perf_counter() - start)
    median = float(np.median(seconds))
    return {
        "image": image,
        "first_pass_seconds": warmup,
        "paths_per_second": size * size * spp / median,
        "seconds_per_spp": median / spp,
        "version": mi.__version__,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--samples-per-pass", type=int, default=16)
    parser.add_argument("--max-depth", type=int, default=8)
    parser.add_argument("--samplers", nargs="+", default=["independent", "stratified", "sobol"])
    parser.add_argument("--variants", nargs="*", default=["scalar_rgb"])
    parser.add_argument("--reference", type=pathlib.Path, default=DEFAULT_REFERENCE)
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write the numbers")
    arguments = parser.parse_args()
    reference = np.load(arguments.reference).astype(np.float64)
    if reference.shape[0] != arguments.size:
        factor = reference.shape[0] // arguments.size
        reference = reference.reshape(arguments.size, factor, arguments.size, factor, 3).mean(
            axis=(1, 3)
        )  # a box-filtered image at the lower resolution
    rows = {}
    for sampler in arguments.samplers:
        result = bench_jaxmc(
            arguments.size, arguments.spp, sampler, arguments.samples_per_pass,
            arguments.max_depth,
        )  # fmt: skip
        rows[f"jaxmc {sampler}"] = result
    for variant in arguments.variants:
        try:
            rows[f"mitsuba {variant}"] = bench_mitsuba(
                variant, arguments.size, arguments.spp, arguments.max_depth
            )
        except Exception as error:  # a variant that does not load here is reported, not fatal
            print(f"mitsuba {variant}: not available ({type(error).__name__}: {error})")
    print(
        f"Cornell box {arguments.size}x{arguments.size}, {arguments.spp} spp, max_depth "
        f"{arguments.max_depth}, rr_depth 5, box filter; jax {jax.__version__}"
    )
    header = (
        f"{'renderer':24s} {'first call s':>12s} {'M paths/s':>10s} {'RMSE':>9s} "
        f"{'RMSE*sqrt(t)':>13s} {'mean R':>8s}"
    )
    print(header)
    summary = {}
    for name, row in rows.items():
        error = rmse(row["image"], reference)
        seconds = row["seconds_per_spp"] * arguments.spp
        row["rmse"], row["rmse_sqrt_time"] = error, error * np.sqrt(seconds)
        print(
            f"{name:24s} {row['first_pass_seconds']:12.2f} {row['paths_per_second'] / 1e6:10.3f} "
            f"{error:9.5f} {row['rmse_sqrt_time']:13.5f} {row['image'][..., 0].mean():8.5f}"
        )
        summary[name] = {k: v for k, v in row.items() if k != "image"}
    baselines = [name for name in rows if name.startswith("mitsuba")]
    for baseline in baselines:
        for name in rows:
            if name.startswith("jaxmc"):
                speed = rows[name]["paths_per_second"] / rows[baseline]["paths_per_second"]
                # Equal-time RMSE ratio: RMSE scales as 1/sqrt(spp), so at equal time it is the
                # ratio of RMSE * sqrt(time per image).
                equal_time = rows[name]["rmse_sqrt_time"] / rows[baseline]["rmse_sqrt_time"]
                equal_spp = rows[name]["rmse"] / rows[baseline]["rmse"]
                print(
                    f"{name} / {baseline}: paths/s x{speed:.3f}, equal-time RMSE "
                    f"x{equal_time:.2f}, equal-spp RMSE x{equal_spp:.3f}"
                )
    if arguments.json:
        arguments.json.write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
