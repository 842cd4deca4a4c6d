"""jaxmc's guard against XLA:CPU's YNN-fusion miscompilation (jaxmc/_xla.py)."""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmc
from jaxmc import _xla, render
from jaxmc._render._camera import camera_ray
from jaxmc._render._scene import closest_hit

NEEDS_GUARD = (_xla._jaxlib_version() or (0,)) >= _xla._FIRST_JAXLIB_WITH_OPTION


def _run(code: str, **env) -> subprocess.CompletedProcess:
    environment = {
        k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAXMC_KEEP_XLA_FLAGS")
    }
    environment.update(env)
    return subprocess.run(
        [sys.executable, "-W", "always", "-c", code], env=environment, capture_output=True,
        text=True, timeout=120, check=True,
    )  # fmt: skip


def test_this_process_computes_the_known_bad_fusion_correctly():
    # Can fail: without the flag (jaxlib 0.10.2) about half of the 73 728 values are wrong.
    assert jaxmc.XLA_FLAGS_RULE in ("set", "user", "not needed")
    assert _xla.check_cpu(4096)


def test_batched_primary_hits_match_float64_reference():
    # The symptom that exposed the bug: 4096 camera rays through one Cornell box pixel hit
    # the wrong parallelograms beyond the first 32 768 (ray, primitive) pairs.
    scene = render.cornell_box(width=16, height=16)
    film = jaxmc.points.independent(jax.random.key(3), 4096, 2)
    pixel = jnp.array([7, 6])

    def hit(u):
        origin, direction = camera_ray(scene.camera, pixel, u)
        found = closest_hit(scene, origin, direction)
        return found.t, origin, direction

    t, origin, direction = (np.asarray(a, np.float64) for a in jax.jit(jax.vmap(hit))(film))
    group = scene.geometry[0]
    corner, edge1, edge2 = (
        np.asarray(a, np.float64) for a in (group.origin, group.edge1, group.edge2)
    )
    d = direction[:, None]
    pvec = np.cross(d, edge2[None])
    determinant = np.sum(edge1[None] * pvec, axis=-1)
    tvec = origin[:, None] - corner[None]
    qvec = np.cross(tvec, edge1[None])
    a = np.sum(tvec * pvec, axis=-1) / determinant
    b = np.sum(qvec * d, axis=-1) / determinant
    t_all = np.sum(edge2[None] * qvec, axis=-1) / determinant
    inside = (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1) & (t_all > 0)
    reference = np.min(np.where(inside, t_all, np.inf), axis=1)
    np.testing.assert_allclose(t, reference, rtol=1e-4)


@pytest.mark.skipif(not NEEDS_GUARD, reason="jaxlib < 0.8.1 has no YNN fusions")
def test_import_sets_the_flag_and_respects_the_user():
    show = "import os, jaxmc; print(jaxmc.XLA_FLAGS_RULE, repr(os.environ.get('XLA_FLAGS')))"
    assert _run(show).stdout.split()[0] == "set"
    assert _xla.FLAG in _run(show).stdout
    # XLA's fusion emitters stay at their default (see jaxmc/_xla.py).
    assert "fusion_emitters" not in _run(show).stdout
    mine = "--xla_cpu_experimental_ynn_fusion_type=reduce"
    assert _run(show, XLA_FLAGS=mine).stdout.strip() == f"user {mine!r}"
    assert _run(show, JAXMC_KEEP_XLA_FLAGS="1").stdout.strip() == "kept None"


@pytest.mark.skipif(not NEEDS_GUARD, reason="jaxlib < 0.8.1 has no YNN fusions")
def test_import_after_the_backend_started_checks_and_warns():
    code = (
        "import jax.numpy as jnp; jnp.zeros(1).block_until_ready()\n"
        "import jaxmc; from jaxmc import _xla\n"
        "print(jaxmc.XLA_FLAGS_RULE, _xla.check_cpu())"
    )
    result = _run(code)
    *rule, correct = result.stdout.split()
    assert rule == ["too", "late"]
    # Warn exactly when this jaxlib shows the miscompilation.
    assert ("RuntimeWarning" in result.stderr) == (correct == "False")
