"""Smoke test of examples/learn_glossy.py (learned directional sampling on a glossy plane)."""

import importlib.util
import pathlib
import sys

import numpy as np

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "learn_glossy.py"


def test_learn_glossy_fast_run(tmp_path):
    """--fast run: every estimator agrees with the MIS reference and learning beats BRDF sampling.

    Thresholds: each |z| is a difference of two independent means (4096 and 16384 contributions)
    over its combined standard error; 5 leaves room for heavy tails (BRDF sampling's relative
    variance reaches ~2000 off the highlight) over 5 estimators x 4 points. The learned
    mixture's relative variance is below 1 at every point (seeds 0-3, at LLVM -O0 and -O2)
    against BRDF sampling's ~600 mean (~2 at the least bad point), so the ratio check has a wide
    margin; it fails if the fit or the learned estimator's weights f/q are broken (e.g. a wrong
    pdf scale), or if the fit misses the highlight at a point (as the smaller fit of an earlier
    fast mode did for 2 of 4 seeds).
    """
    name = "learn_glossy"
    spec = importlib.util.spec_from_file_location(name, EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
        results = module.main(["--fast", "--out", str(tmp_path)])
    finally:
        del sys.modules[name]
    assert results["figure"].exists() and results["figure"].stat().st_size > 10_000
    rows = results["rows"]
    assert set(rows) == set(module.ESTIMATORS)
    reference = results["reference"]
    assert np.all(np.isfinite(reference)) and np.all(reference > 0)
    for name, row in rows.items():
        assert np.all(np.isfinite(row["z"])), name
        assert np.max(np.abs(row["z"])) < 5.0, (name, row["z"])
        assert row["seconds_per_sample"] > 0, name
    learned = np.mean(rows["learned"]["relative_variance"])
    brdf = np.mean(rows["brdf"]["relative_variance"])
    assert learned < 0.25 * brdf, (learned, brdf)
    # Learned + light MIS is never much worse than light sampling alone.
    assert np.mean(rows["learned+light"]["relative_variance"]) < 2 * np.mean(
        rows["light"]["relative_variance"]
    )
    assert "learned+light" in results["table"]
