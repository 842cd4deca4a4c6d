"""Quick start: integral estimates with their errors and timings.

    python examples/quickstart.py [--samples 1048576]

1. A smooth 5-D integral (exact value 1) with iid points and with Owen-scrambled Sobol replicates.
2. Irradiance under a uniform sky (E = pi L) with uniform and cosine-weighted hemisphere sampling.
3. The lecture's 1-D comparison: midpoint and Gauss–Legendre quadrature against Monte Carlo.
Compile time is reported apart from run time.
"""

from __future__ import annotations

import argparse
import math
import time

import jax
import jax.numpy as jnp

import jaxmc
from jaxmc import distributions, points, quadrature


def timed(function, *args):
    start = time.perf_counter()
    jax.block_until_ready(function(*args))
    first = time.perf_counter() - start
    start = time.perf_counter()
    result = jax.block_until_ready(function(*args))
    run = time.perf_counter() - start
    return result, max(first - run, 0.0), run


def smooth(u):
    return jnp.prod(jnp.exp(u) / (math.e - 1.0))


def sky(direction):
    return direction[2]  # L cos(theta), L = 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples", type=int, default=2**20)
    args = parser.parse_args()
    n = args.samples
    key = jax.random.key(2026)

    print(f"1. smooth 5-D integrand, exact integral 1, {n} samples")
    runs = {
        "iid": jax.jit(lambda k: jaxmc.integrate(smooth, n, key=k, dimension=5)),
        "Sobol+Owen, 16 replicates": jax.jit(
            lambda k: jaxmc.integrate(smooth, n, key=k, dimension=5, points=points.sobol)
        ),
    }
    for name, run in runs.items():
        result, compile_s, run_s = timed(run, key)
        error = abs(float(result.mean) - 1.0)
        print(
            f"   {name:27s} {result}  |error| {error:.1e}  "
            f"compile {compile_s:.2f} s, run {run_s * 1e3:.1f} ms"
        )

    print(f"\n2. irradiance under a uniform sky, exact pi = {math.pi:.7f}, {n} samples")
    for name, distribution in (
        ("uniform hemisphere", distributions.UniformHemisphere()),
        ("cosine-weighted", distributions.CosineHemisphere()),
    ):
        run = jax.jit(lambda k, d=distribution: jaxmc.integrate(sky, n, key=k, distribution=d))
        result, compile_s, run_s = timed(run, key)
        print(f"   {name:27s} {result}  compile {compile_s:.2f} s, run {run_s * 1e3:.1f} ms")

    print("\n3. 1-D: integral of e^x on [0,1] = e - 1")
    truth = math.e - 1.0
    for count in (4, 16, 64):
        midpoint = float(quadrature.integrate_midpoint(jnp.exp, count))
        gauss = float(quadrature.integrate_gauss_legendre(jnp.exp, count))
        mc = jaxmc.integrate(lambda u: jnp.exp(u[0]), count, key=key, dimension=1)
        print(
            f"   N={count:3d}: midpoint error {abs(midpoint - truth):.1e}, Gauss-Legendre "
            f"{abs(gauss - truth):.1e}, Monte Carlo {abs(float(mc.mean) - truth):.1e} "
            f"(its standard error {float(mc.standard_error):.1e})"
        )


if __name__ == "__main__":
    # A second run loads the compiled programs from disk (JAXMC_COMPILATION_CACHE=0: off).
    jaxmc.enable_compilation_cache()
    main()
