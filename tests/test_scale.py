"""Scale-out: `mesh=` in `integrate` and the renderers.

Several devices need `--xla_force_host_platform_device_count` before JAX starts, so those checks
run in a subprocess (`_DEVICE_COUNT_SCRIPT`), which prints JSON that the tests compare here.
"""

from __future__ import annotations

import functools
import json
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmc
from jaxmc import points

ROOT = pathlib.Path(__file__).resolve().parents[1]

_DEVICE_COUNT_SCRIPT = r"""
import json, os, sys
import jaxmc, jax, jax.numpy as jnp, numpy as np
from jaxmc import points, render
jax.config.update("jax_enable_x64", True)  # reassociation differences at 1e-16, not 1e-7

def f(u):
    return jnp.prod(jnp.exp(u) / (jnp.e - 1.0))

def summary(e):
    return [np.asarray(getattr(e, name)).astype(float).ravel().tolist()
            for name in ("mean", "standard_deviation", "count", "num_samples", "num_invalid")]

key = jax.random.key(7)
cases = {
    # 2^14 + 5: blocks of (N // D) per device and a leftover of N mod D evaluated once.
    "iid": dict(num_samples=2**14 + 5, dimension=3, chunk_size=1500),
    "sobol": dict(num_samples=2**15, dimension=3, points=points.sobol, num_replicates=8),
    "stratified": dict(num_samples=8 * 2**10, dimension=2, points=points.stratified,
                       num_replicates=8),
    "invalid": dict(num_samples=2**12, dimension=2),
}
integrands = {"invalid": lambda u: jnp.where(u[0] < 0.25, jnp.nan, u[1])}
out = {"devices": len(jax.devices()), "integrate": {}, "render": {}, "tolerance": {}}
for name, kwargs in cases.items():
    g = integrands.get(name, f)
    out["integrate"][name] = {
        str(d): summary(jaxmc.integrate(g, key=key, mesh=None if d == 0 else jax.devices()[:d],
                                        **kwargs))
        for d in (1, 2, 8)
    }
for d in (1, 2, 8):
    e = jaxmc.integrate(f, 2**18, key=key, dimension=3, rtol=4e-3, chunk_size=2048,
                        mesh=jax.devices()[:d])
    out["tolerance"][str(d)] = summary(e)
scene = render.cornell_box(width=5, height=3)
for d in (0, 2, 8):
    image = render.render_path(scene, 4, key=key, max_depth=2, chunk_pixels=4,
                               mesh=None if d == 0 else jax.devices()[:d])
    out["render"][str(d)] = summary(image)
try:
    jaxmc.integrate(f, 4, key=key, dimension=1, mesh="all")
except ValueError as error:
    out["too_few"] = str(error)
print("RESULT " + json.dumps(out))
"""


@functools.cache
def _device_count_results() -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=8"
    ).strip()
    env["JAX_PLATFORMS"] = "cpu"
    completed = subprocess.run(
        [sys.executable, "-c", _DEVICE_COUNT_SCRIPT],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=600,
    )
    assert completed.returncode == 0, completed.stderr[-4000:]
    line = [row for row in completed.stdout.splitlines() if row.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT ") :])


def _assert_same(runs: dict, rtol: float, reference: str = "1") -> None:
    reference = runs[reference]
    for devices, summary in runs.items():
        mean, deviation, count, num_samples, invalid = (np.asarray(x) for x in summary)
        # Counts are exact: every index is evaluated exactly once whatever the split.
        np.testing.assert_array_equal(count, reference[2], err_msg=f"{devices} devices")
        np.testing.assert_array_equal(num_samples, reference[3], err_msg=f"{devices} devices")
        np.testing.assert_array_equal(invalid, reference[4], err_msg=f"{devices} devices")
        np.testing.assert_allclose(mean, reference[0], rtol=rtol, atol=0, err_msg=devices)
        # A spread is a difference of sums of size |mean|: reassociation moves it by a few ulps
        # of the mean, which for a tiny spread (RQMC replicates agree to 1e-5) is far more
        # than rtol of the spread itself.
        floor = rtol * np.max(np.abs(reference[0]))
        np.testing.assert_allclose(deviation, reference[1], rtol=rtol, atol=floor, err_msg=devices)


def test_subprocess_sees_eight_devices_and_keeps_jaxmc_flags():
    # jaxmc appends its own XLA:CPU flags to XLA_FLAGS; the device-count flag must survive.
    assert _device_count_results()["devices"] == 8


@pytest.mark.parametrize("case", ["iid", "sobol", "stratified", "invalid"])
def test_integrate_equal_on_1_2_8_devices(case):
    runs = _device_count_results()["integrate"][case]
    assert {"1", "2", "8"} <= set(runs)
    # float64: summation order differs (blocks, chunks, merges), so results agree to rounding.
    _assert_same(runs, rtol=1e-12)


def test_integrate_counts_invalid_contributions_on_every_device():
    runs = _device_count_results()["integrate"]["invalid"]
    for summary in runs.values():
        assert 0 < summary[4][0] < summary[2][0]  # some, not all, invalid
        assert np.isfinite(summary[0][0])


def test_tolerance_stops_all_devices_together_on_the_merged_error():
    for devices, summary in _device_count_results()["tolerance"].items():
        mean, deviation, count = summary[0][0], summary[1][0], summary[2][0]
        assert count < 2**18, devices  # stopped early
        assert deviation / np.sqrt(count) <= 4e-3 * abs(mean), devices
        assert abs(mean - 1.0) < 5 * deviation / np.sqrt(count), devices


def test_render_identical_on_1_2_8_devices():
    runs = _device_count_results()["render"]
    # A pixel's samples depend only on the key and the pixel index, and each pixel is computed
    # whole on one device (3 x 5 pixels do not split evenly), in the same order. The block shape
    # changes with the split, and XLA may compile another instruction sequence for it (at LLVM
    # -O0, 8 devices moved one pixel by 2 ulps), so agreement is to rounding, not bit for bit.
    _assert_same(runs, rtol=1e-12, reference="0")


def test_too_few_samples_for_the_devices_is_an_error():
    assert "cannot be split over 8 devices" in _device_count_results()["too_few"]


def test_one_device_mesh_matches_no_mesh():
    f = lambda u: jnp.sum(u**2)  # noqa: E731
    key = jax.random.key(3)
    plain = jaxmc.integrate(f, 10_000, key=key, dimension=2)
    meshed = jaxmc.integrate(f, 10_000, key=key, dimension=2, mesh="all")
    np.testing.assert_allclose(meshed.mean, plain.mean, rtol=1e-6)
    np.testing.assert_allclose(meshed.standard_deviation, plain.standard_deviation, rtol=1e-5)
    assert float(meshed.count) == float(plain.count) == 10_000
    jitted = jax.jit(lambda k: jaxmc.integrate(f, 4096, key=k, dimension=2, mesh="local"))(key)
    assert float(jitted.count) == 4096


@pytest.mark.parametrize(
    ("mesh", "error"),
    [("everything", ValueError), (3, TypeError), ([], TypeError), ("devices", ValueError)],
)
def test_bad_mesh_arguments(mesh, error):
    with pytest.raises(error, match="mesh"):
        jaxmc.integrate(lambda u: u[0], 16, key=jax.random.key(0), dimension=1, mesh=mesh)


def test_duplicate_devices_are_an_error():
    device = jax.devices()[0]
    with pytest.raises(ValueError, match="distinct"):
        jaxmc.integrate(
            lambda u: u[0], 16, key=jax.random.key(0), dimension=1, mesh=[device, device]
        )


def test_sobol_mesh_keeps_replicate_structure():
    f = lambda u: u[0] * u[1]  # noqa: E731
    estimate = jaxmc.integrate(
        f, 2**12, key=jax.random.key(1), dimension=2, points=points.sobol, mesh="all"
    )
    assert float(estimate.count) == 16 and float(estimate.num_samples) == 2**12
    assert abs(float(estimate.mean) - 0.25) < 5 * float(estimate.standard_error)


@pytest.mark.slow
def test_multihost_example_two_processes_agree():
    completed = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "multihost.py"), "--fast", "--timeout", "400"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=500,
    )
    assert completed.returncode == 0, completed.stdout[-3000:] + completed.stderr[-3000:]
    assert "every process holds the same result: True" in completed.stdout
