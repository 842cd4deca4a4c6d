"""jaxmc's direct lighting of the Cornell box against stored Mitsuba 3 `direct` numbers.

The reference (`tests/data/cornell_direct_mitsuba.json`) was written by
`benchmarks/compare_cornell_direct.py`: Mitsuba 3's `direct` integrator (one emitter + one BSDF
sample, power-heuristic MIS, box filter) on `mi.cornell_box()`; this test does not need mitsuba.
"""

import json
import pathlib

import numpy as np
import pytest

from jaxmc import render

DATA = pathlib.Path(__file__).parent / "data"


@pytest.mark.full_opt  # run-time bound: 28 s at LLVM -O0, 15 s at the default level
def test_cornell_direct_image_mean_matches_mitsuba(key):
    # Can fail: about 60% of the image mean comes from the six pixels that see the light
    # (its radiance; flipped, the camera would see its black back), the rest from the walls'
    # direct light (radiance, orientation; a two-sided light would also light the ceiling) and
    # the camera's pose and fov decide which surfaces fill the 32 x 32 film. A 2% error in the
    # light's radiance is about 5 combined standard errors; a wrong fov axis, a flipped or
    # two-sided light or a missing cosine is far more.
    reference = json.loads((DATA / "cornell_direct_mitsuba.json").read_text())
    scene = render.cornell_box(width=reference["width"], height=reference["height"])
    image = render.render_direct(scene, 1024, key=key, strategy="mis", heuristic="power")
    mean = np.asarray(image.mean, np.float64)
    error = np.asarray(image.standard_error, np.float64)
    assert np.all(np.isfinite(mean)) and int(np.asarray(image.num_invalid).sum()) == 0
    num_pixels = mean.shape[0] * mean.shape[1]
    jaxmc_mean = mean.mean(axis=(0, 1))
    jaxmc_error = np.sqrt((error**2).sum(axis=(0, 1))) / num_pixels
    mitsuba_mean = np.asarray(reference["mean"])
    combined = np.sqrt(jaxmc_error**2 + np.asarray(reference["standard_error"]) ** 2)
    assert np.all(jaxmc_error < 5e-3 * jaxmc_mean)  # the test is precise enough to mean something
    np.testing.assert_array_less(np.abs(jaxmc_mean - mitsuba_mean), 4.0 * combined)


def test_cornell_direct_reference_image_consistent():
    # The stored image (float16) must be the one the stored means describe.
    reference = json.loads((DATA / "cornell_direct_mitsuba.json").read_text())
    image = np.load(DATA / reference["image"]).astype(np.float64)
    assert image.shape == (reference["height"], reference["width"], 3)
    np.testing.assert_allclose(image.mean(axis=(0, 1)), reference["mean"], rtol=1e-3)
