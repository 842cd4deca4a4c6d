"""Compile-time plumbing: constants hoisted out of traced integrands, and JAX's compilation cache.

`hoist_constants` turns a function into (its jaxpr as a function of (constants, x), constants):
the arrays a closure captured and the floating-point scalars it wrote as Python numbers become
arguments of the compiled program instead of constants inside it. Two closures that differ only
in such values (a parameter sweep that builds `lambda u: f(u, a)` per `a`) then lower to the
same program, which JAX's persistent compilation cache — keyed on the lowered program, so never
stale — compiles once (`enable_compilation_cache`). JAX's in-process caches are keyed on the
Python function object (and `jit`'s jaxpr objects), which a new closure never hits.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Callable
from typing import Any

import jax
import numpy as np
from jax.extend import core as jax_core

ENVIRONMENT_VARIABLE = "JAXMC_COMPILATION_CACHE"


def hoist_constants(function: Callable, example: Any) -> tuple[Callable, list, Any]:
    """`function` traced once at `example` (a `jax.ShapeDtypeStruct` or array).

    Returns `(evaluate, constants, output)`: `evaluate(constants, x)` computes `function(x)`
    (one output, any pytree is not supported: an array), `constants` are the values the trace
    captured — closed-over arrays and the top-level floating-point scalar literals — and
    `output` the `ShapeDtypeStruct` of the result. Integer and boolean literals stay in the
    program (they are indices and shapes XLA should see).
    """
    closed = jax.make_jaxpr(function)(example)
    jaxpr = closed.jaxpr
    if len(jaxpr.outvars) != 1:
        raise ValueError(f"expected one output array, got {len(jaxpr.outvars)}")
    constvars = list(jaxpr.constvars)
    values = list(closed.consts)
    eqns = []
    for eqn in jaxpr.eqns:
        invars = []
        for var in eqn.invars:
            if (
                isinstance(var, jax_core.Literal)
                and np.shape(var.val) == ()
                and np.issubdtype(var.aval.dtype, np.floating)
            ):
                lifted = jax_core.Var(var.aval)
                constvars.append(lifted)
                values.append(np.asarray(var.val, var.aval.dtype))
                var = lifted
            invars.append(var)
        eqns.append(eqn.replace(invars=invars))
    opened = jaxpr.replace(constvars=[], invars=constvars + list(jaxpr.invars), eqns=eqns)
    evaluate_jaxpr = jax_core.jaxpr_as_fun(jax_core.ClosedJaxpr(opened, ()))
    out = jaxpr.outvars[0].aval

    def evaluate(constants, x):
        return evaluate_jaxpr(*constants, x)[0]

    return evaluate, values, jax.ShapeDtypeStruct(out.shape, out.dtype)


def default_cache_dir() -> pathlib.Path:
    """`$JAXMC_CACHE_DIR`, else `$XDG_CACHE_HOME/jaxmc/xla`, else `~/.cache/jaxmc/xla`."""
    if os.environ.get("JAXMC_CACHE_DIR"):
        return pathlib.Path(os.environ["JAXMC_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(base) / "jaxmc" / "xla"


def enable_compilation_cache(
    path: str | os.PathLike | None = None, *, min_compile_seconds: float = 0.0
) -> pathlib.Path | None:
    """Turn on JAX's persistent compilation cache, so that a program compiled once (in this
    process or an earlier one) is loaded instead of compiled again.

    The cache is keyed on the lowered program (its HLO, with every captured constant that was
    not hoisted), the compile options and the devices, so a hit is always the same program: a
    changed integrand, global or constant changes the key. A repeated `jaxmc.integrate` call
    then costs its tracing and lowering (milliseconds) plus a cache read.

    Set `JAXMC_COMPILATION_CACHE=0` in the environment to make this call do nothing (the CLI and
    the examples call it by default). It sets JAX's global options `jax_compilation_cache_dir`
    and `jax_persistent_cache_min_compile_time_secs`, which take effect for programs compiled
    afterwards, and so applies to the user's own `jax.jit` programs too.

    Args:
        path: cache folder; default `default_cache_dir()` (`$JAXMC_CACHE_DIR`, else
            `$XDG_CACHE_HOME/jaxmc/xla`, else `~/.cache/jaxmc/xla`).
        min_compile_seconds: programs that compiled faster than this are not written (JAX's
            default is 1 s, which would leave out most of jaxmc's programs).

    Returns:
        The cache folder, or None when `JAXMC_COMPILATION_CACHE=0` turned it off.
    """
    if os.environ.get(ENVIRONMENT_VARIABLE, "").strip().lower() in ("0", "false", "no", "off"):
        return None
    folder = pathlib.Path(path) if path is not None else default_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
