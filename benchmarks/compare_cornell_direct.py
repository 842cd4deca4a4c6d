"""Compare jaxmc's direct lighting of the Cornell box with Mitsuba 3's `direct` integrator.

Mitsuba renders `mi.cornell_box()` at a small resolution with a box reconstruction filter and
the `direct` integrator (one emitter and one BSDF sample, power-heuristic MIS) in several
independent passes (different seeds), which give the image mean's standard error. jaxmc renders
`cornell_box()` at the same size with `render_direct(strategy="mis", heuristic="power")`. The
script prints per-channel image means with standard errors, their difference in combined
standard errors, the per-pixel RMSE between the images and timings, saves a figure
(jaxmc | Mitsuba | difference) and writes the reference numbers to
`tests/data/cornell_direct_mitsuba.json` (and a float16 reference image when small).

Usage: python benchmarks/compare_cornell_direct.py [--size 32] [--spp 1024] [--passes 64]
       [--jaxmc-spp 1024] [--variant scalar_rgb] [--no-save]
Needs the `bench` extra (mitsuba).
"""

import argparse
import json
import pathlib
import time

import jax
import numpy as np

from jaxmc import render

ROOT = pathlib.Path(__file__).resolve().parent.parent
REFERENCE_JSON = ROOT / "tests" / "data" / "cornell_direct_mitsuba.json"
REFERENCE_IMAGE = ROOT / "tests" / "data" / "cornell_direct_mitsuba.npy"
FIGURE = ROOT / "docs" / "figures" / "cornell_direct_vs_mitsuba.png"


def _mitsuba_scene(mi, size: int, spp: int):
    scene = mi.cornell_box()
    scene["integrator"] = {"type": "direct", "emitter_samples": 1, "bsdf_samples": 1}
    scene["sensor"]["film"]["width"] = size
    scene["sensor"]["film"]["height"] = size
    scene["sensor"]["film"]["rfilter"] = {"type": "box"}
    scene["sensor"]["sampler"] = {"type": "independent", "sample_count": spp}
    return mi.load_dict(scene)


def render_mitsuba(variant: str, size: int, spp: int, passes: int):
    """Mitsuba passes: `(passes, size, size, 3)` images and the seconds each pass took."""
    import mitsuba as mi

    mi.set_variant(variant)
    scene = _mitsuba_scene(mi, size, spp)
    start = time.perf_counter()
    np.asarray(mi.render(scene, spp=spp, seed=10_000))  # warm-up (LLVM kernel compilation)
    warmup = time.perf_counter() - start
    images, seconds = [], []
    for seed in range(passes):
        start = time.perf_counter()
        images.append(np.asarray(mi.render(scene, spp=spp, seed=seed), np.float64)[..., :3])
        seconds.append(time.perf_counter() - start)
    return np.stack(images), np.asarray(seconds), warmup, mi.__version__


def render_jaxmc(size: int, spp: int, heuristic: str):
    """jaxmc image `Estimate` and (first-call seconds, second-call seconds)."""
    scene = render.cornell_box(width=size, height=size)
    times = []
    estimate = None
    for seed in (1, 0):
        start = time.perf_counter()
        estimate = render.render_direct(
            scene, spp, key=jax.random.key(seed), strategy="mis", heuristic=heuristic
        )
        jax.block_until_ready(estimate.mean)
        times.append(time.perf_counter() - start)
    return estimate, times


def image_mean_and_error(estimate) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel image mean `(3,)` and its standard error (pixels are independent)."""
    mean = np.asarray(estimate.mean, np.float64)
    error = np.asarray(estimate.standard_error, np.float64)
    num_pixels = mean.shape[0] * mean.shape[1]
    return mean.mean(axis=(0, 1)), np.sqrt((error**2).sum(axis=(0, 1))) / num_pixels


def save_figure(jaxmc_image: np.ndarray, mitsuba_image: np.ndarray, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def tonemap(image):
        return np.clip(image, 0.0, 1.0) ** (1 / 2.2)

    difference = (jaxmc_image - mitsuba_image).mean(axis=-1)
    limit = float(np.percentile(np.abs(difference), 99)) or 1.0
    figure, axes = plt.subplots(1, 3, figsize=(11, 3.8))
    axes[0].imshow(tonemap(jaxmc_image), interpolation="nearest")
    axes[0].set_title("jaxmc render_direct (MIS, power)")
    axes[1].imshow(tonemap(mitsuba_image), interpolation="nearest")
    axes[1].set_title("Mitsuba 3 direct")
    shown = axes[2].imshow(difference, cmap="RdBu_r", vmin=-limit, vmax=limit)
    axes[2].set_title("jaxmc − Mitsuba (grey mean)")
    figure.colorbar(shown, ax=axes[2], fraction=0.046)
    for axis in axes:
        axis.set_axis_off()
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=32)
    parser.add_argument("--spp", type=int, default=1024, help="Mitsuba spp per pass")
    parser.add_argument("--passes", type=int, default=64)
    parser.add_argument("--jaxmc-spp", type=int, default=1024)
    parser.add_argument("--heuristic", default="power", choices=["power", "balance"])
    parser.add_argument("--variant", default="scalar_rgb")
    parser.add_argument("--no-save", action="store_true", help="do not write JSON/NPY/figure")
    args = parser.parse_args()

    images, pass_seconds, warmup, version = render_mitsuba(
        args.variant, args.size, args.spp, args.passes
    )
    pass_means = images.mean(axis=(1, 2))  # (passes, 3)
    mitsuba_mean = pass_means.mean(axis=0)
    mitsuba_error = pass_means.std(axis=0, ddof=1) / np.sqrt(args.passes)
    mitsuba_image = images.mean(axis=0)

    estimate, jaxmc_seconds = render_jaxmc(args.size, args.jaxmc_spp, args.heuristic)
    jaxmc_mean, jaxmc_error = image_mean_and_error(estimate)
    jaxmc_image = np.asarray(estimate.mean, np.float64)

    combined = np.sqrt(jaxmc_error**2 + mitsuba_error**2)
    rmse = float(np.sqrt(((jaxmc_image - mitsuba_image) ** 2).mean()))
    # Expected RMSE from noise alone: per-pixel variances of both images.
    mitsuba_pixel_var = images.var(axis=0, ddof=1) / args.passes
    jaxmc_pixel_var = np.asarray(estimate.standard_error, np.float64) ** 2
    noise_rmse = float(np.sqrt((mitsuba_pixel_var + jaxmc_pixel_var).mean()))

    print(
        f"Mitsuba {version} {args.variant}: {args.size}x{args.size}, {args.passes} passes x "
        f"{args.spp} spp; warm-up {warmup:.2f} s, pass {pass_seconds.mean():.2f} s "
        f"(total {pass_seconds.sum():.2f} s)"
    )
    print(
        f"jaxmc: {args.jaxmc_spp} spp, heuristic={args.heuristic}; first call (with compile) "
        f"{jaxmc_seconds[0]:.2f} s, second call {jaxmc_seconds[1]:.2f} s"
    )
    for channel, name in enumerate("RGB"):
        print(
            f"  {name}: jaxmc {jaxmc_mean[channel]:.6f} ± {jaxmc_error[channel]:.6f}   "
            f"Mitsuba {mitsuba_mean[channel]:.6f} ± {mitsuba_error[channel]:.6f}   "
            f"difference {(jaxmc_mean[channel] - mitsuba_mean[channel]) / combined[channel]:+.2f}"
            " σ"
        )
    print(f"  per-pixel RMSE {rmse:.5f} (noise alone predicts {noise_rmse:.5f})")

    if args.no_save:
        return
    REFERENCE_JSON.parent.mkdir(parents=True, exist_ok=True)
    reference = {
        "note": "Mitsuba 3 `direct` integrator (emitter_samples=1, bsdf_samples=1, box rfilter) "
        "on mi.cornell_box() at width = height = size; written by "
        "benchmarks/compare_cornell_direct.py. Mean over all pixels per RGB channel; "
        "standard_error from the spread of the independent passes' image means.",
        "mitsuba_version": version,
        "variant": args.variant,
        "width": args.size,
        "height": args.size,
        "spp_per_pass": args.spp,
        "passes": args.passes,
        "mean": [float(x) for x in mitsuba_mean],
        "standard_error": [float(x) for x in mitsuba_error],
    }
    image16 = mitsuba_image.astype(np.float16)
    if image16.nbytes < 100_000:
        np.save(REFERENCE_IMAGE, image16)
        reference["image"] = REFERENCE_IMAGE.name
    REFERENCE_JSON.write_text(json.dumps(reference, indent=2) + "\n")
    save_figure(jaxmc_image, mitsuba_image, FIGURE)
    print(f"wrote {REFERENCE_JSON.relative_to(ROOT)}, {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
