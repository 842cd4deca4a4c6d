"""Keep XLA's CPU backend from miscompiling jaxmc's programs (YNNPACK fusions, jaxlib >= 0.8.1).

XLA:CPU in jaxlib 0.8.1 and later can hand elementwise-plus-reduction fusions to YNNPACK. On
jaxlib 0.10.2 (x86-64) one such fusion returns wrong numbers: `1 / sum(e1 * cross(d, e2), -1)`
for a batch of directions `d` of shape `(n, 3)` and constant `(18, 3)` edges — the determinant of
a batched ray–parallelogram test — is correct for the first 32 768 output elements and garbage
after them (about half of them wrong at n = 4096), while the same sum without the division is
right. In jaxmc this made `render_direct` at 4096 samples per pixel intersect the wrong
primitives: Cornell box silhouette pixels came out 10 % dark (per-pixel z of -10 against 1024
spp). The bug is silent, depends on array sizes, and could strike any batched computation, so
the library does not paper over one pattern: at import, `jaxmc` appends
`--xla_cpu_experimental_ynn_fusion_type=` (no YNN fusions) to `XLA_FLAGS`. XLA reads the
variable when JAX starts its backend, i.e. at the first computation, so this works whenever
`jaxmc` is imported before anything has run. Without YNN fusions XLA emits its own loops, which
on the development machine are also 1.4–1.7x faster for jaxmc's integrand-plus-reduction
programs (`benchmarks/bench_genz.py`).

XLA's other CPU defaults are kept. jaxmc used to also set `--xla_cpu_use_fusion_emitters=false`
(XLA's classic loop emitters instead of its MLIR fusion emitters), which compiled typical
programs about 1.3x faster, but took 50-70 s instead of 1.5 s to compile a learned mixture
sampler fused with `points.independent`'s hash; the 24 s case that motivated it (a fused hash
under `estimators.splitting`) compiles in 0.26 s since `integrate` and `from_contributions`
reduce in one fused pass (`benchmarks/bench_compile.py --xla-flags`, docs/benchmarks.md).

Rules, in order (`configure()` returns which one applied):
- `JAXMC_KEEP_XLA_FLAGS=1` in the environment: nothing is changed ("kept").
- `XLA_FLAGS` already names the option: the user's choice stands ("user").
- jaxlib older than 0.8.1 has neither the option nor the fusions, and XLA aborts the process on
  an unknown flag, so nothing is set ("not needed").
- JAX's backend is already running: the flag can no longer take effect. `check_cpu()` is run
  and, if it finds the miscompilation, a `RuntimeWarning` says how to fix it ("too late").
- otherwise the option is appended ("set").
"""

import importlib.metadata
import os
import re
import sys
import warnings

FLAG = "--xla_cpu_experimental_ynn_fusion_type="
_OPTION = "xla_cpu_experimental_ynn_fusion_type"
_FIRST_JAXLIB_WITH_OPTION = (0, 8, 1)


def _jaxlib_version() -> tuple[int, ...] | None:
    try:
        text = importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return None
    return tuple(int(part) for part in re.findall(r"\d+", text)[:3])


def _backend_started() -> bool:
    # Importing jax does not start a backend; only a computation (or device query) does.
    bridge = sys.modules.get("jax._src.xla_bridge")
    if bridge is None:
        return False
    started = getattr(bridge, "backends_are_initialized", None)
    return bool(started()) if started is not None else bool(getattr(bridge, "_backends", {}))


def check_cpu(num_rays: int = 4096) -> bool:
    """True when XLA:CPU computes the known-miscompiled batched determinant correctly.

    Runs `1 / sum(e1 * cross(d, e2), -1)` for `num_rays` fixed directions against 18 fixed
    parallelogram edges (the fusion that jaxlib 0.10.2's YNN path gets wrong beyond 32 768 output
    elements) on the CPU and compares with float64 NumPy. Costs one small compilation.
    """
    import jax
    import jax.numpy as jnp
    import numpy as np

    rng = np.random.default_rng(0)
    edge1 = rng.normal(size=(18, 3)).astype(np.float32)
    edge2 = rng.normal(size=(18, 3)).astype(np.float32)
    directions = rng.normal(size=(num_rays, 3)).astype(np.float32)
    cpu = jax.devices("cpu")[0]

    def inverse_determinant(d, e1, e2):
        return 1.0 / jnp.sum(e1[None] * jnp.cross(d[:, None], e2[None]), axis=-1)

    with jax.default_device(cpu):
        result = np.asarray(
            jax.jit(inverse_determinant)(directions, edge1, edge2), np.float64
        )  # fmt: skip
    d64 = directions.astype(np.float64)[:, None]
    determinant = np.sum(edge1.astype(np.float64)[None] * np.cross(d64, edge2[None]), axis=-1)
    # Determinants near zero make 1/det ill-conditioned in float32; compare the product instead.
    return bool(np.all(np.abs(result * determinant - 1.0) < 1e-3))


def configure() -> str:
    """Apply the rules of the module docstring to `os.environ["XLA_FLAGS"]`; return the rule."""
    if os.environ.get("JAXMC_KEEP_XLA_FLAGS", "") not in ("", "0"):
        return "kept"
    flags = os.environ.get("XLA_FLAGS", "")
    if _OPTION in flags:
        return "user"
    version = _jaxlib_version()
    if version is None or version < _FIRST_JAXLIB_WITH_OPTION:
        return "not needed"
    if _backend_started():
        if not check_cpu():
            warnings.warn(
                "JAX's backend started before jaxmc was imported, so jaxmc could not disable "
                "XLA:CPU's YNN fusions, and this jaxlib miscompiles batched computations with "
                "them (wrong numbers, no error; see jaxmc/_xla.py). Import jaxmc before running "
                f"any JAX computation, or start Python with XLA_FLAGS='{FLAG}'.",
                RuntimeWarning,
                stacklevel=3,
            )
        return "too late"
    os.environ["XLA_FLAGS"] = " ".join([flags, FLAG]).strip()
    return "set"
