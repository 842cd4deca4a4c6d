"""jaxmc's path tracer against Mitsuba 3 (LLVM variant, every sampler) on the Cornell box.

Both render `cornell_box()` / `mi.cornell_box()` at `--size`² with a box pixel filter and the
NEE + MIS path tracer (max_depth 8, Russian roulette from depth 5: Mitsuba's `path` with its
defaults). Reported, all in one process, against Mitsuba's 8192-spp reference image:

- jaxmc, for independent, padded-stratified and Sobol'-Owen points: first-pass time
  (compilation included), paths/s of the later passes, per-pixel RMSE at `--spp`;
- Mitsuba (`--variants`, default `llvm_ad_rgb`), for each of its samplers (`--mitsuba-samplers`,
  default independent, stratified, multijitter, ldsampler): warm-up time (the first render, JIT
  compilation included), paths/s of the fastest of `--repeats` renders with different seeds,
  and the mean RMSE of those renders at the same spp;
- for every row RMSE x sqrt(t), the error at equal time (RMSE scales as 1/sqrt(spp), so at equal
  time it is RMSE x sqrt(seconds per image); lower is better);
- a summary against the first variant: jaxmc / Mitsuba paths/s (each jaxmc sampler against
  Mitsuba's independent sampler), the equal-time RMSE of jaxmc's best sampler over Mitsuba's best,
  and jaxmc's best equal-spp RMSE over Mitsuba multijitter's.

Mitsuba's LLVM variants need LLVM's shared library (libLLVM 19; older ones abort in code
generation). The script looks for it in /usr/lib and sets `DRJIT_LIBLLVM_PATH` unless it is set;
without it, it says so and falls back to `scalar_rgb` (marked in the output and the JSON). To
install it: `eval "$(../shared/tools/mitsuba-llvm-env)"` (Debian's libllvm19). Stratified and
multijitter round the sample count up to a square (64 is one); the rows report the count used.

The reference is Mitsuba's 8192-spp image (`--reference`, default the team's shared
`cornell_box_ref.npy`; the library itself never reads it). Needs `pip install -e ".[bench]"`.
Writes `benchmarks/results/cornell.json` (`--json`).

    python benchmarks/bench_cornell.py [--size 256] [--spp 64] [--variants llvm_ad_rgb]
    python benchmarks/bench_cornell.py --ablate   # path regeneration on/off, interleaved
"""

import argparse
import glob
import json
import os
import pathlib
import time

import jax
import numpy as np

from jaxmc import points, render

ROOT = pathlib.Path(__file__).resolve().parent.parent
DEFAULT_REFERENCE = ROOT.parent / "shared" / "data" / "cornell_box_ref.npy"
DEFAULT_JSON = ROOT / "benchmarks" / "results" / "cornell.json"
MITSUBA_SAMPLERS = ("independent", "stratified", "multijitter", "ldsampler")
# Dr.Jit's LLVM backend works here with LLVM 19 (the libLLVM 14/15 of the base image abort the
# process inside code generation, which no `try` can catch).
LLVM_GLOBS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM-19.so*",
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.19*",
    "/usr/lib/llvm-19/lib/libLLVM*.so*",
)
LLVM_HINT = 'eval "$(../shared/tools/mitsuba-llvm-env)"  # installs Debian\'s libllvm19'


def rmse(image: np.ndarray, reference: np.ndarray) -> float:
    """Per-pixel RMSE over all pixels and channels."""
    return float(np.sqrt(np.mean((np.asarray(image, np.float64) - reference) ** 2)))


def find_libllvm() -> str | None:
    """Path of LLVM's shared library for Dr.Jit: `DRJIT_LIBLLVM_PATH` if set, else a libLLVM 19."""
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return os.environ["DRJIT_LIBLLVM_PATH"]
    for pattern in LLVM_GLOBS:
        found = sorted(glob.glob(pattern))
        if found:
            return found[0]
    return None


def resolve_variants(variants: list[str]) -> tuple[list[str], dict]:
    """The variants to run and a note on LLVM: LLVM variants fall back to `scalar_rgb` when
    libLLVM is missing. Sets `DRJIT_LIBLLVM_PATH` (before mitsuba is imported) when found."""
    wants_llvm = any(variant.startswith("llvm") for variant in variants)
    library = find_libllvm() if wants_llvm else None
    note = {"libllvm": library, "fallback": None}
    if not wants_llvm:
        return variants, note
    if library is not None:
        os.environ["DRJIT_LIBLLVM_PATH"] = library
        return variants, note
    resolved = []
    for variant in variants:
        replacement = "scalar_rgb" if variant.startswith("llvm") else variant
        if replacement not in resolved:
            resolved.append(replacement)
    note["fallback"] = (
        f"LLVM's shared library (libLLVM 19) not found, so Mitsuba's LLVM variants are "
        f"unavailable; ran {resolved} instead of {variants}. To get it: {LLVM_HINT}"
    )
    print(f"WARNING: {note['fallback']}")
    return resolved, note


def bench_jaxmc(size: int, spp: int, sampler: str, per_pass: int, max_depth: int) -> dict:
    """Render jaxmc's Cornell box once with the given point set; time the passes."""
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
    # The first pass includes compilation; the rate comes from the others. With a single pass
    # there are no others, and the rate (flagged) includes compilation.
    later = passes[1:] or passes
    rate = size * size * per_pass * len(later) / sum(later)
    if len(passes) == 1:
        print(
            f"WARNING: jaxmc {sampler}: one pass, so its paths/s include compilation; "
            "use --samples-per-pass below --spp"
        )
    return {
        "image": mean,
        "spp": spp,
        "first_pass_seconds": passes[0],
        "paths_per_second": rate,
        "seconds_per_spp": 1.0 / (rate / (size * size)),
        "total_seconds": total,
        "rate_includes_compilation": len(passes) == 1,
    }


def ablate_regeneration(size: int, per_pass: int, max_depth: int, rounds: int = 3) -> dict:
    """jaxmc's path tracer with and without path regeneration (`_film.REGENERATION`), both
    compiled first, then timed interleaved in this process (machine drift cancels); returns
    the best paths/s of each and their ratio. The images agree up to rounding (tested)."""
    from jaxmc._render import _film

    scene = render.cornell_box(width=size, height=size)
    compiled = {}
    for regeneration in (True, False):
        _film.REGENERATION = regeneration

        def render_pass(key):
            return render.render_path(
                scene, per_pass, key=key, max_depth=max_depth, rr="mitsuba", rr_depth=5,
                samples_per_pass=per_pass,
            ).mean  # fmt: skip

        compiled[regeneration] = jax.jit(render_pass).lower(jax.random.key(0)).compile()
    _film.REGENERATION = True
    best = {regeneration: float("inf") for regeneration in compiled}
    for index in range(rounds):
        for regeneration, function in compiled.items():
            start = time.perf_counter()
            jax.block_until_ready(function(jax.random.key(index + 1)))
            best[regeneration] = min(best[regeneration], time.perf_counter() - start)
    rates = {key: size * size * per_pass / seconds for key, seconds in best.items()}
    return {
        "regeneration_paths_per_second": rates[True],
        "per_pixel_paths_per_second": rates[False],
        "ratio": rates[True] / rates[False],
    }


def bench_mitsuba(
    variant: str,
    sampler: str,
    size: int,
    spp: int,
    max_depth: int,
    repeats: int,
    reference: np.ndarray,
) -> dict:
    """Render `mi.cornell_box()` with one variant and sampler: a warm-up, then `repeats` timed
    renders with different seeds (fastest for paths/s, mean RMSE over them)."""
    import mitsuba as mi

    mi.set_variant(variant)
    scene = mi.cornell_box()
    scene["integrator"] = {"type": "path", "max_depth": max_depth, "rr_depth": 5}
    scene["sensor"]["film"]["width"] = size
    scene["sensor"]["film"]["height"] = size
    scene["sensor"]["film"]["rfilter"] = {"type": "box"}
    scene["sensor"]["sampler"] = {"type": sampler, "sample_count": spp}
    loaded = mi.load_dict(scene)
    # Stratified and multijitter round the count up to a square, ldsampler to a power of two.
    used_spp = int(loaded.sensors()[0].sampler().sample_count())
    start = time.perf_counter()
    np.asarray(mi.render(loaded, seed=1000))  # np.asarray waits for the LLVM kernels
    warmup = time.perf_counter() - start
    seconds, errors = [], []
    for seed in range(repeats):
        start = time.perf_counter()
        image = np.asarray(mi.render(loaded, seed=seed), np.float64)[..., :3]
        seconds.append(time.perf_counter() - start)
        errors.append(rmse(image, reference))
    best = min(seconds)
    return {
        "image": image,
        "spp": used_spp,
        "first_pass_seconds": warmup,
        "paths_per_second": size * size * used_spp / best,
        "seconds_per_spp": best / used_spp,
        "rmse_per_seed": errors,
        "version": mi.__version__,
    }


def load_reference(path: pathlib.Path, size: int) -> np.ndarray:
    """The reference image, box-downsampled to `size`² (a box-filtered pixel is an area mean)."""
    reference = np.load(path).astype(np.float64)
    if reference.shape[0] != size:
        factor = reference.shape[0] // size
        if factor * size != reference.shape[0]:
            raise ValueError(f"--size must divide the reference's {reference.shape[0]} pixels")
        reference = reference.reshape(size, factor, size, factor, 3).mean(axis=(1, 3))
    return reference


def summarize(rows: dict, variant: str) -> dict:
    """jaxmc against Mitsuba `variant`: paths/s, equal-time and equal-spp RMSE ratios."""
    jaxmc = {name: row for name, row in rows.items() if name.startswith("jaxmc")}
    mitsuba = {name: row for name, row in rows.items() if name.startswith(f"mitsuba {variant} ")}
    if not jaxmc or not mitsuba:
        return {}
    best_jaxmc = min(jaxmc, key=lambda name: jaxmc[name]["rmse_sqrt_time"])
    best_mitsuba = min(mitsuba, key=lambda name: mitsuba[name]["rmse_sqrt_time"])
    speed_baseline = f"mitsuba {variant} independent"
    if speed_baseline not in mitsuba:
        speed_baseline = best_mitsuba
    summary = {
        "variant": variant,
        "paths_per_second_ratio": {
            name: row["paths_per_second"] / mitsuba[speed_baseline]["paths_per_second"]
            for name, row in jaxmc.items()
        },
        "paths_per_second_baseline": speed_baseline,
        "best_jaxmc": best_jaxmc,
        "best_mitsuba": best_mitsuba,
        "equal_time_rmse_ratio": jaxmc[best_jaxmc]["rmse_sqrt_time"]
        / mitsuba[best_mitsuba]["rmse_sqrt_time"],
    }
    multijitter = f"mitsuba {variant} multijitter"
    if multijitter in mitsuba:
        summary["equal_spp_rmse_ratio_vs_multijitter"] = (
            jaxmc[best_jaxmc]["rmse"] / mitsuba[multijitter]["rmse"]
        )
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--samples-per-pass", type=int, default=16)
    parser.add_argument("--max-depth", type=int, default=8)
    parser.add_argument("--samplers", nargs="*", default=["independent", "stratified", "sobol"])
    parser.add_argument("--variants", nargs="*", default=["llvm_ad_rgb"])
    parser.add_argument("--mitsuba-samplers", nargs="*", default=list(MITSUBA_SAMPLERS))
    parser.add_argument("--repeats", type=int, default=3, help="timed Mitsuba renders (seeds)")
    parser.add_argument("--reference", type=pathlib.Path, default=DEFAULT_REFERENCE)
    parser.add_argument("--json", type=pathlib.Path, default=DEFAULT_JSON, help="write the numbers")
    parser.add_argument(
        "--ablate", action="store_true",
        help="only time jaxmc with and without path regeneration, interleaved (no Mitsuba)",
    )  # fmt: skip
    arguments = parser.parse_args()
    if arguments.ablate:
        result = ablate_regeneration(
            arguments.size, arguments.samples_per_pass, arguments.max_depth
        )
        print(
            f"jaxmc independent, {arguments.size}², {arguments.samples_per_pass} spp per pass: "
            f"path regeneration {result['regeneration_paths_per_second'] / 1e6:.3f} M paths/s, "
            f"per pixel {result['per_pixel_paths_per_second'] / 1e6:.3f} M paths/s, "
            f"x{result['ratio']:.2f}"
        )
        return
    reference = load_reference(arguments.reference, arguments.size)
    # Before mitsuba is first imported: Dr.Jit reads DRJIT_LIBLLVM_PATH when it loads.
    variants, llvm = resolve_variants(arguments.variants)
    rows = {}
    for sampler in arguments.samplers:
        rows[f"jaxmc {sampler}"] = bench_jaxmc(
            arguments.size, arguments.spp, sampler, arguments.samples_per_pass,
            arguments.max_depth,
        )  # fmt: skip
    for variant in variants:
        for sampler in arguments.mitsuba_samplers:
            try:
                rows[f"mitsuba {variant} {sampler}"] = bench_mitsuba(
                    variant, sampler, arguments.size, arguments.spp, arguments.max_depth,
                    arguments.repeats, reference,
                )  # fmt: skip
            except Exception as error:  # a variant that does not load here is reported, not fatal
                print(
                    f"mitsuba {variant} {sampler}: not available ({type(error).__name__}: {error})"
                )
    print(
        f"Cornell box {arguments.size}x{arguments.size}, {arguments.spp} spp, max_depth "
        f"{arguments.max_depth}, rr_depth 5, box filter; jax {jax.__version__}"
        + (f", DRJIT_LIBLLVM_PATH={llvm['libllvm']}" if llvm["libllvm"] else "")
    )
    if llvm["fallback"]:
        print(f"NOTE: {llvm['fallback']}")
    print(
        f"{'renderer':34s} {'spp':>4s} {'first call s':>12s} {'M paths/s':>10s} {'RMSE':>9s} "
        f"{'RMSE*sqrt(t)':>13s} {'mean R':>8s}"
    )
    results = {}
    for name, row in rows.items():
        if "rmse_per_seed" in row:
            error = float(np.mean(row["rmse_per_seed"]))
        else:
            error = rmse(row["image"], reference)
        seconds = row["seconds_per_spp"] * row["spp"]
        row["rmse"], row["rmse_sqrt_time"] = error, error * float(np.sqrt(seconds))
        print(
            f"{name:34s} {row['spp']:4d} {row['first_pass_seconds']:12.2f} "
            f"{row['paths_per_second'] / 1e6:10.3f} {error:9.5f} {row['rmse_sqrt_time']:13.5f} "
            f"{row['image'][..., 0].mean():8.5f}"
        )
        results[name] = {key: value for key, value in row.items() if key != "image"}
    summaries = {variant: summarize(rows, variant) for variant in variants}
    for variant, summary in summaries.items():
        if not summary:
            continue
        baseline = summary["paths_per_second_baseline"]
        for name, ratio in summary["paths_per_second_ratio"].items():
            print(f"{name} / {baseline}: paths/s x{ratio:.3f}")
        print(
            f"equal-time RMSE, best jaxmc ({summary['best_jaxmc']}) / best Mitsuba "
            f"({summary['best_mitsuba']}): x{summary['equal_time_rmse_ratio']:.2f}"
        )
        if "equal_spp_rmse_ratio_vs_multijitter" in summary:
            print(
                f"equal-spp RMSE, {summary['best_jaxmc']} / mitsuba {variant} multijitter: "
                f"x{summary['equal_spp_rmse_ratio_vs_multijitter']:.3f}"
            )
    if arguments.json:
        arguments.json.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "settings": {
                "size": arguments.size,
                "spp": arguments.spp,
                "max_depth": arguments.max_depth,
                "rr_depth": 5,
                "filter": "box",
                "requested_variants": arguments.variants,
                "variants": variants,
                "libllvm": llvm["libllvm"],
                "fallback": llvm["fallback"],
                "jax": jax.__version__,
            },
            "rows": results,
            "summary": summaries,
        }
        arguments.json.write_text(json.dumps(payload, indent=1))
        print(f"wrote {arguments.json}")


if __name__ == "__main__":
    main()
