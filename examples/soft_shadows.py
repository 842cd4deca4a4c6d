"""The lecture's soft-shadow figure: direct lighting at 1, 9 and 36 stratified samples per pixel.

Renders `render.soft_shadow_scene()` with `render_direct` (light sampling, `points.stratified`
film and light points per pixel), saves the three images side by side with titles as
`soft_shadows.png` and their per-pixel standard errors as `soft_shadows_standard_error.png`,
and prints the time and the mean standard error of each. Usage:

    python examples/soft_shadows.py [--fast] [--out DIR] [--strategy light|brdf|mis]
"""

import argparse
import time
from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxmc  # noqa: E402
from jaxmc import points, render  # noqa: E402

SAMPLES_PER_PIXEL = (1, 9, 36)
EXPOSURE = 2.0  # the ground receives about 0.03; brighten by 2 stops for display


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="small image (smoke run)")
    parser.add_argument("--out", default="docs/figures", help="folder for the figures")
    parser.add_argument("--strategy", default="light", choices=("light", "brdf", "mis"))
    arguments = parser.parse_args()
    width, height = (32, 24) if arguments.fast else (256, 192)
    scene = render.soft_shadow_scene(width=width, height=height)
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    images, errors = [], []
    print(f"soft-shadow scene {width}x{height}, strategy {arguments.strategy}, stratified points")
    for index, spp in enumerate(SAMPLES_PER_PIXEL):
        key = jax.random.key(index)
        start = time.perf_counter()
        estimate = render.render_direct(
            scene, spp, key=key, strategy=arguments.strategy, points=points.stratified
        )
        mean = np.asarray(jax.block_until_ready(estimate.mean))
        first = time.perf_counter() - start
        start = time.perf_counter()
        jax.block_until_ready(render.render_direct(
            scene, spp, key=jax.random.key(100 + index), strategy=arguments.strategy,
            points=points.stratified,
        ).mean)  # fmt: skip
        second = time.perf_counter() - start
        # One sample per pixel has no spread to estimate an error from.
        error = np.asarray(estimate.standard_error) if spp > 1 else np.full_like(mean, np.nan)
        lit = mean > 0
        mean_error = float(np.mean(error[lit])) if spp > 1 else float("nan")
        print(
            f"{spp:3d} spp: {first:6.2f} s with compilation, {second:6.2f} s without; "
            f"mean standard error over lit pixels {mean_error:.4g} (mean radiance "
            f"{float(mean.mean()):.4g})"
        )
        images.append(mean)
        errors.append(error)
    figure, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for axis, image, spp in zip(axes, images, SAMPLES_PER_PIXEL, strict=True):
        axis.imshow(render.tonemap(image, exposure=EXPOSURE))
        axis.set_title(f"{spp} stratified sample{'s' if spp > 1 else ''} per pixel")
        axis.axis("off")
    figure.tight_layout()
    path = out / "soft_shadows.png"
    figure.savefig(path, dpi=100)
    plt.close(figure)
    figure, axes = plt.subplots(1, 2, figsize=(8, 3.4))
    scale = max(float(np.nanmax(errors[1][..., 0])), 1e-12)
    for axis, error, spp in zip(axes, errors[1:], SAMPLES_PER_PIXEL[1:], strict=True):
        shown = axis.imshow(error[..., 0], cmap="magma", vmin=0.0, vmax=scale)
        axis.set_title(f"standard error, {spp} spp")
        axis.axis("off")
    figure.colorbar(shown, ax=list(axes), shrink=0.8)
    error_path = out / "soft_shadows_standard_error.png"
    figure.savefig(error_path, dpi=100)
    plt.close(figure)
    print(f"wrote {path} and {error_path}")


if __name__ == "__main__":
    # A second run loads the compiled programs from disk (JAXMC_COMPILATION_CACHE=0: off).
    jaxmc.enable_compilation_cache()
    main()
