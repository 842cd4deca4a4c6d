"""`python -m jaxmc`: command-line entry points (`report genz ...`)."""

from __future__ import annotations

import argparse
import sys

_DESCRIPTION = """\
jaxmc command line.

  python -m jaxmc report genz --dim 5 --out report/

runs jaxmc's estimators (MC, randomised QMC with Sobol'-Owen, lattice and Halton points, and
importance sampling where the integrand is separable) on the six Genz test families drawn by
Cuba's difficulty protocol, measures error against sample count and against wall time, and
writes summary.md (tables), one JSON/CSV/PNG per integrand and overview.png to --out.
"""


def _budget(text: str) -> int:
    value = int(float(text)) if "^" not in text else 2 ** int(text.split("^")[1])
    if value < 1:
        raise argparse.ArgumentTypeError(f"budget must be a positive integer, got {text}")
    return value


def _parser() -> argparse.ArgumentParser:
    from ._report._genz import GENZ_METHODS
    from ._testing.integrands import GENZ_FAMILIES

    parser = argparse.ArgumentParser(
        prog="python -m jaxmc",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="command")
    report = commands.add_parser(
        "report",
        help="error-against-run-time reports",
        description="Error-against-run-time reports.",
    )
    studies = report.add_subparsers(dest="study", required=True, metavar="study")
    genz = studies.add_parser(
        "genz",
        help="the Genz test suite (six families, closed-form integrals)",
        description=(
            "Run jaxmc's estimators on the six Genz families in --dim dimensions (Cuba's "
            "difficulty protocol: random c, w with sum(c) fixed per family) and write tables "
            "and figures of relative RMSE against samples and against wall time."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    genz.add_argument("--dim", type=int, default=5, help="dimension d of the unit cube")
    genz.add_argument("--out", default="report", help="output directory (created)")
    genz.add_argument(
        "--families",
        nargs="+",
        default=list(GENZ_FAMILIES),
        choices=GENZ_FAMILIES,
        help="which Genz families",
    )
    genz.add_argument(
        "--methods",
        nargs="+",
        default=list(GENZ_METHODS),
        choices=GENZ_METHODS,
        help="which estimators ('importance' runs only on separable families)",
    )
    genz.add_argument("--instances", type=int, default=1, help="random instances per family")
    genz.add_argument(
        "--budgets",
        nargs="+",
        type=_budget,
        default=[2**10, 2**13, 2**16, 2**19],
        help="integrand evaluations per run (ints or 2^k)",
    )
    genz.add_argument(
        "--replicates", type=int, default=8, help="independent runs per budget (for the RMSE)"
    )
    genz.add_argument(
        "--randomisations",
        type=int,
        default=8,
        help="RQMC randomisations inside one run (its error bar comes from them)",
    )
    genz.add_argument(
        "--max-seconds",
        type=float,
        default=2.0,
        help="stop an estimator's sweep once one run takes longer than this",
    )
    genz.add_argument("--float32", action="store_true", help="run in float32 instead of float64")
    genz.add_argument("--seed", type=int, default=20261214, help="seed of the study's key")
    genz.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parses `argv` (default `sys.argv[1:]`), runs the command and returns its exit status."""
    arguments = _parser().parse_args(argv)
    if arguments.command == "report" and arguments.study == "genz":
        import jax

        from ._report._genz import genz_study

        if arguments.dim < 2 and "discontinuous" in arguments.families:
            print("the discontinuous family needs --dim >= 2", file=sys.stderr)
            return 2
        study = genz_study(
            arguments.dim,
            key=jax.random.key(arguments.seed),
            families=arguments.families,
            methods=arguments.methods,
            num_instances=arguments.instances,
            budgets=arguments.budgets,
            replicates=arguments.replicates,
            num_replicates=arguments.randomisations,
            max_seconds=arguments.max_seconds,
            x64=not arguments.float32,
            progress=not arguments.no_progress,
        )
        written = study.save(arguments.out)
        print(study.table())
        print(f"\nwrote {len(written)} files to {arguments.out}/")
        return 0
    raise AssertionError("unreachable: argparse requires a command")  # pragma: no cover
