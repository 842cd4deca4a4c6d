"""What a first call costs: trace, lower and compile time of jaxmc's programs, and the cache.

For each of about ten representative programs (integrate with iid, Sobol'-Owen, a distribution,
a tolerance and a fitted mixture; `learn.fit`; `render_direct`; `render_path` on the Cornell
box) a fresh Python process measures:

- `trace`, `lower`, `compile`: seconds of JAX's AOT stages of `jax.jit(program)` (a new
  closure, so nothing is cached);
- `first`, `second`: wall seconds of the eager call (what a research script pays), the second
  with a new closure of the same program (a loop that rebuilds its integrand);
- `bare`: trace + lower + compile of the minimal hand-written program of the same work (one
  chunk of `mean(vmap(f)(points))`), where there is one, and `ratio` = ours / bare;
- `cached_first`, `cached_second`, `cached_second_process` (columns cache1, c1 2nd, cache2):
  with JAX's persistent compilation cache on (`jaxmc.enable_compilation_cache`), the eager
  first and second call in a process that fills a fresh cache, and the first call in a second
  process that finds it filled.

Two whole scripts (`examples/quickstart.py`, `python -m jaxmc render`) are timed as commands,
with a cold and with a warm cache. Prints a table and writes JSON (`--out`). Run it alone on the
machine: other processes inflate compile times 2-4x.

    python benchmarks/bench_compile.py [--only NAME ...] [--out benchmarks/results/compile.json]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent

# Each program: setup code (defines `program(key)` and optionally `bare(key)`), run in a fresh
# process. `program` is rebuilt by `make()` each time so that no closure is reused.
PROGRAMS = {
    "integrate iid 5-D 2^20": """
def make():
    f = lambda u: jnp.prod(jnp.exp(u) / (jnp.e - 1.0))
    return lambda key: jaxmc.integrate(f, 2**20, key=key, dimension=5)
def bare(key):
    f = lambda u: jnp.prod(jnp.exp(u) / (jnp.e - 1.0))
    return jnp.mean(jax.vmap(f)(points.independent(key, 2**18, 5)))
""",
    "integrate sobol-owen 5-D 2^20": """
def make():
    f = lambda u: jnp.prod(jnp.exp(u) / (jnp.e - 1.0))
    return lambda key: jaxmc.integrate(f, 2**20, key=key, dimension=5, points=points.sobol)
def bare(key):
    f = lambda u: jnp.prod(jnp.exp(u) / (jnp.e - 1.0))
    keys = jax.random.split(key, 16)
    return jnp.mean(jax.vmap(lambda k: jnp.mean(jax.vmap(f)(points.sobol(k, 2**14, 5))))(keys))
""",
    "integrate cosine sky 2^20": """
def make():
    sky = lambda d: d[2]
    return lambda key: jaxmc.integrate(
        sky, 2**20, key=key, distribution=distributions.CosineHemisphere())
def bare(key):
    c = distributions.CosineHemisphere()
    def one(u):
        x, p = c.sample_and_pdf(u)
        return x[2] / p
    return jnp.mean(jax.vmap(one)(points.independent(key, 2**18, 2)))
""",
    "integrate rtol=1e-3 1-D": """
def make():
    return lambda key: jaxmc.integrate(lambda u: jnp.exp(u[0]), 2**24, key=key, dimension=1,
                                       rtol=1e-3)
""",
    "integrate fitted 4-D mixture 2^20": """
from jaxmc import learn
family = learn.TruncatedNormalMixture.init(jax.random.key(1), 4, 4)
model = learn.Defensive(family)
def make():
    f = lambda x: jnp.exp(-jnp.sum((x - 0.4) ** 2) / 0.02)
    return lambda key: jaxmc.integrate(f, 2**20, key=key, distribution=model)
""",
    "integrate splitting x2.5 2^18": """
from jaxmc import estimators
def make():
    c = estimators.splitting(estimators.as_contribution(lambda u: 1e20 * (1.0 + u[0]), 1), 2.5)
    return lambda key: jaxmc.integrate(c, 2**18, key=key)
""",
    "learn.fit d=4 defaults": """
from jaxmc import learn
family = learn.TruncatedNormalMixture.init(jax.random.key(1), 4, 4)
def make():
    f = lambda x: jnp.exp(-jnp.sum((x - 0.4) ** 2) / 0.02)
    return lambda key: learn.fit(f, family, key=key)
""",
    "render_direct cornell 64^2 16 spp": """
scene = render.cornell_box(width=64, height=64)
def make():
    return lambda key: render.render_direct(scene, 16, key=key)
""",
    "render_path cornell 256^2 16 spp": """
scene = render.cornell_box(width=256, height=256)
def make():
    return lambda key: render.render_path(scene, 16, key=key, max_depth=8, rr="mitsuba",
                                          rr_depth=5, samples_per_pass=16)
""",
    "render_path cornell 128^2 4 spp": """
scene = render.cornell_box(width=128, height=128)
def make():
    return lambda key: render.render_path(scene, 4, key=key)
""",
}

PRELUDE = """
import json, sys, time
t0 = time.perf_counter()
import jax, jax.numpy as jnp
import jaxmc
from jaxmc import distributions, points, render
if sys.argv[2] != "-":
    if hasattr(jaxmc, "enable_compilation_cache"):
        jaxmc.enable_compilation_cache(sys.argv[2])
    else:  # a version of jaxmc from before the call existed (a baseline run)
        jax.config.update("jax_compilation_cache_dir", sys.argv[2])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
import_seconds = time.perf_counter() - t0
key = jax.random.key(0)
"""

MEASURE = """
def timed(function):
    start = time.perf_counter()
    jax.block_until_ready(function())
    return time.perf_counter() - start
out = {"import": import_seconds}
out["first"] = timed(lambda: make()(key))
out["second"] = timed(lambda: make()(key))
compiled = jax.jit(make())
jax.block_until_ready(compiled(key))
out["run"] = min(timed(lambda: compiled(key)) for _ in range(3))
if sys.argv[1] == "full":
    def stages(function):
        start = time.perf_counter(); traced = jax.jit(function).trace(key)
        middle = time.perf_counter(); lowered = traced.lower()
        end = time.perf_counter(); lowered.compile()
        return middle - start, end - middle, time.perf_counter() - end
    out["trace"], out["lower"], out["compile"] = stages(make())
    if "bare" in globals():
        out["bare"] = sum(stages(bare))
print("RESULT " + json.dumps(out))
"""


XLA_FLAGS: str | None = None  # --xla-flags: XLA_FLAGS for every measured process


def _environment() -> dict:
    env = dict(os.environ)
    if XLA_FLAGS is not None:
        env["XLA_FLAGS"] = XLA_FLAGS
    return env


def measure(setup: str, mode: str, cache: str) -> dict:
    script = PRELUDE + setup + MEASURE
    env = _environment()
    env.pop("JAXMC_COMPILATION_CACHE", None)
    completed = subprocess.run(
        [sys.executable, "-c", script, mode, cache],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=900,
    )
    for line in completed.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT ") :])
    raise RuntimeError(completed.stderr[-3000:])


def command_seconds(command: list[str], cache: str | None) -> float:
    env = _environment()
    if cache is None:
        env["JAXMC_COMPILATION_CACHE"] = "0"
    else:
        env.pop("JAXMC_COMPILATION_CACHE", None)
        env["JAXMC_CACHE_DIR"] = cache
    start = time.perf_counter()
    subprocess.run(command, cwd=ROOT, env=env, check=True, capture_output=True, timeout=900)
    return time.perf_counter() - start


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="substrings of program names")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "compile.json"))
    parser.add_argument("--no-scripts", action="store_true", help="skip the whole-script timings")
    parser.add_argument(
        "--xla-flags",
        default=None,
        help="XLA_FLAGS for the measured processes; naming the YNN option keeps jaxmc from "
        "adding its own (e.g. '--xla_cpu_experimental_ynn_fusion_type=' alone measures XLA's "
        "default fusion emitters)",
    )
    arguments = parser.parse_args(argv)
    global XLA_FLAGS
    XLA_FLAGS = arguments.xla_flags
    flags = arguments.xla_flags if arguments.xla_flags is not None else os.environ.get("XLA_FLAGS")
    results: dict = {"programs": {}, "scripts": {}, "xla_flags": flags}
    names = [
        name
        for name in PROGRAMS
        if arguments.only is None or any(part in name for part in arguments.only)
    ]
    header = (
        f"{'program':36s} {'trace':>6s} {'lower':>6s} {'compile':>7s} {'bare':>6s} {'ratio':>5s}"
        f" {'first':>6s} {'second':>6s} {'run':>6s} {'cache1':>6s} {'c1 2nd':>6s} {'cache2':>6s}"
    )
    print(header)
    for name in names:
        row = measure(PROGRAMS[name], "full", "-")
        with tempfile.TemporaryDirectory() as cache:
            filling = measure(PROGRAMS[name], "short", cache)
            row["cached_first"], row["cached_second"] = filling["first"], filling["second"]
            row["cached_second_process"] = measure(PROGRAMS[name], "short", cache)["first"]
        total = row["trace"] + row["lower"] + row["compile"]
        row["ratio"] = total / row["bare"] if "bare" in row else None
        results["programs"][name] = row
        bare = f"{row['bare']:6.2f}" if "bare" in row else "     -"
        ratio = f"{row['ratio']:5.2f}" if row["ratio"] else "    -"
        print(
            f"{name:36s} {row['trace']:6.2f} {row['lower']:6.2f} {row['compile']:7.2f} {bare}"
            f" {ratio} {row['first']:6.2f} {row['second']:6.2f} {row['run']:6.3f}"
            f" {row['cached_first']:6.2f} {row['cached_second']:6.2f}"
            f" {row['cached_second_process']:6.2f}",
            flush=True,
        )
    if not arguments.no_scripts:
        python = sys.executable
        scripts = {
            "examples/quickstart.py": [python, "examples/quickstart.py"],
            "python -m jaxmc render cornell-box 128^2 4 spp": [
                python, "-m", "jaxmc", "render", "cornell-box", "--spp", "4", "--size", "128",
                "128", "--no-progress", "--out", str(pathlib.Path(tempfile.gettempdir()) / "c.png"),
            ],
        }  # fmt: skip
        print(f"\n{'script':46s} {'no cache':>8s} {'cold':>6s} {'warm':>6s}")
        for name, command in scripts.items():
            with tempfile.TemporaryDirectory() as cache:
                row = {
                    "no_cache": command_seconds(command, None),
                    "cold_cache": command_seconds(command, cache),
                    "warm_cache": command_seconds(command, cache),
                }
            results["scripts"][name] = row
            print(
                f"{name:46s} {row['no_cache']:8.2f} {row['cold_cache']:6.2f}"
                f" {row['warm_cache']:6.2f}",
                flush=True,
            )
    pathlib.Path(arguments.out).parent.mkdir(parents=True, exist_ok=True)
    pathlib.Path(arguments.out).write_text(json.dumps(results, indent=2))
    print(f"\nwrote {arguments.out}")
    return results


if __name__ == "__main__":
    main()
