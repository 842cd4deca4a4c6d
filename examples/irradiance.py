"""The lecture's efficiency table for irradiance estimators: small vs large lights.

For a rectangle light and a sphere light, each small and large, seen from a point on the
ground (normal +z), the four estimators of `jaxmc.render` (uniform hemisphere, cosine, light
area, light solid angle) are run with the same uniforms. For each we report the variance of one
sample, the time per sample (jitted program, compilation apart, median of interleaved repeats)
and the efficiency 1 / (variance * time), and the analytic irradiance as a check.

Run:  python examples/irradiance.py [--fast] [--out DIR]   (figures go to DIR, default
docs/figures; the script prints where).
"""

import argparse
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxmc  # noqa: E402
from jaxmc._render._emitters import AreaEmitters, RectangleLights, SphereLights
from jaxmc._render._irradiance import (
    METHODS,
    irradiance_contribution,
    polygon_irradiance,
    sphere_light_irradiance,
)
from jaxmc.estimators import estimate

POINT = jnp.zeros(3)
NORMAL = jnp.asarray([0.0, 0.0, 1.0])
RADIANCE = jnp.ones(3)


def _rectangle(half_width: float, height: float):
    """A square light of side 2 * half_width centred above the point, facing down."""
    origin = jnp.asarray([-half_width, half_width, height])
    edge1 = jnp.asarray([2.0 * half_width, 0.0, 0.0])
    edge2 = jnp.asarray([0.0, -2.0 * half_width, 0.0])  # cross(edge1, edge2) = -z
    emitters = AreaEmitters(
        rectangles=RectangleLights(origin[None], edge1[None], edge2[None], RADIANCE[None])
    )
    vertices = jnp.stack([origin, origin + edge1, origin + edge1 + edge2, origin + edge2])
    return emitters, float(polygon_irradiance(POINT, NORMAL, vertices, RADIANCE)[0])


def _sphere(radius: float, distance: float):
    center = jnp.asarray([0.0, 0.0, distance])
    emitters = AreaEmitters(
        spheres=SphereLights(center[None], jnp.asarray([radius]), RADIANCE[None])
    )
    return emitters, float(sphere_light_irradiance(RADIANCE, radius, distance)[0])


SCENES = {
    "small rectangle (0.2 x 0.2 at h = 2)": lambda: _rectangle(0.1, 2.0),
    "large rectangle (8 x 8 at h = 1)": lambda: _rectangle(4.0, 1.0),
    "small sphere (r = 0.05 at d = 3)": lambda: _sphere(0.05, 3.0),
    "large sphere (r = 2 at d = 2.5)": lambda: _sphere(2.0, 2.5),
}


def _program(method):
    """A jitted estimate of E by `method`; the emitters are an argument, so lights of the same
    kinds (small and large) share one compiled program."""

    @jax.jit
    def run(emitters, points):
        contribution = irradiance_contribution(POINT, NORMAL, method, emitters=emitters)
        result = estimate(contribution, points[:, : contribution.dimension])
        return result.mean[0], result.variance[0]

    return run


PROGRAMS = {method: _program(method) for method in METHODS}


def measure(num_samples: int, repeats: int, key) -> list[dict]:
    """One row per (scene, estimator): mean, reference, variance per sample, seconds per
    sample (median over `repeats` interleaved timed runs, compile excluded), efficiency."""
    points = jax.random.uniform(key, (num_samples, 3))
    rows = []
    for scene, build in SCENES.items():
        emitters, reference = build()
        results = {}
        for method, program in PROGRAMS.items():  # warm-up: compile apart
            results[method] = jax.block_until_ready(program(emitters, points))
        times = {method: [] for method in METHODS}
        for _ in range(repeats):  # interleaved so background load hits every method alike
            for method, program in PROGRAMS.items():
                start = time.perf_counter()
                jax.block_until_ready(program(emitters, points))
                times[method].append(time.perf_counter() - start)
        for method in METHODS:
            mean, variance = (float(value) for value in results[method])
            seconds = float(np.median(times[method])) / num_samples
            efficiency = 1.0 / (variance * seconds) if variance > 0 else float("inf")
            rows.append(
                dict(
                    scene=scene,
                    estimator=method,
                    mean=mean,
                    reference=reference,
                    standard_error=float(np.sqrt(variance / num_samples)),
                    variance=variance,
                    seconds_per_sample=seconds,
                    efficiency=efficiency,
                )
            )
    return rows


def table(rows: list[dict]) -> str:
    """The rows as a Markdown table."""
    lines = [
        "| light | estimator | E (estimate ± s.e.) | E exact | variance / sample "
        "| ns / sample | efficiency 1/(σ²t) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['scene']} | {row['estimator']} | {row['mean']:.5g} ± "
            f"{row['standard_error']:.2g} | {row['reference']:.5g} | {row['variance']:.3g} | "
            f"{row['seconds_per_sample'] * 1e9:.3g} | {row['efficiency']:.3g} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict], path: pathlib.Path) -> None:
    """Bars of variance per sample and of efficiency, per light and estimator (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(dict.fromkeys(row["scene"] for row in rows))
    figure, axes = plt.subplots(1, 2, figsize=(13, 4.8))
    width = 0.8 / len(METHODS)
    positions = np.arange(len(scenes))
    for panel, (key, label) in zip(
        axes, [("variance", "variance per sample"), ("efficiency", "efficiency 1/(σ² t) [1/s]")]
    ):
        for offset, method in enumerate(METHODS):
            values = [
                next(r[key] for r in rows if r["scene"] == scene and r["estimator"] == method)
                for scene in scenes
            ]
            # A zero-variance estimator has no finite bar on a log axis; draw it at the top.
            values = [v if np.isfinite(v) and v > 0 else np.nan for v in values]
            panel.bar(positions + (offset - 1.5) * width, values, width, label=method)
        panel.set_yscale("log")
        panel.set_xticks(positions, [scene.split(" (")[0] for scene in scenes], rotation=15)
        panel.set_ylabel(label)
        panel.set_title(label.split(" [")[0] + " of one irradiance sample")
        panel.grid(axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, title="estimator", loc="lower center", ncol=len(METHODS))
    figure.suptitle("Irradiance from small and large lights: which sampling wins")
    figure.tight_layout(rect=(0.0, 0.1, 1.0, 1.0))
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="few samples (CI smoke test)")
    parser.add_argument("--out", default="docs/figures", help="folder for the figure")
    arguments = parser.parse_args(argv)
    num_samples, repeats = (2**12, 2) if arguments.fast else (2**20, 7)
    rows = measure(num_samples, repeats, jax.random.key(5))
    print(f"irradiance at a point, {num_samples} samples per estimator, device {jax.devices()[0]}")
    print(table(rows))
    out = pathlib.Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "irradiance_efficiency.png"
    plot(rows, path)
    print(f"figure saved to {path.resolve()}")
    return rows


if __name__ == "__main__":
    # A second run loads the compiled programs from disk (JAXMC_COMPILATION_CACHE=0: off).
    jaxmc.enable_compilation_cache()
    main()
