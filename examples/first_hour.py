"""A newcomer's first hour, scripted: the mistakes people make and what jaxmc says to each.

    python examples/first_hour.py

Each step makes one mistake (or one thing that used to look right and was wrong), shows what
jaxmc prints or raises, and checks it: the script exits non-zero if any message or behaviour
changes. `tests/test_first_hour.py` runs it in CI. The getting-started page's snippets run in
`tests/test_docs.py`; docs/bad_input.md lists every row with its own test.
"""

from __future__ import annotations

import math
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

import jaxmc
from jaxmc import distributions, points, testing


def expect_error(title: str, kind: type[Exception], contains: str, function) -> str:
    """Runs `function`, which must raise `kind` whose text (notes included) contains `contains`."""
    try:
        function()
    except kind as error:
        text = "\n".join([str(error), *getattr(error, "__notes__", [])])
        if contains not in text:
            raise AssertionError(f"{title}: message lacks {contains!r}:\n{text}") from error
        first = text.strip().splitlines()[0]
        print(f"- {title}\n    {type(error).__name__}: {first[:150]}")
        return text
    raise AssertionError(f"{title}: no {kind.__name__} raised")


def main() -> None:
    key = jax.random.key(0)
    one = lambda u: jnp.ones(())  # noqa: E731

    print("1. Wrong answers that look right")
    # A proposal that misses half the domain: confident and wrong, visible only by looking
    # where the proposal never samples.
    box = distributions.UniformBox(jnp.zeros(1), jnp.full(1, 0.5))
    wrong = jaxmc.integrate(lambda x: jnp.ones(()), 4096, key=key, distribution=box)
    print(f"- UniformBox(0, 0.5) for f = 1 on [0, 1]: {wrong}  (the integral is 1)")
    coverage = testing.support_coverage(lambda x: jnp.ones(()), box, "interval")
    assert not coverage, coverage
    print(f"    testing.support_coverage: {coverage}")
    expect_error(
        "support_coverage(...).check() raises with the numbers", AssertionError, "", coverage.check
    )

    # NaN on half the inputs: counted, and `checks=True` / `require_valid()` insist.
    half_nan = lambda u: jnp.where(u[0] < 0.5, jnp.nan, 1.0)  # noqa: E731
    counted = jaxmc.integrate(half_nan, 4096, key=key, dimension=1)
    assert int(counted.num_invalid) > 0
    print(f"- an integrand NaN on half its inputs: {counted}")
    expect_error(
        "integrate(checks=True) raises on invalid contributions", ValueError, "invalid",
        lambda: jaxmc.integrate(half_nan, 4096, key=key, dimension=1, checks=True),
    )  # fmt: skip
    expect_error("estimate.require_valid()", ValueError, "invalid", counted.require_valid)

    # Reading u past `dimension`: JAX clamps the index, so only a check can see it.
    expect_error(
        "integrate(lambda u: u[0] * u[3], dimension=2, checks=True)", ValueError, "dimension=4",
        lambda: jaxmc.integrate(lambda u: u[0] * u[3], 1024, key=key, dimension=2, checks=True),
    )  # fmt: skip

    print("2. Errors that point at the fix")
    estimate = jaxmc.integrate(one, np.int64(1024), key=key, dimension=np.int64(1))
    print(f"- NumPy integers for num_samples and dimension are accepted: {estimate}")
    expect_error(
        "an integrand written for a batch (u[:, 0])", IndexError, "shape (1,)",
        lambda: jaxmc.integrate(lambda u: u[:, 0], 1024, key=key, dimension=1),
    )  # fmt: skip
    expect_error(
        "points.sobol(16, 2): the key left out", TypeError, "jax.random.key",
        lambda: points.sobol(16, 2),
    )  # fmt: skip
    # A correct zero-variance estimator in float32 (a cosine-sampled white Lambertian bounce)
    # passes the unbiasedness check: its mean is off the truth by rounding only.
    sampler = distributions.CosineHemisphere()

    def furnace(key):
        u = jax.random.uniform(key, (4096, 2), jnp.float32)
        x, density = jax.vmap(sampler.sample_and_pdf)(u)
        value = jnp.float32(2.533 / math.pi) * jnp.maximum(x[:, 2], jnp.float32(0.0)) / density
        return jaxmc.estimators.from_contributions(value)

    result = testing.unbiasedness(furnace(key), 2.533)
    assert result, result.message
    print(f"- a float32 zero-variance furnace: {furnace(key)} passes unbiasedness against 2.533")

    print("3. Output a person reads")
    batch = jax.vmap(lambda s: jaxmc.integrate(lambda u: s * u[0], 1024, key=key, dimension=1))(
        jnp.arange(3.0)
    )
    print(f"- a vmapped estimate prints: {batch}")
    sobol = jaxmc.integrate(lambda u: u[0] + u[1], 2**14, key=key, dimension=2, points=points.sobol)
    print(f"- a Sobol' estimate shows the digits its error supports: {sobol}")
    # Error ~1e-6: the mean must show about seven significant digits (`%g` would show "1").
    assert len(f"{sobol:g}".split(" ± ")[0].replace(".", "").lstrip("0")) >= 6, f"{sobol:g}"

    print("4. The command line")
    for arguments, contains in (
        (["report", "genz", "--dim", "0"], "error:"),
        (["report", "genz", "--budgets", "2.5"], "error:"),
    ):
        completed = subprocess.run(
            [sys.executable, "-m", "jaxmc", *arguments], capture_output=True, text=True
        )
        assert completed.returncode == 2, completed
        assert contains in completed.stderr and "Traceback" not in completed.stderr, completed
        print(f"- jaxmc {' '.join(arguments)}: exit 2, {completed.stderr.strip().splitlines()[-1]}")
    print("first hour: every step behaved as documented")


if __name__ == "__main__":
    main()
