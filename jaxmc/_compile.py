"""Compile-time plumbing: constants hoisted out of traced integrands, and JAX's compilation cache.

`hoist_constants` turns a function into (its jaxpr as a function of (constants, x), constants):
the arrays a closure captured and the floating-point scalars it wrote as Python numbers become
arguments of the compiled program instead of constants inside it. Two closures that differ only
in such values (a parameter sweep that builds `lambda u: f(u, a)` per `a`) then lower to the
same program, which JAX's persistent compilation cache — keyed on the lowered program, so never
stale — compiles once (`enable_compilation_cache`). JAX's in-process caches are keyed on the
Python function object (and `jit`'s jaxpr objects), which a new closure never hits, so
`structural_key` keys a jaxpr on its equations and `ProgramCache` keeps one jitted program per
key: a repeated call with a new closure of the same structure is then a dispatch, with no
trace of the program, no lowering and no cache read.
"""

from __future__ import annotations

import collections
import contextvars
import functools
import os
import pathlib
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import numpy as np
from jax.extend import core as jax_core

ENVIRONMENT_VARIABLE = "JAXMC_COMPILATION_CACHE"


class Hoisted(NamedTuple):
    """A traced function with its constants lifted out (see `hoist_constants`)."""

    evaluate: Callable
    constants: list
    output: Any
    key: Any
    forward_key: Any


def hoist_constants(function: Callable, example: Any) -> Hoisted:
    """`function` traced once at `example` (a `jax.ShapeDtypeStruct` or array).

    Returns `Hoisted(evaluate, constants, output, key)`: `evaluate(constants, x)` computes
    `function(x)` (one output array; pytrees are not supported), `constants` are the values the
    trace captured — closed-over arrays and the top-level floating-point scalar literals — and
    `output` the `ShapeDtypeStruct` of the result. Integer and boolean literals stay in the
    program (they are indices and shapes XLA should see). `key` is `structural_key` of the
    program `evaluate` runs (None when it has none): two functions with equal keys compute the
    same thing from the same constants.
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

    output = jax.ShapeDtypeStruct(out.shape, out.dtype)
    if closed.effects:
        key = forward_key = None
    else:
        key, forward_key = structural_key(opened), structural_key(opened, rules=False)
    return Hoisted(evaluate, values, output, key, forward_key)


class _Unkeyable(Exception):
    pass


def structural_key(jaxpr, *, rules: bool = True) -> tuple | None:
    """A hashable value that determines what `jaxpr` computes (given its inputs), or None.

    Built from the equations themselves (primitive, every parameter, variables numbered in
    order), not from the printed form, which leaves parameters out. Nested jaxprs are keyed the
    same way; their captured constants by value when they are small NumPy/JAX arrays. Python
    callables among the parameters (a `custom_jvp` rule, a callback) are keyed by identity and
    held by the key, so a new closure is a new key and an id is never reused while the key
    lives. None when a parameter cannot be keyed safely (a large nested constant, a tracer,
    an unhashable object without a value); callers then simply do not reuse anything.

    With `rules=False` the differentiation rules of `custom_jvp` / `custom_vjp` calls are left
    out (their primal computation stays in): a key for programs that are only evaluated, never
    differentiated. JAX builds those rules as fresh closures at every trace, so a strict key
    never matches for an integrand that uses, e.g., `jax.nn.relu` or `logsumexp`.
    """
    token = _RULES.set(rules)
    try:
        return _key_jaxpr(jaxpr)
    except _Unkeyable:
        return None
    finally:
        _RULES.reset(token)


_RULES = contextvars.ContextVar("jaxmc_key_rules", default=True)
_RULE_PRIMITIVES = ("custom_jvp_call", "custom_vjp_call", "custom_vjp_call_jaxpr")


def structural_value_key(value) -> Any:
    """`structural_key`'s rule for one parameter value (a function, partial, array...), or None."""
    try:
        return _key_value(value)
    except _Unkeyable:
        return None


_MAX_KEYED_CONSTANT = 4096  # elements; larger nested constants make a call unkeyed


def _key_array(value) -> tuple:
    if isinstance(value, jax.core.Tracer):
        raise _Unkeyable
    array = np.asarray(value)
    if array.size > _MAX_KEYED_CONSTANT or array.dtype == object:
        raise _Unkeyable
    return ("array", array.dtype.str, array.shape, array.tobytes())


def _key_value(value) -> Any:
    if isinstance(value, jax_core.ClosedJaxpr):
        return ("closed", _key_jaxpr(value.jaxpr), tuple(_key_array(c) for c in value.consts))
    if isinstance(value, jax_core.Jaxpr):
        return ("jaxpr", _key_jaxpr(value))
    if isinstance(value, (tuple, list)):
        return (type(value).__name__, tuple(_key_value(v) for v in value))
    if isinstance(value, dict):
        return ("dict", tuple(sorted((k, _key_value(v)) for k, v in value.items())))
    if isinstance(value, (np.ndarray, jax.Array)) or isinstance(value, np.generic):
        return _key_array(value)
    if isinstance(value, functools.partial):
        return (
            "partial",
            _key_value(value.func),
            _key_value(value.args),
            _key_value(value.keywords),
        )
    wrapped = getattr(value, "f", None)  # a `linear_util.WrappedFun` (custom_jvp rules)
    if wrapped is not None and callable(wrapped) and not callable(value):
        return ("wrapped", _key_value(wrapped), repr(getattr(value, "transforms", ())))
    try:
        hash(value)
    except TypeError:
        raise _Unkeyable from None
    # Hashable parameters (ints, dtypes, enums, shardings, functions by identity) as themselves.
    return (type(value), value)


def _key_param(eqn, name: str, value) -> Any:
    if not _RULES.get() and eqn.primitive.name in _RULE_PRIMITIVES:
        if not isinstance(value, (jax_core.ClosedJaxpr, jax_core.Jaxpr)) and (
            callable(value) or hasattr(value, "call_wrapped")
        ):
            return ("rule",)
    return _key_value(value)


def _key_jaxpr(jaxpr) -> tuple:
    numbers: dict = {}

    def var(v):
        if isinstance(v, jax_core.Literal):
            return ("literal", _key_array(v.val), str(v.aval))
        if v not in numbers:
            numbers[v] = len(numbers)
        return (numbers[v], str(v.aval))

    head = (tuple(var(v) for v in jaxpr.constvars), tuple(var(v) for v in jaxpr.invars))
    eqns = tuple(
        (
            eqn.primitive.name,
            tuple(var(v) for v in eqn.invars),
            tuple(var(v) for v in eqn.outvars),
            tuple(
                sorted((name, _key_param(eqn, name, value)) for name, value in eqn.params.items())
            ),
        )
        for eqn in jaxpr.eqns
    )
    return head + (eqns, tuple(var(v) for v in jaxpr.outvars))


class ProgramCache:
    """A small LRU of jitted programs keyed on `structural_key`s (see `integrate`).

    JAX's in-process caches are keyed on the Python function object, so a loop that builds a
    new closure per call retraces, lowers and compiles (or reads the persistent cache) every
    time. Keyed on the integrand's structure instead, with its constants as arguments, a
    repeated call reuses one `jax.jit` object and so JAX's own dispatch cache.
    """

    def __init__(self, size: int = 64):
        self.size = size
        self._entries: collections.OrderedDict = collections.OrderedDict()

    def get(self, key, build: Callable[[], Callable]) -> Callable:
        if key is None:
            return build()
        try:
            entry = self._entries.pop(key)
        except KeyError:
            entry = build()
        except TypeError:  # an unhashable part of the key: nothing is reused
            return build()
        self._entries[key] = entry
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)
        return entry

    def clear(self) -> None:
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)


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
    changed integrand, global or constant changes the key. A program first compiled in an
    earlier process is then loaded (a read of milliseconds after its tracing and lowering).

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
