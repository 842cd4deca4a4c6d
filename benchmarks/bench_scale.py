"""Scale-out: samples/s of `integrate` and the Cornell box render on 1 vs 2 (or more) CPU devices.

    python benchmarks/bench_scale.py [--devices 2] [--quick] [--replot]

XLA:CPU shows one device per process unless told otherwise, so the script asks for
`--devices` host devices (`--xla_force_host_platform_device_count`, before JAX starts) and
runs every case in this one process on a mesh of the first device only (the baseline) and on
a mesh of all of them, through the same code path (`mesh=`). It also runs the plain
single-device call (`mesh=None`) to show what the mesh costs. Compile time (first call minus
a warm call) is reported separately from run time (median of repeats, `block_until_ready`).

One XLA:CPU device is not one core: XLA splits large fused loops over its intra-op thread
pool, so the one-device baseline already uses every core the process may run on. To show what
the second core buys, the same cases also run in a subprocess pinned to one core
(`os.sched_setaffinity` before JAX starts, `mesh=None`): "cores" compares the devices' run
with that one-core run.

Cases: `jaxmc.integrate` of an 8-D oscillatory Genz integrand (iid points) and of the same with
16 Owen-scrambled Sobol' replicates, and `render_direct` (MIS) and `render_path` (depth 5) of
the Cornell box. Results go to benchmarks/results/scale.json and docs/figures/scale_benchmark.png.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "scale.json"
FIGURE = ROOT / "docs" / "figures" / "scale_benchmark.png"

from _timing import time_call  # noqa: E402  (sibling module; imports no JAX)


def _request_devices(count: int) -> None:
    flag = f"--xla_force_host_platform_device_count={count}"
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " " + flag).strip()


def cases(quick: bool):
    import jax
    import jax.numpy as jnp

    import jaxmc
    from jaxmc import points, render

    dimension = 8
    frequencies = jnp.linspace(0.5, 1.5, dimension)

    def oscillatory(u):
        # Genz's oscillatory family: cos(2 pi w + a . u), smooth, costs a dot and a cosine.
        return jnp.cos(0.3 + jnp.dot(frequencies.astype(u.dtype), u))

    samples = 2**22 if quick else 2**25
    size = 48 if quick else 128
    spp = 16 if quick else 64

    def integrate_case(point_set):
        def make(mesh):
            run = jax.jit(
                lambda key: jaxmc.integrate(
                    oscillatory, samples, key=key, dimension=dimension, points=point_set, mesh=mesh
                )
            )
            return lambda: run(jax.random.key(0))

        return make

    scene = render.cornell_box(width=size, height=size)

    def direct_case(mesh):
        return lambda: render.render_direct(scene, spp, key=jax.random.key(0), mesh=mesh)

    def path_case(mesh):
        return lambda: render.render_path(
            scene, spp, key=jax.random.key(0), max_depth=5, samples_per_pass=spp, mesh=mesh
        )

    pixels = size * size
    return [
        ("integrate iid (8-D)", integrate_case(None), samples),
        ("integrate Sobol x16 (8-D)", integrate_case(points.sobol), samples),
        (f"render_direct MIS {size}^2 x {spp} spp", direct_case, pixels * spp),
        (f"render_path depth 5 {size}^2 x {spp} spp", path_case, pixels * spp),
    ]


def one_core_rates(quick: bool, repeats: int) -> dict:
    """samples/s of every case in a subprocess pinned to one core (`mesh=None`)."""
    command = [sys.executable, __file__, "--one-core-worker", "--repeats", str(repeats)]
    completed = subprocess.run(
        command + (["--quick"] if quick else []), capture_output=True, text=True, check=False
    )
    lines = [line for line in completed.stdout.splitlines() if line.startswith("RATES ")]
    if completed.returncode != 0 or not lines:
        raise SystemExit(f"one-core worker failed:\n{completed.stderr[-3000:]}")
    return json.loads(lines[-1][len("RATES ") :])


def one_core_worker(quick: bool, repeats: int) -> None:
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import jaxmc  # noqa: F401

    rates = {}
    for name, make, work in cases(quick):
        compile_seconds, seconds = time_call(make(None), repeats)
        rates[name] = {
            "compile_s": compile_seconds,
            "run_s": seconds,
            "samples_per_s": work / seconds,
        }
    print("RATES " + json.dumps(rates), flush=True)


def run(devices: int, quick: bool, repeats: int) -> dict:
    import jax

    available = jax.devices()
    if len(available) < devices:
        raise SystemExit(f"asked for {devices} devices, JAX shows {len(available)}: {available}")
    print("  one-core subprocess ...", flush=True)
    single_core = one_core_rates(quick, repeats)
    meshes = {"no mesh": None, "1 device": available[:1], f"{devices} devices": available[:devices]}
    rows = []
    for name, make, work in cases(quick):
        row = {"case": name, "samples": work, "runs": {"1 core": single_core[name]}}
        print(
            f"  {name:<38} {'1 core':<10} compile {single_core[name]['compile_s']:6.2f} s  run "
            f"{single_core[name]['run_s']:7.3f} s  {single_core[name]['samples_per_s']:10.3e} "
            "samples/s",
            flush=True,
        )
        for label, mesh in meshes.items():
            compile_seconds, seconds = time_call(make(mesh), repeats)
            row["runs"][label] = {
                "compile_s": compile_seconds,
                "run_s": seconds,
                "samples_per_s": work / seconds,
            }
            print(
                f"  {name:<38} {label:<10} compile {compile_seconds:6.2f} s  run {seconds:7.3f} s"
                f"  {work / seconds:10.3e} samples/s",
                flush=True,
            )
        one = row["runs"]["1 device"]["samples_per_s"]
        row["speedup"] = row["runs"][f"{devices} devices"]["samples_per_s"] / one
        row["speedup_over_one_core"] = (
            row["runs"][f"{devices} devices"]["samples_per_s"] / single_core[name]["samples_per_s"]
        )
        row["mesh_overhead"] = row["runs"]["no mesh"]["samples_per_s"] / one
        rows.append(row)
    return {
        "devices": devices,
        "quick": quick,
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "rows": rows,
    }


def plot(results: dict, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = results["rows"]
    devices = results["devices"]
    labels = ["1 core", "no mesh", "1 device", f"{devices} devices"]
    names = {
        "1 core": "1 device, pinned to 1 core",
        "no mesh": "mesh=None (all cores)",
        "1 device": "mesh of 1 device (all cores)",
        f"{devices} devices": f"mesh of {devices} devices",
    }
    figure, axis = plt.subplots(figsize=(8.5, 4))
    positions = np.arange(len(rows))
    width = 0.2
    for offset, label in enumerate(labels):
        rates = [row["runs"][label]["samples_per_s"] for row in rows]
        axis.bar(positions + (offset - 1.5) * width, rates, width, label=names[label])
    for position, row in zip(positions, rows):
        top = max(run["samples_per_s"] for run in row["runs"].values())
        axis.text(
            position + 1.5 * width, top * 1.08,
            f"{row['speedup']:.2f}x vs 1 device\n{row['speedup_over_one_core']:.2f}x vs 1 core",
            ha="center", fontsize=7,
        )  # fmt: skip
    axis.set_xticks(positions, [row["case"] for row in rows], fontsize=8, rotation=12)
    axis.set_yscale("log")
    highest = max(run["samples_per_s"] for row in rows for run in row["runs"].values())
    axis.set_ylim(top=highest * 4)  # room for the labels above the bars
    axis.set_ylabel("samples per second")
    axis.set_title(f"1 vs {devices} CPU devices ({results['cpu_count']} cores), one process")
    axis.legend(fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--devices", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="smaller budgets")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--replot", action="store_true", help="redraw the figure from the JSON")
    parser.add_argument("--one-core-worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one_core_worker:
        one_core_worker(args.quick, args.repeats)
        return 0
    if args.replot:
        plot(json.loads(RESULTS.read_text()), FIGURE)
        return 0
    _request_devices(args.devices)
    import jaxmc  # noqa: F401  (sets its XLA flags before JAX starts)

    print(f"bench_scale: {args.devices} host devices, {os.cpu_count()} cores", flush=True)
    results = run(args.devices, args.quick, args.repeats)
    print()
    print(f"{'case':<40}{'vs 1 device':>12}{'vs 1 core':>11}{'mesh cost':>11}")
    for row in results["rows"]:
        print(
            f"{row['case']:<40}{row['speedup']:>11.2f}x{row['speedup_over_one_core']:>10.2f}x"
            f"{1 / row['mesh_overhead']:>10.2f}x"
        )
    if not args.quick:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(results, indent=2) + "\n")
        plot(results, FIGURE)
        print(f"wrote {RESULTS.relative_to(ROOT)} and {FIGURE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
