"""All six Genz families at d = 5: MC vs randomised QMC vs importance sampling, against run time.

    python examples/genz_report.py [--out docs/figures] [--fast]

Draws one integrand per Genz family by Cuba's difficulty protocol (`jaxmc.testing.integrands`),
and measures with `jaxmc.report` the relative RMSE of each estimator against samples and against
wall time per run: iid Monte Carlo, randomised QMC with Owen-scrambled Sobol', lattice and Halton
points (8 randomisations inside each run give its error bar), and importance sampling from a
separable tabulated density (driven by Sobol' points) for the three families that are products
of one-dimensional factors (product peak, Gaussian, continuous). Float64.

Prints the summary table (fitted slope, error at the largest budget, coverage of the reported
95% intervals, wall time to relative RMSE 1e-3 and 1e-5) and writes `genz_report.png`
(one panel per family, error against time) and `genz_report.md` to --out. The same study is
`python -m jaxmc report genz --dim 5 --out report/`.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import jax
import matplotlib

matplotlib.use("Agg")

import jaxmc  # noqa: E402
from jaxmc import report  # noqa: E402


def main(argv=None) -> report.GenzStudy:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs/figures"))
    parser.add_argument("--fast", action="store_true", help="tiny budgets (a smoke test)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    if args.fast:
        settings = dict(budgets=(2**10,), replicates=2, num_replicates=2, max_seconds=0.5)
    else:
        settings = dict(budgets=(2**10, 2**13, 2**16, 2**19), replicates=6, max_seconds=0.25)
    study = report.genz_study(5, key=jax.random.key(20261214), progress=False, **settings)
    table = study.table()
    print(table)
    print(
        "\nSlopes: MC about -1/2; RQMC steeper on the smooth families (Sobol'-Owen about -1 to "
        "-3/2), least gain on the discontinuous one; importance sampling lowers the constant."
    )
    study.plot(args.out / "genz_report.png")
    (args.out / "genz_report.md").write_text(
        f"# Genz suite, d = 5 (examples/genz_report.py)\n\n{table}\n"
    )
    print(
        f"\nwrote {args.out}/genz_report.png and genz_report.md "
        f"in {time.perf_counter() - started:.0f} s"
    )
    return study


if __name__ == "__main__":
    # A second run loads the compiled programs from disk (JAXMC_COMPILATION_CACHE=0: off).
    jaxmc.enable_compilation_cache()
    main()
