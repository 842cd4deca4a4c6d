"""`python -m jaxmc`: command-line entry points (`report genz ...`, `render ...`)."""

from __future__ import annotations

import argparse
import pathlib
import sys

_DESCRIPTION = """\
jaxmc command line.

  python -m jaxmc report genz --dim 5 --out report/

runs jaxmc's estimators (MC, randomised QMC with Sobol'-Owen, lattice and Halton points, and
importance sampling where the integrand is separable) on the six Genz test families drawn by
Cuba's difficulty protocol, measures error against sample count and against wall time, and
writes summary.md (tables), one JSON/CSV/PNG per integrand and overview.png to --out.

  python -m jaxmc render cornell-box --spp 64 --integrator path --points sobol --out cornell.png

path-traces a built-in scene and writes the sRGB PNG, a linear PFM (HDR) and a per-pixel
standard-error PFM next to it, then prints one line: time, paths per second, image mean.
"""

SCENES = ("cornell-box", "soft-shadows", "furnace")
SAMPLERS = ("independent", "stratified", "sobol", "halton")


class _DeprecatedAlias(argparse.Action):
    """Stores into the new option's `dest` and remembers that the old spelling was used."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        namespace.deprecated_options = [
            *getattr(namespace, "deprecated_options", []),
            option_string,
        ]


def _budget(text: str) -> int:
    """An integrand-evaluation count: an int (`1024`, `1e6` if integral) or a power `b^k`."""
    try:
        if "^" in text:
            base, exponent = text.split("^")
            value = int(base) ** int(exponent)
        else:
            number = float(text)
            # int(float(...)) would silently turn 2.5 into 2: a budget is a count of
            # evaluations, so only integral values are accepted.
            if not number.is_integer():
                raise argparse.ArgumentTypeError(
                    f"budget must be an integer number of evaluations, got {text}"
                )
            value = int(number)
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(
            f"budget must be an integer or a power like 2^16, got {text!r}"
        ) from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"budget must be a positive integer, got {text}")
    return value


def _at_least(minimum: int, why: str = ""):
    """An argparse type: an int >= `minimum` (argparse then reports `error: ...`, exit 2)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}{why}, got {value}")
        return value

    parse.__name__ = f"int >= {minimum}"
    return parse


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:  # also rejects nan
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return value


# Below this many replicates per budget the "95% coverage" column is a fraction of a handful
# of runs (2 replicates give 0, 0.5 or 1.00; its standard error at 0.95 is sqrt(.95 * .05 / n),
# 0.07 at n = 10) and the run times are a median of a handful, so `report genz` warns.
MIN_MEANINGFUL_REPLICATES = 10
# The estimators whose error bar comes from randomisations inside one run.
_RANDOMISED = ("sobol", "lattice", "halton", "importance")


def _parser() -> argparse.ArgumentParser:
    from ._report._genz import GENZ_METHODS
    from ._testing.integrands import GENZ_FAMILIES

    parser = argparse.ArgumentParser(
        prog="python -m jaxmc",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--no-compilation-cache",
        action="store_true",
        help="do not use JAX's persistent compilation cache (default: on, in "
        "$JAXMC_CACHE_DIR or ~/.cache/jaxmc/xla; JAXMC_COMPILATION_CACHE=0 also turns it off)",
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
    genz.add_argument("--dim", type=_at_least(1), default=5, help="dimension d of the unit cube")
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
    genz.add_argument(
        "--instances", type=_at_least(1), default=1, help="random instances per family"
    )
    genz.add_argument(
        "--budgets",
        nargs="+",
        type=_budget,
        default=[2**10, 2**13, 2**16, 2**19],
        help="integrand evaluations per run (ints or 2^k)",
    )
    genz.add_argument(
        "--replicates",
        type=_at_least(2, " (an RMSE needs two runs)"),
        default=MIN_MEANINGFUL_REPLICATES,
        help="independent runs per budget (for the RMSE, the coverage and the median time; "
        f"fewer than {MIN_MEANINGFUL_REPLICATES} prints a warning)",
    )
    genz.add_argument(
        "--randomisations",
        type=_at_least(1),
        default=8,
        help="RQMC randomisations inside one run (its error bar comes from them)",
    )
    genz.add_argument(
        "--max-seconds",
        type=_positive_float,
        default=2.0,
        help="stop an estimator's sweep once one run takes longer than this",
    )
    genz.add_argument("--float32", action="store_true", help="run in float32 instead of float64")
    genz.add_argument("--seed", type=int, default=20261214, help="seed of the study's key")
    genz.add_argument("--no-progress", action="store_true", help="no progress bar")

    from ._render._path import INTEGRATORS, RUSSIAN_ROULETTE

    render = commands.add_parser(
        "render",
        help="path-trace a built-in scene",
        description=(
            "Render a built-in scene with jaxmc.render.render_path and write <out> (sRGB PNG), "
            "<out stem>.pfm (linear HDR) and <out stem>_standard_error.pfm."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    render.add_argument("scene", choices=SCENES, help="which built-in scene")
    render.add_argument("--spp", type=int, default=64, help="samples per pixel")
    render.add_argument("--integrator", default="path", choices=INTEGRATORS)
    render.add_argument(
        "--points",
        default="independent",
        choices=SAMPLERS,
        help="point set (render_path's points=)",
    )
    # The old name of --points, kept working but out of --help.
    render.add_argument(
        "--sampler",
        dest="points",
        choices=SAMPLERS,
        action=_DeprecatedAlias,
        help=argparse.SUPPRESS,
    )
    render.add_argument("--max-depth", type=int, default=8, help="path vertices (Mitsuba)")
    render.add_argument(
        "--rr", default=None, choices=RUSSIAN_ROULETTE, help="Russian roulette rule"
    )
    render.add_argument("--rr-depth", type=int, default=None, help="first vertex with RR")
    render.add_argument("--branching", type=int, default=4, help="distribution: rays/vertex")
    render.add_argument("--size", type=int, nargs=2, default=None, metavar=("W", "H"))
    render.add_argument("--samples-per-pass", type=int, default=None, help="spp per compiled pass")
    render.add_argument("--exposure", type=float, default=0.0, help="PNG exposure (stops)")
    render.add_argument("--seed", type=int, default=0)
    render.add_argument("--out", default="render.png", help="output PNG path")
    render.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _render(arguments) -> int:
    import pathlib
    import time

    import jax
    import numpy as np

    from . import points, render

    began = time.perf_counter()
    width, height = arguments.size if arguments.size else (None, None)
    # None keeps the scene's own size; the CLI has always rendered the furnace at 64² (not 32²).
    if arguments.scene == "cornell-box":
        scene = render.cornell_box(width=width, height=height)
    elif arguments.scene == "soft-shadows":
        scene = render.soft_shadow_scene(width=width, height=height)
    else:
        scene = render.furnace_sphere(width=width or 64, height=height or 64)
    sampler = {
        "independent": points.independent,
        "stratified": points.stratified,
        "sobol": points.sobol,
        "halton": points.halton,
    }[arguments.points]
    for option in getattr(arguments, "deprecated_options", []):
        print(f"note: {option} is deprecated, use --points", file=sys.stderr)
    out = pathlib.Path(arguments.out)
    if out.suffix.lower() != ".png":
        return _error(f"--out must end in .png, got {out}")
    out.parent.mkdir(parents=True, exist_ok=True)
    passes = []
    per_pass = arguments.samples_per_pass or min(arguments.spp, 16)
    start = time.perf_counter()
    try:
        image = render.render_path(
            scene, arguments.spp, key=jax.random.key(arguments.seed),
            integrator=arguments.integrator, max_depth=arguments.max_depth, rr=arguments.rr,
            rr_depth=arguments.rr_depth, branching=arguments.branching, points=sampler,
            samples_per_pass=per_pass, progress=not arguments.no_progress,
            on_pass=lambda index, seconds: passes.append(seconds),
        )  # fmt: skip
        mean = np.asarray(jax.block_until_ready(image.mean))
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    render_seconds = time.perf_counter() - start
    standard_error = out.with_name(out.stem + "_standard_error.pfm")
    render.write_png(out, mean, arguments.exposure)
    render.write_pfm(out.with_suffix(".pfm"), mean)
    render.write_pfm(standard_error, np.asarray(image.standard_error))
    total = time.perf_counter() - began
    print(
        f"{arguments.scene} {scene.camera.width}x{scene.camera.height} {arguments.spp} spp "
        f"{arguments.integrator}/{arguments.points}: "
        + _render_times(total, render_seconds, passes, scene.camera.width * scene.camera.height,
                        per_pass)
        + f"; image mean {mean.mean(axis=(0, 1)).round(5)}"
    )  # fmt: skip
    # Absolute paths: a relative --out printed bare loses the folder the files are in.
    for path in (out, out.with_suffix(".pfm"), standard_error):
        print(f"wrote {path.resolve()}")
    return 0


def _render_times(total: float, render_seconds: float, passes: list, pixels: int, per_pass: int):
    """`total s (compile ~c s, render r s, ...)` and paths/s, from the passes' wall times.

    `render_path` compiles inside its first pass, so compilation is estimated as the first
    pass's time minus the median of the later (compiled) passes; with one pass the two cannot
    be told apart and the line says so instead of printing a guess.
    """
    import numpy as np

    rest = total - render_seconds  # scene set-up before, and writing the files after
    if len(passes) > 1:
        steady = float(np.median(passes[1:]))
        compile_seconds = max(passes[0] - steady, 0.0)
        rate = pixels * per_pass * (len(passes) - 1) / sum(passes[1:])
        return (
            f"{total:.2f} s total = compile ~{compile_seconds:.2f} s + render "
            f"{render_seconds - compile_seconds:.2f} s ({len(passes)} passes) + set-up and "
            f"writing {rest:.2f} s, {rate / 1e6:.3f} M paths/s after the first pass"
        )
    rate = pixels * per_pass / passes[0]
    return (
        f"{total:.2f} s total = compile and render {render_seconds:.2f} s (one pass: use "
        f"--samples-per-pass < --spp to time them apart) + set-up and writing {rest:.2f} s, "
        f"{rate / 1e6:.3f} M paths/s including compilation"
    )


def _error(message: str) -> int:
    """Reports a bad value the way `render` and argparse do: `error: ...` on stderr, status 2."""
    print(f"error: {message}", file=sys.stderr)
    return 2


def _genz_problem(arguments) -> str | None:
    """What is wrong with the `report genz` values that argparse's types cannot see alone."""
    if arguments.dim < 2 and "discontinuous" in arguments.families:
        return "the discontinuous family needs --dim >= 2"
    from ._report._genz import SEPARABLE_FAMILIES

    # "importance" runs only on separable families; elsewhere it is skipped, not run.
    separable = any(family in SEPARABLE_FAMILIES for family in arguments.families)
    randomised = [
        m for m in arguments.methods if m in _RANDOMISED and (m != "importance" or separable)
    ]
    if randomised and arguments.randomisations < 2:
        return (
            f"--randomisations must be >= 2 for {', '.join(randomised)} (their error bar "
            f"comes from the spread of the randomisations), got {arguments.randomisations}"
        )
    if randomised:
        # Each run splits its budget evenly over the randomisations; checked here so that a
        # long study does not stop at its first odd budget.
        uneven = [b for b in arguments.budgets if b % arguments.randomisations]
        if uneven:
            return (
                f"budget{'s' if len(uneven) > 1 else ''} {' '.join(map(str, uneven))} not a "
                f"multiple of --randomisations {arguments.randomisations}: "
                f"{', '.join(randomised)} split each run's evaluations evenly over the "
                "randomisations"
            )
    return None


def _report_genz(arguments) -> int:
    problem = _genz_problem(arguments)
    if problem is not None:
        return _error(problem)
    if arguments.replicates < MIN_MEANINGFUL_REPLICATES:
        print(
            f"warning: --replicates {arguments.replicates} < {MIN_MEANINGFUL_REPLICATES}: the "
            f"'95% coverage' column is a fraction of {arguments.replicates} runs and the times "
            f"are medians of {arguments.replicates}; use --replicates "
            f"{MIN_MEANINGFUL_REPLICATES} or more before reading either",
            file=sys.stderr,
        )
    import jax

    from ._report._genz import genz_study

    try:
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
    except ValueError as error:
        # jaxmc rejects bad values with ValueError and a message that names the fix; a
        # command-line user gets that message, not a traceback (as `render` does).
        return _error(str(error))
    written = study.save(arguments.out)
    print(study.table())
    print(f"\nwrote {len(written)} files to {pathlib.Path(arguments.out).resolve()}/")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Parses `argv` (default `sys.argv[1:]`), runs the command and returns its exit status."""
    arguments = _parser().parse_args(argv)
    if not arguments.no_compilation_cache:
        from ._compile import enable_compilation_cache

        # A second run of the same command loads its programs instead of compiling them.
        enable_compilation_cache()
    if arguments.command == "render":
        return _render(arguments)
    if arguments.command == "report" and arguments.study == "genz":
        return _report_genz(arguments)
    raise AssertionError("unreachable: argparse requires a command")  # pragma: no cover
