"""Smoke test of examples/quickstart.py, the README's main command, at a small budget."""

import pathlib
import re
import subprocess
import sys

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "quickstart.py"


def test_quickstart_runs_and_prints_every_section():
    completed = subprocess.run(
        [sys.executable, str(EXAMPLE), "--samples", "4096"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert completed.returncode == 0, completed.stderr[-3000:]
    out = completed.stdout
    for heading in ("1. smooth 5-D integrand", "2. irradiance under a uniform sky", "3. 1-D"):
        assert heading in out, out
    assert "nan" not in out.lower(), out
    # Four estimates with error bars (two point sets, two irradiance samplers), three 1-D rows.
    assert len(re.findall(r"± ", out)) == 4, out
    assert len(re.findall(r"N= *\d+: midpoint error", out)) == 3, out
