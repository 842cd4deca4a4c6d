"""Shared test configuration: strict promotion, fixed keys, a float32/float64 switch."""

import contextlib
import os
import subprocess
import sys

# The suite's time is mostly XLA:CPU compilation, and most of that is LLVM optimising the
# generated loops: at LLVM's -O0 some programs compile 50x faster (points.independent feeding a
# 3-channel stack: 10.6 s -> 0.14 s) while running a few times slower, which the tests' small
# budgets do not notice. HLO-level optimisation and fusion are unchanged; LLVM's own choices
# (vectorisation, fused multiply-adds) can move last bits, so no test may depend on them.
# Subprocesses (example smoke runs) inherit it. JAXMC_TEST_FULL_OPT=1 tests the -O2 code
# instead (benchmarks and examples run at the default level unless they say otherwise).
# Tests whose time is run time, not compile time (a billion samples), are marked `full_opt`: they
# rerun themselves in a fresh pytest process at the default level (see pytest_pyfunc_call).
_USER_XLA_FLAGS = os.environ.get("XLA_FLAGS")
_LOWERED = not os.environ.get("JAXMC_TEST_FULL_OPT") and "xla_backend_optimization_level" not in (
    _USER_XLA_FLAGS or ""
)
if _LOWERED:
    os.environ["XLA_FLAGS"] = (
        (_USER_XLA_FLAGS or "") + " --xla_backend_optimization_level=0"
    ).strip()

# The examples and the CLI turn JAX's persistent compilation cache on; the suite's subprocesses
# share one fresh folder per run instead of the user's cache.
if "JAXMC_CACHE_DIR" not in os.environ:
    import tempfile

    os.environ["JAXMC_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxmc-test-cache-")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

# Before any computation starts JAX's backend: jaxmc sets XLA_FLAGS at import (jaxmc/_xla.py).
import jaxmc  # noqa: E402, F401

jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture
def key():
    return jax.random.key(20261214)


@pytest.fixture(params=["float32", "float64"])
def dtype(request):
    """Runs the test once in float32 and once with x64 enabled in float64."""
    if request.param == "float64":
        with jax.enable_x64(True):
            yield jnp.float64
    else:
        yield jnp.float32


@contextlib.contextmanager
def x64():
    with jax.enable_x64(True):
        yield


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem):
    """Runs a `full_opt` test in a fresh pytest process without the -O0 flag (when it is set)."""
    if not _LOWERED or pyfuncitem.get_closest_marker("full_opt") is None:
        return None
    env = dict(os.environ, JAXMC_TEST_FULL_OPT="1")
    if _USER_XLA_FLAGS is None:
        env.pop("XLA_FLAGS", None)
    else:
        env["XLA_FLAGS"] = _USER_XLA_FLAGS
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", pyfuncitem.nodeid]
    completed = subprocess.run(
        command,
        cwd=pyfuncitem.config.rootpath,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    if completed.returncode != 0:
        pytest.fail(
            f"{pyfuncitem.nodeid} at full optimisation:\n{completed.stdout[-6000:]}"
            f"{completed.stderr[-2000:]}",
            pytrace=False,
        )
    return True
