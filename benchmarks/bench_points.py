"""Throughput of jaxmc.points against its baselines, in one process.

(a) uniform numbers per second: `points.independent` vs `jax.random.uniform` (threefry and rbg
    keys) vs NumPy's `Generator.random(dtype=float32)`;
(b) scrambled Sobol' points per second (d=5, 2**20): `points.sobol` (Owen) vs
    `scipy.stats.qmc.Sobol(5, scramble=True).random(2**20)` (LMS + digital shift, SciPy's default
    scrambling; a fresh randomisation each time, so its set-up is timed too);
(c) small counts: Owen-scrambled Sobol' points (d=5 and d=20, 2**10 ... 2**16, float32 and
    float64) against SciPy's `Sobol(d, scramble=True).random(n)` including its construction.

The first call (compile + run) is reported apart from the run time: the median of repeats, each
ended by `block_until_ready`, interleaved across methods so that load from other processes on a
shared machine hits all of them alike.

    python benchmarks/bench_points.py
"""

import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats

from jaxmc import points

REPEATS = 15


def measure_all(methods):
    """[(name, first-call seconds, median run seconds)] for zero-argument callables."""
    first = {}
    for name, function in methods.items():
        begin = time.perf_counter()
        jax.block_until_ready(function())
        first[name] = time.perf_counter() - begin
    runs = {name: [] for name in methods}
    for _ in range(REPEATS):
        for name, function in methods.items():
            begin = time.perf_counter()
            jax.block_until_ready(function())
            runs[name].append(time.perf_counter() - begin)
    return [(name, first[name], statistics.median(runs[name])) for name in methods]


def report(title, rows, count, baseline):
    print(f"\n{title}")
    print(f"{'method':<44}{'first call [s]':>15}{'run [s]':>11}{'M/s':>9}{'ratio':>8}")
    base = {name: run for name, _, run in rows}[baseline]
    for name, first, run in rows:
        print(f"{name:<44}{first:>15.4f}{run:>11.5f}{count / run / 1e6:>9.1f}{base / run:>8.2f}")


def uniform_numbers(num_points=2**20, dimension=8):
    shape = (num_points, dimension)
    jax_uniform = jax.jit(lambda key: jax.random.uniform(key, shape, jnp.float32))
    ours = jax.jit(lambda key: points.independent(key, num_points, dimension))
    generator = np.random.default_rng(0)
    threefry, rbg = jax.random.key(0), jax.random.key(0, impl="rbg")
    rows = measure_all(
        {
            "jax.random.uniform (threefry)": lambda: jax_uniform(threefry),
            "jax.random.uniform (rbg)": lambda: jax_uniform(rbg),
            "numpy Generator.random(float32)": lambda: generator.random(shape, dtype=np.float32),
            "jaxmc.points.independent": lambda: ours(threefry),
        }
    )
    title = f"(a) uniform float32 numbers, {num_points} x {dimension} (M numbers/s)"
    report(title, rows, num_points * dimension, "jax.random.uniform (threefry)")


def scrambled_sobol(num_points=2**20, dimension=5):
    owen = jax.jit(lambda key: points.sobol(key, num_points, dimension, scramble="owen"))
    shift = jax.jit(lambda key: points.sobol(key, num_points, dimension, scramble="shift"))
    seeds = iter(range(10**6))
    key = jax.random.key(0)

    def scipy_sobol():
        engine = scipy.stats.qmc.Sobol(dimension, scramble=True, seed=next(seeds))
        return engine.random(num_points)

    owen64 = jax.jit(
        lambda key: points.sobol(key, num_points, dimension, scramble="owen", dtype=jnp.float64)
    )

    def owen_float64():
        with jax.enable_x64(True):
            return owen64(key)

    rows = measure_all(
        {
            "scipy Sobol(scramble=True).random (float64)": scipy_sobol,
            "jaxmc.points.sobol owen (float32)": lambda: owen(key),
            "jaxmc.points.sobol shift (float32)": lambda: shift(key),
            "jaxmc.points.sobol owen (float64)": owen_float64,
        }
    )
    title = f"(b) scrambled Sobol' points, {num_points} x {dimension} (M points/s)"
    report(title, rows, num_points, "scipy Sobol(scramble=True).random (float64)")


def small_sobol(dimensions=(5, 20), exponents=(10, 12, 14, 16)):
    key = jax.random.key(0)
    seeds = iter(range(10**6))
    print("\n(c) Owen-scrambled Sobol' points at small counts (run times in microseconds)")
    print(f"{'n':>8}{'d':>4}{'scipy':>10}{'float32':>10}{'ratio':>7}{'float64':>10}{'ratio':>7}")
    for dimension in dimensions:
        for exponent in exponents:
            num_points = 2**exponent
            owen32 = jax.jit(lambda key: points.sobol(key, num_points, dimension))
            with jax.enable_x64(True):
                owen64 = jax.jit(
                    lambda key: points.sobol(key, num_points, dimension, dtype=jnp.float64)
                )

            def owen_float64():
                with jax.enable_x64(True):
                    return owen64(key)

            def scipy_sobol():
                engine = scipy.stats.qmc.Sobol(dimension, scramble=True, seed=next(seeds))
                return engine.random(num_points)

            rows = measure_all(
                {"scipy": scipy_sobol, "f32": lambda: owen32(key), "f64": owen_float64}
            )
            run = {name: seconds * 1e6 for name, _, seconds in rows}
            print(
                f"{num_points:>8}{dimension:>4}{run['scipy']:>10.1f}{run['f32']:>10.1f}"
                f"{run['scipy'] / run['f32']:>7.2f}{run['f64']:>10.1f}"
                f"{run['scipy'] / run['f64']:>7.2f}"
            )


if __name__ == "__main__":
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}, scipy {scipy.__version__}")
    uniform_numbers()
    scrambled_sobol()
    small_sobol()
