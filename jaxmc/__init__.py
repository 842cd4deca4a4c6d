"""jaxmc: Monte Carlo estimation in JAX.

Layers (dependencies point downward): `points` (uniforms in [0,1)^d) → `warp` (pure maps of u)
→ `distributions` (`eqx.Module` samplers with pdfs) → `estimators` (contributions and the
`Estimate` pytree) → `integrate` (streaming) ; `quadrature` holds deterministic baselines and
`testing` statistical checks for users' own samplers.

Submodules load on first use, so `import jaxmc` stays cheap. Importing jaxmc disables XLA:CPU's
YNN fusions, which miscompile some batched programs on current jaxlib (see `jaxmc/_xla.py`;
`JAXMC_KEEP_XLA_FLAGS=1` opts out).
"""

import importlib

from . import _xla

XLA_FLAGS_RULE = _xla.configure()

__version__ = "0.1.0"

_SUBMODULES = (
    "points",
    "warp",
    "distributions",
    "estimators",
    "quadrature",
    "testing",
    "report",
    "render",
    "learn",
)
_NAMES = {
    "integrate": ("._integrate", "integrate"),
    "Estimate": (".estimators", "Estimate"),
    "combine": (".estimators", "combine"),
    "enable_compilation_cache": ("._compile", "enable_compilation_cache"),
}

__all__ = [*_SUBMODULES, *_NAMES]


def __getattr__(name):
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    if name in _NAMES:
        module, attribute = _NAMES[name]
        return getattr(importlib.import_module(module, __name__), attribute)
    raise AttributeError(f"module 'jaxmc' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
