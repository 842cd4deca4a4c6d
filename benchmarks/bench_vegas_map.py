"""`learn.VegasMap` (VEGAS's adaptive map in JAX) against vegas on the 2-D cases of bench_learn.

Same integrands, exact values and budget accounting as `benchmarks/bench_learn.py` (B = 65,536
integrand evaluations per method, every evaluation counted):

- jaxmc: `fit(mode="closed_form", rounds=6, closed_form_steps=1, num_samples=8192)`, one
  `refine_map` per survey as vegas adapts once per iteration; `num_validation=2` (4 counted
  evaluations: fit's validation is not used here), then the rest of B drawn iid from the fitted
  model for the estimate. `defensive=0` is the map alone; `defensive=0.1` is fit's default.
- vegas: 6 adaptive iterations of 8192 (discarded), then one iteration with `adapt=False` on
  the rest of B, seeded with `gvar.ranseed`. "vegas map only": `beta=0` and `nstrat=[1, 1]`
  (one hypercube: plain importance sampling through the map, what jaxmc's map does);
  "vegas+": vegas's defaults (adaptive stratification, beta = 0.75).

Reported: the relative variance per sample sigma^2/I^2 of the final sampler (vegas: sdev^2 x
final evaluations / I^2), and z = (estimate - I) / standard error.

    python benchmarks/bench_vegas_map.py     # about 1-2 minutes on 2 cores
"""

from __future__ import annotations

import math
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import bench_learn  # noqa: E402  (enables x64, as the benchmark does)
import gvar  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import vegas  # noqa: E402

from jaxmc import learn  # noqa: E402

BUDGET, SURVEY, ROUNDS = 2**16, 8192, 6


def jaxmc_row(case, num_bins: int, defensive: float, seed: int) -> dict:
    family = learn.VegasMap.uniform(case.dimension, num_bins)
    train, validation = SURVEY * ROUNDS, 4
    final = BUDGET - train - validation
    f = case.jax_f

    @jax.jit
    def run(key):
        fit_key, final_key = jax.random.split(key)
        result = learn.fit(
            f,
            family,
            key=fit_key,
            mode="closed_form",
            rounds=ROUNDS,
            closed_form_steps=1,
            num_samples=SURVEY,
            num_validation=2,
            defensive=defensive,
        )
        model = result.distribution
        u = jax.random.uniform(final_key, (final, model.dimension), jnp.float64)
        x = jax.vmap(model.sample)(u)
        weights = jax.vmap(f)(x) * jnp.exp(-jax.vmap(model.log_pdf)(x))
        used = result.num_evaluations + result.num_validation_evaluations
        return jnp.mean(weights), jnp.var(weights, ddof=1), used

    start = time.perf_counter()
    mean, var, used = jax.block_until_ready(run(jax.random.key(seed)))
    seconds = time.perf_counter() - start
    assert int(used) == train + validation, (int(used), train + validation)
    mean, var = float(mean), float(var)
    return {
        "method": f"jaxmc VegasMap({num_bins}) defensive={defensive:g}",
        "evaluations": train + validation + final,
        "relative_variance": var / case.integral**2,
        "z": (mean - case.integral) / math.sqrt(var / final),
        "seconds": seconds,
    }


def vegas_row(case, stratified: bool, seed: int, maxinc: int | None = None) -> dict:
    gvar.ranseed(seed)
    count = [0]

    @vegas.batchintegrand
    def f(x):
        count[0] += x.shape[0]
        return case.numpy_f(np.asarray(x))

    start = time.perf_counter()
    options = {} if maxinc is None else {"maxinc_axis": maxinc}
    if stratified:
        integ = vegas.Integrator(case.dimension * [[0.0, 1.0]], **options)
        integ(f, nitn=ROUNDS, neval=SURVEY)
        train = count[0]
        result = integ(f, nitn=1, neval=BUDGET - train, adapt=False)
    else:
        # nstrat given with neval: one hypercube, plain importance sampling through the map.
        integ = vegas.Integrator(case.dimension * [[0.0, 1.0]], beta=0.0, **options)
        one = case.dimension * [1]
        integ(f, nitn=ROUNDS, neval=SURVEY, nstrat=one)
        train = count[0]
        result = integ(f, nitn=1, neval=BUDGET - train, nstrat=one, adapt=False)
    seconds = time.perf_counter() - start
    final = count[0] - train
    ninc = int(np.asarray(integ.map.ninc)[0])
    label = "vegas+ (default)" if stratified else "vegas map only"
    return {
        "method": f"{label}, ninc={ninc}",
        "evaluations": count[0],
        "relative_variance": float(result.sdev) ** 2 * final / case.integral**2,
        "z": (float(result.mean) - case.integral) / float(result.sdev),
        "seconds": seconds,
    }


def main() -> None:
    seed = 0
    cases = [
        bench_learn.gauss_case(2),
        bench_learn.camel_case(2, 0.2),
        bench_learn.circles_case(),
        bench_learn.annulus_case(),
    ]
    print(
        f"B = {BUDGET} evaluations; {ROUNDS} adapt rounds x {SURVEY}, estimate on the rest; "
        f"jax {jax.__version__}, vegas {vegas.__version__}"
    )
    print(f"{'case':14s} {'method':38s} {'evals':>6s} {'rel.var/sample':>14s} {'z':>6s} {'s':>5s}")
    total = time.perf_counter()
    for case in cases:
        rows = [
            vegas_row(case, stratified=True, seed=seed),
            vegas_row(case, stratified=False, seed=seed),
            vegas_row(case, stratified=False, seed=seed, maxinc=100),
            jaxmc_row(case, 100, 0.0, seed),
            jaxmc_row(case, 819, 0.0, seed),
            jaxmc_row(case, 100, 0.1, seed),
        ]
        for row in rows:
            print(
                f"{case.name:14s} {row['method']:38s} {row['evaluations']:6d} "
                f"{row['relative_variance']:14.4g} {row['z']:6.2f} {row['seconds']:5.1f}",
                flush=True,
            )
    print(f"total {time.perf_counter() - total:.0f} s")


if __name__ == "__main__":
    main()
