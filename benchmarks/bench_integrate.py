"""Benchmark `jaxmc.integrate` against vectorised numpy and a hand-written `jax.jit` loop.

Integrand: irradiance under a uniform sky of radiance L = 1 at a point with normal +z, estimated
with cosine-weighted direction sampling (E = pi L). All three use float32 and the same sample count.

    python benchmarks/bench_integrate.py [--samples 1e8] [--stream 1e9]

Prints samples/s, compile time separately from run time (median of repeats, `block_until_ready`),
ratios against numpy and the framework's overhead against the hand-written loop, then streams
`--stream` float32 samples of a constant in a subprocess and reports its error and peak RSS.
"""

from __future__ import annotations

import argparse
import math
import resource
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from _timing import time_call

import jaxmc
from jaxmc import distributions, estimators, points

RADIANCE = 1.0


def sky(direction):
    return jnp.full((), RADIANCE, direction.dtype) * direction[2]  # L cos(theta)


def numpy_irradiance(num_samples, chunk=2**20, seed=0):
    rng = np.random.default_rng(seed)
    total = 0.0
    total_squares = 0.0
    done = 0
    while done < num_samples:
        n = min(chunk, num_samples - done)
        u = rng.random((n, 2), dtype=np.float32)
        sin_theta = np.sqrt(u[:, 0])
        cos_theta = np.sqrt(np.maximum(np.float32(1) - u[:, 0], np.float32(0)))
        phi = np.float32(2 * np.pi) * u[:, 1]
        x, y = sin_theta * np.cos(phi), sin_theta * np.sin(phi)  # noqa: F841 (a real renderer uses them)
        pdf = cos_theta / np.float32(np.pi)
        value = np.where(pdf > 0, np.float32(RADIANCE) * cos_theta / np.where(pdf > 0, pdf, 1), 0)
        total += float(value.sum(dtype=np.float64))
        total_squares += float((value.astype(np.float64) ** 2).sum())
        done += n
    mean = total / num_samples
    return mean, math.sqrt(max(total_squares / num_samples - mean**2, 0.0) / num_samples)


def handwritten(key, num_samples, chunk):
    """What a user writes by hand: same generator and warp, naive float32 sums, no Estimate."""
    num_chunks = num_samples // chunk
    # The fastest form we found: warp and pdf from one `sample_and_pdf` (computing the pdf from
    # the direction with a second warp call is ~10x slower here, XLA does not fuse it as well).
    cosine = distributions.CosineHemisphere()

    def body(i, sums):
        u = points.independent(key, chunk, 2, start=(i * chunk).astype(jnp.uint32))
        directions, pdf = jax.vmap(cosine.sample_and_pdf)(u)
        values = jnp.where(pdf > 0, jax.vmap(sky)(directions) / jnp.where(pdf > 0, pdf, 1.0), 0.0)
        return sums[0] + values.sum(), sums[1] + (values * values).sum()

    total, squares = jax.lax.fori_loop(0, num_chunks, body, (jnp.float32(0), jnp.float32(0)))
    return total / num_samples, squares


def stream_constant(num_samples: int) -> None:
    key = jax.random.key(1)
    run = jax.jit(
        lambda k: jaxmc.integrate(
            lambda u: jnp.full((), 0.3, u.dtype), num_samples, key=k, dimension=1, chunk_size=2**18
        )
    )
    start = time.perf_counter()
    result = jax.block_until_ready(run(key))
    seconds = time.perf_counter() - start
    truth = float(np.float32(0.3))
    relative = abs(float(result.mean) - truth) / truth
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"stream {num_samples:.3g} float32 samples of a constant: relative error {relative:.2e} "
        f"(target <= 1e-6), count {float(result.count):.6g}, {seconds:.1f} s incl. compile, "
        f"peak RSS {rss_mb:.0f} MB (target < 1024 MB)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples", type=float, default=1e8)
    parser.add_argument("--stream", type=float, default=1e9)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--stream-child", type=float, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.stream_child is not None:
        stream_constant(int(args.stream_child))
        return

    num_samples = int(args.samples)
    chunk = 2**18
    num_samples -= num_samples % chunk
    key = jax.random.key(0)
    print(
        f"jax {jax.__version__} on {jax.devices()[0].platform}; {num_samples:.3g} samples, float32"
    )

    framework = jax.jit(
        lambda k: jaxmc.integrate(
            sky,
            num_samples,
            key=k,
            distribution=distributions.CosineHemisphere(),
            chunk_size=chunk,
        )
    )
    manual = jax.jit(lambda k: handwritten(k, num_samples, chunk))
    compile_framework, run_framework = time_call(lambda: framework(key), args.repeats)
    compile_manual, run_manual = time_call(lambda: manual(key), args.repeats)
    start = time.perf_counter()
    numpy_mean, _ = numpy_irradiance(num_samples)
    run_numpy = time.perf_counter() - start
    result: estimators.Estimate = framework(key)

    rows = [
        ("jaxmc.integrate", compile_framework, run_framework),
        ("hand-written jax.jit loop", compile_manual, run_manual),
        ("numpy float32 (vectorised)", 0.0, run_numpy),
    ]
    print(f"{'method':30s} {'compile s':>10s} {'run s':>8s} {'Msamples/s':>11s}")
    for name, compile_seconds, run_seconds in rows:
        rate = num_samples / run_seconds / 1e6
        print(f"{name:30s} {compile_seconds:10.2f} {run_seconds:8.3f} {rate:11.1f}")
    print(
        f"estimate {result}  (truth pi = {math.pi:.7f}); numpy {numpy_mean:.7f}; "
        f"hand-written {float(manual(key)[0]):.7f}"
    )
    print(f"speed vs numpy: {run_numpy / run_framework:.1f}x (target >= 10x)")
    print(
        f"framework overhead vs hand-written loop: {100 * (run_framework / run_manual - 1):+.1f}% "
        "(target <= 10%)"
    )

    if args.stream > 0:
        subprocess.run([sys.executable, __file__, "--stream-child", str(args.stream)], check=True)


if __name__ == "__main__":
    main()
