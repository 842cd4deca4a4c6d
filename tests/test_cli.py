"""`python -m jaxmc`: bad values end in `error: ...` and exit status 2, never a traceback; the
render line times compilation and rendering apart and names every file by its full path."""

import pathlib
import subprocess
import sys

import pytest

from jaxmc import _cli

ROOT = pathlib.Path(__file__).resolve().parent.parent
# Small enough to run in a few seconds; --no-compilation-cache keeps the in-process runs from
# switching the persistent cache on for the rest of the test session.
TINY_GENZ = ["--no-compilation-cache", "report", "genz", "--dim", "2", "--families"]
TINY_GENZ += ["product_peak", "--methods", "mc", "--budgets", "64", "--no-progress"]


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--dim", "0"], "argument --dim: must be an integer >= 1, got 0"),
        (["--replicates", "1"], "argument --replicates: must be an integer >= 2"),
        (["--budgets", "2.5"], "argument --budgets: budget must be an integer"),
        (["--budgets", "2^x"], "argument --budgets: budget must be an integer or a power"),
        (["--budgets", "0"], "argument --budgets: budget must be a positive integer"),
        (["--instances", "0"], "argument --instances: must be an integer >= 1"),
        (["--max-seconds", "nan"], "argument --max-seconds: must be a positive number"),
    ],
)
def test_report_genz_rejects_bad_values_as_argparse_errors(capsys, arguments, message):
    with pytest.raises(SystemExit) as exit_info:
        _cli.main(["report", "genz", *arguments])
    assert exit_info.value.code == 2
    assert f"error: {message}" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        # Sobol' splits each run's 100 evaluations over 8 randomisations: caught before running.
        (["--methods", "sobol", "--budgets", "100"], "budget 100 not a multiple of"),
        (["--methods", "mc", "lattice", "--randomisations", "1"], "--randomisations must be >= 2"),
        (["--dim", "1", "--families", "discontinuous"], "discontinuous family needs --dim >= 2"),
    ],
)
def test_report_genz_rejects_inconsistent_values_with_status_2(capsys, arguments, message):
    assert _cli.main(["report", "genz", "--no-progress", *arguments]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err


def test_importance_alone_on_a_non_separable_family_does_not_need_even_budgets(monkeypatch):
    # "importance" is skipped on oscillatory, so an odd budget is no reason to refuse the run.
    arguments = _cli._parser().parse_args(
        ["report", "genz", "--families", "oscillatory", "--methods", "mc", "importance",
         "--budgets", "100"]
    )  # fmt: skip
    assert _cli._genz_problem(arguments) is None


def test_budget_values():
    assert _cli._budget("2^10") == 1024
    assert _cli._budget("3^2") == 9  # was read as 2^2
    assert _cli._budget("1e3") == 1000
    assert _cli._budget("4096") == 4096
    for bad in ("2.5", "1e-1", "two", "2^", "-4"):
        with pytest.raises(Exception, match="budget must be"):
            _cli._budget(bad)


def test_report_genz_turns_a_library_value_error_into_error_and_status_2(monkeypatch, capsys):
    from jaxmc._report import _genz

    def refuse(*args, **kwargs):
        raise ValueError("num_samples=100 must be a multiple of num_replicates=8")

    monkeypatch.setattr(_genz, "genz_study", refuse)
    assert _cli.main(TINY_GENZ) == 2
    assert (
        capsys.readouterr()
        .err.strip()
        .endswith("error: num_samples=100 must be a multiple of num_replicates=8")
    )


def test_report_genz_bad_value_prints_no_traceback():
    result = subprocess.run(
        [sys.executable, "-m", "jaxmc", "report", "genz", "--methods", "sobol", "--budgets",
         "100", "--no-progress"],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and result.stderr.startswith("error: ")


def test_report_genz_warns_when_replicates_are_too_few(tmp_path, capsys):
    few = _cli.MIN_MEANINGFUL_REPLICATES - 1
    assert _cli.main([*TINY_GENZ, "--replicates", str(few), "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    assert f"warning: --replicates {few} < {_cli.MIN_MEANINGFUL_REPLICATES}" in captured.err
    assert f"wrote 5 files to {tmp_path.resolve()}/" in captured.out
    enough = str(_cli.MIN_MEANINGFUL_REPLICATES)
    assert _cli.main([*TINY_GENZ, "--replicates", enough, "--out", str(tmp_path)]) == 0
    assert "warning" not in capsys.readouterr().err
    # The default is enough: a plain run does not warn.
    assert _cli._parser().parse_args(["report", "genz"]).replicates >= int(enough)


@pytest.mark.parametrize("per_pass", ["2", "4"])
def test_render_line_times_compile_and_render_apart_and_prints_full_paths(
    tmp_path, monkeypatch, capsys, per_pass
):
    monkeypatch.chdir(tmp_path)  # a relative --out: the printed paths must still be full
    status = _cli.main(
        ["--no-compilation-cache", "render", "furnace", "--spp", "4", "--size", "4", "4",
         "--max-depth", "2", "--samples-per-pass", per_pass, "--no-progress", "--out",
         "out/furnace.png"]
    )  # fmt: skip
    assert status == 0
    lines = capsys.readouterr().out.splitlines()
    summary, written = lines[-4], lines[-3:]
    assert "s total = compile" in summary and "image mean" in summary
    if per_pass == "2":  # two passes: compilation = first pass minus a compiled one
        assert "compile ~" in summary and "(2 passes)" in summary
        assert "M paths/s after the first pass" in summary
    else:  # one pass: compile and render cannot be told apart, and the line says so
        assert "compile and render" in summary and "one pass" in summary
    folder = (tmp_path / "out").resolve()
    assert written == [
        f"wrote {folder / name}"
        for name in ("furnace.png", "furnace.pfm", "furnace_standard_error.pfm")
    ]
    assert all((folder / line.split("/")[-1]).stat().st_size > 0 for line in written)


def test_render_bad_out_suffix_is_an_error(capsys):
    assert _cli.main(["--no-compilation-cache", "render", "furnace", "--out", "x.jpg"]) == 2
    assert capsys.readouterr().err.startswith("error: --out must end in .png")
