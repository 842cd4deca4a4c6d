"""Path-traced Cornell box, and the error of three point sets against Mitsuba's reference.

1. Renders `render.cornell_box()` with the NEE + MIS path tracer (max_depth 8, Russian roulette
   from depth 5, as Mitsuba's `path`) with Sobol'-Owen points and saves `cornell_path.png`
   (image | per-pixel standard error) and `cornell_path_sobol.png/.pfm/_standard_error.pfm`.
2. At 32 x 32 it measures the per-pixel RMSE against Mitsuba's 8192-spp reference (the 32 x 32
   box-filtered block means stored in tests/data) for independent, padded-stratified and
   Sobol'-Owen points at 4 ... 256 spp, prints the table with run times and saves
   `cornell_path_convergence.png` (RMSE against spp and against seconds).

    python examples/cornell_path.py [--fast] [--spp 64] [--size 256] [--out DIR]
"""

import argparse
import json
import time
from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

import jaxmc  # noqa: E402
from jaxmc import points, render  # noqa: E402

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"
SAMPLERS = {
    "independent": points.independent,
    "stratified": points.stratified,
    "sobol": points.sobol,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="small images, few spp (smoke run)")
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--out", default="docs/figures", help="folder for the figures")
    arguments = parser.parse_args()
    size, spp = (32, 16) if arguments.fast else (arguments.size, arguments.spp)
    budgets = (4, 8) if arguments.fast else (4, 16, 64, 256)
    # In the fast run the main render shares the 32 x 32, 4-spp-pass program of the study.
    per_pass = 4 if arguments.fast else min(spp, 16)
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)

    scene = render.cornell_box(width=size, height=size)
    passes = []
    start = time.perf_counter()
    image = render.render_path(
        scene, spp, key=jax.random.key(0), points=points.sobol, samples_per_pass=per_pass,
        on_pass=lambda index, seconds: passes.append(seconds),
    )  # fmt: skip
    mean = np.asarray(jax.block_until_ready(image.mean), np.float64)
    seconds = time.perf_counter() - start
    error = np.asarray(image.standard_error, np.float64)
    rate = size * size * per_pass * max(len(passes) - 1, 1) / max(sum(passes[1:]), 1e-9)
    print(
        f"Cornell box {size}x{size}, {spp} spp, Sobol'-Owen: {seconds:.2f} s "
        f"(first pass {passes[0]:.2f} s with compilation; {rate / 1e6:.3f} M paths/s after it), "
        f"image mean {mean.mean(axis=(0, 1)).round(5)}"
    )
    figure, axes = plt.subplots(1, 2, figsize=(9, 4.4), layout="constrained")
    axes[0].imshow(render.tonemap(mean))
    axes[0].set_title(f"path tracing, {spp} spp (Sobol'-Owen)")
    luminance = error @ np.array([0.2126, 0.7152, 0.0722])
    positive = luminance[luminance > 0]
    norm = LogNorm(float(np.quantile(positive, 0.01)), float(np.quantile(positive, 0.99)))
    shown = axes[1].imshow(np.maximum(luminance, norm.vmin), cmap="magma", norm=norm)
    axes[1].set_title("per-pixel standard error (luminance)")
    figure.colorbar(shown, ax=axes[1], shrink=0.8)
    for axis in axes:
        axis.axis("off")
    figure_path = out / "cornell_path.png"
    figure.savefig(figure_path, dpi=100)
    plt.close(figure)
    written = render.write_estimate_images(out / "cornell_path_sobol", image)

    reference_info = json.loads((DATA / "cornell_path_mitsuba.json").read_text())
    reference = np.load(DATA / reference_info["image_32"]).astype(np.float64)
    small = render.cornell_box(width=32, height=32)
    results = {}
    print(f"\nper-pixel RMSE against Mitsuba's {reference_info['spp']}-spp reference at 32x32")
    print(f"{'points':12s}" + "".join(f"{b:>10d} spp" for b in budgets) + "   seconds")
    # The fast (smoke) run keeps one point set: its programs are most of its time.
    samplers = {"sobol": points.sobol} if arguments.fast else SAMPLERS
    for name, point_set in samplers.items():
        rows = []
        # Compile the 4-spp pass (every budget reuses it) and `combine` (two passes), so the
        # times below are run times.
        warm = render.render_path(
            small, 8, key=jax.random.key(99), points=point_set, samples_per_pass=4
        )
        jax.block_until_ready(warm.mean)
        for budget in budgets:
            start = time.perf_counter()
            estimate = render.render_path(
                small, budget, key=jax.random.key(1), points=point_set, samples_per_pass=4
            )
            picture = np.asarray(jax.block_until_ready(estimate.mean), np.float64)
            elapsed = time.perf_counter() - start
            rows.append((budget, float(np.sqrt(np.mean((picture - reference) ** 2))), elapsed))
        results[name] = rows
        print(
            f"{name:12s}" + "".join(f"{r:14.5f}" for _, r, _ in rows)
            + "   " + " ".join(f"{t:.2f}" for *_, t in rows)
        )  # fmt: skip
    figure, axes = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    for name, rows in results.items():
        budget, error_values, times = (np.asarray(column) for column in zip(*rows, strict=True))
        axes[0].loglog(budget, error_values, "o-", label=name)
        axes[1].loglog(times, error_values, "o-", label=name)
    guide = np.asarray(budgets, float)
    first = next(iter(results.values()))[0][1]
    axes[0].loglog(guide, first * np.sqrt(guide[0] / guide), "k:", label="N^-1/2")
    axes[0].set_xlabel("samples per pixel")
    axes[1].set_xlabel("seconds (after compilation)")
    for axis in axes:
        axis.set_ylabel("per-pixel RMSE vs Mitsuba 8192 spp")
        axis.legend()
        axis.grid(True, which="both", alpha=0.3)
    convergence_path = out / "cornell_path_convergence.png"
    figure.savefig(convergence_path, dpi=100)
    plt.close(figure)
    print(f"wrote {figure_path}, {convergence_path}, {', '.join(map(str, written.values()))}")


if __name__ == "__main__":
    # A second run loads the compiled programs from disk (JAXMC_COMPILATION_CACHE=0: off).
    jaxmc.enable_compilation_cache()
    main()
