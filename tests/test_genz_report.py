"""The Genz study (`report.genz_study`), its importance density, the CLI and the example."""

import importlib.util
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmc import _cli, estimators, points, report, testing
from jaxmc.testing import integrands

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("family", report.SEPARABLE_FAMILIES)
def test_separable_density_follows_the_factors(family, key):
    integrand = integrands.genz_instance(family, 3, key=key)
    density = report.separable_importance_density(integrand, bins=16)
    assert density.dimension == 3
    for component in density.components:
        testing.pdf_normalization(component.pdf, "interval").check()
    # With the factors' bin averages as heights, f/p is nearly constant: the importance
    # estimate's standard error is far below plain MC's on the same number of points.
    with jax.enable_x64(True):
        density = report.separable_importance_density(integrand, bins=16)
        u = points.independent(key, 2**14, 3)
        weighted = estimators.estimate(
            estimators.importance_sampling(lambda x: integrand(x), density), u
        )
        plain = estimators.estimate(estimators.as_contribution(lambda x: integrand(x), 3), u)
    exact = integrand.integral
    assert abs(float(weighted.mean) - exact) < 5 * float(weighted.standard_error)
    assert float(weighted.standard_error) < 0.2 * float(plain.standard_error)


def test_separable_density_refuses_other_families(key):
    with pytest.raises(ValueError, match="applies to"):
        report.separable_importance_density(integrands.genz_instance("oscillatory", 2, key=key))


def test_genz_estimators_are_honest(key):
    # Every estimator's mean is within 5 of its own standard errors of the exact integral.
    integrand = integrands.genz_instance("gaussian", 4, key=key)
    chosen = report.genz_estimators(integrand, num_replicates=4)
    assert set(chosen) == {
        "MC (iid)",
        "RQMC Sobol'-Owen",
        "RQMC lattice",
        "RQMC Halton",
        "IS + RQMC Sobol'",
    }
    for name, estimator in chosen.items():
        result = estimator(jax.random.fold_in(key, 1), 2**12)
        assert result.mean.dtype == jnp.float64, name
        assert abs(float(result.mean) - integrand.integral) < 5 * float(result.standard_error)
    assert "IS + RQMC Sobol'" not in report.genz_estimators(
        integrands.genz_instance("corner_peak", 4, key=key)
    )
    with pytest.raises(ValueError, match="unknown methods"):
        report.genz_estimators(integrand, ["nope"])


def test_study_summary_and_files(key, tmp_path):
    study = report.genz_study(
        3,
        key=key,
        families=("oscillatory", "continuous"),
        methods=("mc", "sobol", "importance"),
        budgets=(2**10, 2**12, 2**14),
        replicates=3,
        num_replicates=4,
        progress=False,
    )
    assert list(study.reports) == ["oscillatory", "continuous"]
    rows = study.summary()
    assert {(row["integrand"], row["estimator"]) for row in rows} == {
        ("oscillatory", "MC (iid)"),
        ("oscillatory", "RQMC Sobol'-Owen"),
        ("continuous", "MC (iid)"),
        ("continuous", "RQMC Sobol'-Owen"),
        ("continuous", "IS + RQMC Sobol'"),
    }
    for row in rows:
        assert row["samples"] == 2**14 and row["slope"] is not None
    # MC's fitted slope is near -1/2 and Sobol''s steeper, on the smooth oscillatory family:
    # these differ by far more than 3-replicate noise over a 16x range of N.
    by_name = {(row["integrand"], row["estimator"]): row for row in rows}
    assert by_name[("oscillatory", "RQMC Sobol'-Owen")]["slope"] < -0.8
    assert -0.9 < by_name[("oscillatory", "MC (iid)")]["slope"] < -0.1
    table = study.table()
    assert table.splitlines()[0].startswith("| integrand | estimator | slope")
    written = study.save(tmp_path)
    names = {path.name for path in written}
    assert {"summary.md", "overview.png", "oscillatory.json", "continuous.png"} <= names
    assert all(path.stat().st_size > 0 for path in written)
    reloaded = report.ConvergenceReport.from_json(tmp_path / "oscillatory.json")
    assert reloaded == study.reports["oscillatory"]


def test_cli_help_and_run(tmp_path):
    help_text = subprocess.run(
        [sys.executable, "-m", "jaxmc", "report", "genz", "--help"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    ).stdout
    for option in ("--dim", "--out", "--budgets", "--max-seconds", "--methods", "--float32"):
        assert option in help_text
    status = _cli.main(
        [
            "report",
            "genz",
            "--dim",
            "2",
            "--out",
            str(tmp_path),
            "--families",
            "product_peak",
            "--methods",
            "mc",
            "sobol",
            "--budgets",
            "2^10",
            "2048",
            "--replicates",
            "2",
            "--randomisations",
            "2",
            "--no-progress",
        ]
    )
    assert status == 0
    assert (tmp_path / "summary.md").read_text().count("product_peak") >= 2
    assert (tmp_path / "overview.png").stat().st_size > 0
    with pytest.raises(SystemExit):
        _cli.main(["report", "genz", "--budgets", "0"])
    assert _cli.main(["report", "genz", "--dim", "1", "--no-progress"]) == 2


def test_example_fast_mode(tmp_path):
    spec = importlib.util.spec_from_file_location("genz_report", ROOT / "examples/genz_report.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["genz_report"] = module
    try:
        spec.loader.exec_module(module)
        study = module.main(["--fast", "--out", str(tmp_path)])
    finally:
        del sys.modules["genz_report"]
    assert len(study.reports) == 6
    assert (tmp_path / "genz_report.png").stat().st_size > 0
    assert "IS + RQMC Sobol'" in (tmp_path / "genz_report.md").read_text()
    assert np.isfinite([row["relative_rmse"] for row in study.summary()]).all()
