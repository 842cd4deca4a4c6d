"""Direct lighting of Mitsuba's Cornell box: light sampling, BRDF sampling and MIS side by side.

Renders `render.cornell_box()` (256 x 256, as Mitsuba renders it) with `render_direct` for the
three strategies at the same samples per pixel, saves them side by side (`cornell_direct.png`),
their per-pixel standard errors (`cornell_direct_standard_error.png`) and the MIS image as
linear PFM + sRGB PNG + standard-error PFM (`cornell_direct_mis*`), and prints, per strategy,
the run time without compilation, the mean per-pixel standard error and the efficiency
1 / (mean variance x time) relative to light sampling. Usage:

    python examples/cornell_direct.py [--fast] [--spp 16] [--out DIR]
"""

import argparse
import time
from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

import jaxmc  # noqa: E402
from jaxmc import render  # noqa: E402

STRATEGIES = (("light", "balance"), ("brdf", "balance"), ("mis", "power"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="small image (smoke run)")
    parser.add_argument("--spp", type=int, default=16, help="samples per pixel (>= 2)")
    parser.add_argument("--out", default="docs/figures", help="folder for the figures")
    arguments = parser.parse_args()
    size = 32 if arguments.fast else 256
    scene = render.cornell_box(width=size, height=size)
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"Cornell box {size}x{size}, {arguments.spp} spp, direct lighting")
    rows, estimates = [], {}
    for index, (strategy, heuristic) in enumerate(STRATEGIES):
        options = dict(strategy=strategy, heuristic=heuristic)

        def run(seed, options=options):
            estimate = render.render_direct(
                scene, arguments.spp, key=jax.random.key(seed), **options
            )
            return jax.block_until_ready(estimate)

        start = time.perf_counter()
        run(1000 + index)  # compiles; a different key so the timed call is not a cache hit
        first = time.perf_counter() - start
        start = time.perf_counter()
        estimate = run(index)
        seconds = time.perf_counter() - start
        mean = np.asarray(estimate.mean, np.float64)
        error = np.asarray(estimate.standard_error, np.float64)
        rows.append((strategy, heuristic, first, seconds, mean, error))
        estimates[strategy] = estimate
    reference_efficiency = None
    for strategy, heuristic, first, seconds, mean, error in rows:
        variance = float(np.mean(error**2))
        efficiency = 1.0 / (variance * seconds)
        reference_efficiency = reference_efficiency or efficiency
        label = f"{strategy} ({heuristic})" if strategy == "mis" else strategy
        print(
            f"{label:13s} first call {first:6.2f} s, run {seconds:6.2f} s; mean standard error "
            f"{float(np.mean(error)):.4g}; image mean {mean.mean(axis=(0, 1)).round(5)}; "
            f"efficiency x{efficiency / reference_efficiency:.2f} vs light sampling"
        )
    figure, axes = plt.subplots(1, 3, figsize=(12, 4.3))
    for axis, (strategy, heuristic, _, _, mean, _) in zip(axes, rows, strict=True):
        axis.imshow(render.tonemap(mean))
        axis.set_title(f"{strategy}" + (f" ({heuristic})" if strategy == "mis" else ""))
        axis.axis("off")
    figure.suptitle(f"Cornell box, direct lighting, {arguments.spp} samples per pixel")
    figure.tight_layout()
    path = out / "cornell_direct.png"
    figure.savefig(path, dpi=100)
    plt.close(figure)
    figure, axes = plt.subplots(1, 3, figsize=(12, 4.3), layout="constrained")
    luminance = [error @ np.array([0.2126, 0.7152, 0.0722]) for *_, error in rows]
    positive = np.concatenate([e[e > 0] for e in luminance])
    # Log scale: BRDF sampling's errors are ten times light sampling's, on the same colour bar.
    norm = LogNorm(vmin=float(np.quantile(positive, 0.01)), vmax=float(np.quantile(positive, 0.99)))
    for axis, (strategy, heuristic, *_), error in zip(axes, rows, luminance, strict=True):
        shown = axis.imshow(np.maximum(error, norm.vmin), cmap="magma", norm=norm)
        axis.set_title(strategy + (f" ({heuristic})" if strategy == "mis" else ""))
        axis.axis("off")
    figure.colorbar(shown, ax=list(axes), shrink=0.8)
    figure.suptitle("per-pixel standard error of the mean (luminance)")
    error_path = out / "cornell_direct_standard_error.png"
    figure.savefig(error_path, dpi=100)
    plt.close(figure)
    written = render.write_estimate_images(out / "cornell_direct_mis", estimates["mis"])
    print(f"wrote {path}, {error_path} and {', '.join(str(p) for p in written.values())}")


if __name__ == "__main__":
    # A second run loads the compiled programs from disk (JAXMC_COMPILATION_CACHE=0: off).
    jaxmc.enable_compilation_cache()
    main()
