"""Multi-host estimation: the same program in two processes on localhost, one result.

    python examples/multihost.py [--fast] [--processes 2]

Run without `--process-id`, the script is the launcher: it starts `--processes` copies of itself
as worker processes (each one "host" with its own CPU device), as a cluster scheduler would start
one process per host, waits for them, and checks that every process printed the same estimate
and image as a single-process run computed here. Each worker runs

    jax.distributed.initialize(coordinator_address, num_processes, process_id)
    jaxmc.integrate(..., mesh="all")         # every device of every process
    jaxmc.render.render_path(..., mesh="all")

`mesh="all"` is `jax.devices()`, which after `jax.distributed.initialize` lists the devices of
all processes: each process streams its block of the same global sample sequence, and the
per-device estimates are all-gathered, so every process holds the merged result. On CPUs the
cross-process collectives need `jax_cpu_collectives_implementation = "gloo"`; on GPU and TPU
clusters JAX picks its own. On a real cluster, run the worker part on each host with the
coordinator's address (or let `jax.distributed.initialize()` read it from SLURM / Open MPI).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time

import jaxmc  # noqa: F401  (before any JAX computation: jaxmc sets XLA:CPU flags)

FULL = {"samples": 2**22, "size": 32, "spp": 16}
FAST = {"samples": 2**16, "size": 8, "spp": 4}


def integrand(u):
    import jax.numpy as jnp

    # A 4-D product of exponentials, exact integral 1 (Lebesgue measure on the unit cube).
    return jnp.prod(jnp.exp(u) / (jnp.e - 1.0))


def compute(settings: dict, mesh) -> dict:
    """The estimate and a small path-traced Cornell box, summarised as plain numbers."""
    import jax
    import numpy as np

    from jaxmc import render

    key = jax.random.key(2026)
    began = time.perf_counter()
    estimate = jaxmc.integrate(integrand, settings["samples"], key=key, dimension=4, mesh=mesh)
    jax.block_until_ready(estimate)
    integrate_seconds = time.perf_counter() - began
    scene = render.cornell_box(width=settings["size"], height=settings["size"])
    image = render.render_path(scene, settings["spp"], key=key, max_depth=3, mesh=mesh)
    mean = np.asarray(image.mean)
    return {
        "mean": float(estimate.mean),
        "standard_error": float(estimate.standard_error),
        "count": float(estimate.count),
        "integrate_seconds": integrate_seconds,
        "image_sum": float(mean.sum(dtype=np.float64)),
        "image_checksum": float((mean * np.arange(mean.size).reshape(mean.shape)).sum()),
    }


def worker(args) -> None:
    import jax

    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=args.coordinator,
        num_processes=args.processes,
        process_id=args.process_id,
    )
    settings = FAST if args.fast else FULL
    result = compute(settings, mesh="all")
    result.update(
        process=jax.process_index(),
        devices=len(jax.devices()),
        local_devices=len(jax.local_devices()),
    )
    print("RESULT " + json.dumps(result), flush=True)
    jax.distributed.shutdown()


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def launch(args) -> int:
    coordinator = f"127.0.0.1:{free_port()}"
    command = [sys.executable, os.path.abspath(__file__), "--coordinator", coordinator]
    command += ["--processes", str(args.processes)] + (["--fast"] if args.fast else [])
    workers = [
        subprocess.Popen(
            command + ["--process-id", str(index)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for index in range(args.processes)
    ]
    results = []
    for index, process in enumerate(workers):
        output, _ = process.communicate(timeout=args.timeout)
        lines = [line for line in output.splitlines() if line.startswith("RESULT ")]
        if process.returncode != 0 or not lines:
            print(output, file=sys.stderr)
            print(f"worker {index} failed (exit code {process.returncode})", file=sys.stderr)
            return 1
        results.append(json.loads(lines[-1][len("RESULT ") :]))

    single = compute(FAST if args.fast else FULL, mesh=None)
    print(f"{'run':<22}{'devices':>8}{'estimate':>12}{'std. error':>12}{'image sum':>14}")
    for result in results:
        print(
            f"{'process ' + str(result['process']):<22}{result['devices']:>8}"
            f"{result['mean']:>12.6f}{result['standard_error']:>12.2e}{result['image_sum']:>14.6f}"
        )
    print(
        f"{'one process, no mesh':<22}{1:>8}{single['mean']:>12.6f}"
        f"{single['standard_error']:>12.2e}{single['image_sum']:>14.6f}"
    )
    # Processes hold the same replicated result bit for bit (the same program on the same data).
    # Against one device the sums are reassociated (float32), and a pixel's arithmetic is the
    # same but compiled for another block shape, which may change its last bits.
    same_everywhere = all(
        result[name] == results[0][name]
        for result in results
        for name in ("mean", "standard_error", "count", "image_sum", "image_checksum")
    )
    relative = abs(results[0]["mean"] - single["mean"]) / abs(single["mean"])
    matches_single = (
        relative < 1e-5
        and results[0]["count"] == single["count"]
        and abs(results[0]["image_sum"] - single["image_sum"]) <= 1e-5 * abs(single["image_sum"])
    )
    print(f"every process holds the same result: {same_everywhere}")
    print(
        f"equal to the one-process run (estimate within {relative:.1e} relative): {matches_single}"
    )
    return 0 if same_everywhere and matches_single else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fast", action="store_true", help="small budgets (CI smoke run)")
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--process-id", type=int, default=None, help="(worker mode)")
    parser.add_argument("--coordinator", default=None, help="(worker mode) host:port")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per worker")
    args = parser.parse_args()
    if args.process_id is not None:
        worker(args)
        return 0
    return launch(args)


if __name__ == "__main__":
    sys.exit(main())
