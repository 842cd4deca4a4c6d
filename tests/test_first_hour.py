"""The scripted first hour (examples/first_hour.py): every newcomer mistake of issue 17 gives the
documented message or behaviour. Can fail: the script asserts each message and exits non-zero."""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_first_hour_script_runs_and_every_step_behaves_as_documented():
    completed = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "first_hour.py")],
        capture_output=True, text=True, cwd=ROOT, timeout=600,
    )  # fmt: skip
    assert completed.returncode == 0, completed.stdout[-3000:] + completed.stderr[-3000:]
    assert "first hour: every step behaved as documented" in completed.stdout
