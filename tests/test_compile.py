"""Compile-time plumbing: hoisted constants, one program per sweep, the persistent cache."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmc
from jaxmc._compile import default_cache_dir, hoist_constants


def test_hoisted_function_equals_the_original_and_differentiates():
    a = 0.7
    table = jnp.asarray([1.0, 2.0, 3.0])

    def f(x):
        return jnp.exp(-a * x[0]) * jnp.sum(table * x) + jnp.clip(x[1], 0.0, a)

    x = jnp.asarray([0.3, 0.9, 0.2])
    evaluate, constants, output, _, _ = hoist_constants(f, x)
    assert output.shape == () and output.dtype == x.dtype
    # The array, -a and both clip bounds are arguments now; integer literals stay.
    assert len(constants) >= 4
    np.testing.assert_allclose(evaluate(constants, x), f(x), rtol=1e-6)
    np.testing.assert_allclose(
        jax.grad(lambda y: evaluate(constants, y))(x), jax.grad(f)(x), rtol=1e-6
    )


def test_parameter_sweep_results_follow_the_parameter(key):
    """Constants become program arguments: every value in a sweep still gets its own answer
    (Python floats, NumPy scalars and arrays alike; nothing stale)."""
    for a in (0.5, np.float32(1.5), jnp.asarray(2.5)):
        f = lambda u, a=a: jnp.exp(-a * u[0]) + a  # noqa: E731
        mean = float(jaxmc.integrate(f, 2**14, key=key, dimension=1).mean)
        truth = (1.0 - np.exp(-float(a))) / float(a) + float(a)
        assert abs(mean - truth) < 1e-2 * truth


def test_persistent_cache_second_call_and_second_process_compile_nothing(tmp_path):
    """Eager integrate calls in a sweep write one cache entry between them; a second process
    running the same script adds none (every program is loaded)."""
    script = textwrap.dedent(
        """
        import os, sys
        import jax, jax.numpy as jnp
        import jaxmc
        folder = jaxmc.enable_compilation_cache(sys.argv[1])
        key = jax.random.key(0)
        counts = []
        for a in (0.5, 1.5, 2.5):
            est = jaxmc.integrate(lambda u: jnp.exp(-a * u[0]), 2**16, key=key, dimension=1,
                                  chunk_size=2**12)
            truth = (1 - jnp.exp(-a)) / a
            assert abs(float(est.mean) - float(truth)) < 5 * float(est.standard_error), a
            counts.append(len(os.listdir(folder)))
        print(counts)
        """
    )
    env = dict(os.environ)
    env.pop("JAXMC_COMPILATION_CACHE", None)
    folder = tmp_path / "cache"
    run = lambda: subprocess.run(  # noqa: E731
        [sys.executable, "-c", script, str(folder)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    first = run()
    assert first.returncode == 0, first.stderr[-3000:]
    counts = eval(first.stdout.strip().splitlines()[-1])
    assert counts[0] > 0 and counts[1] == counts[0] and counts[2] == counts[0], counts
    second = run()
    assert second.returncode == 0, second.stderr[-3000:]
    assert eval(second.stdout.strip().splitlines()[-1]) == [counts[0]] * 3


def test_cache_switch_and_default_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXMC_COMPILATION_CACHE", "0")
    assert jaxmc.enable_compilation_cache(tmp_path) is None
    monkeypatch.setenv("JAXMC_CACHE_DIR", str(tmp_path / "here"))
    assert default_cache_dir() == tmp_path / "here"
    monkeypatch.delenv("JAXMC_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == tmp_path / "jaxmc" / "xla"


@pytest.mark.parametrize("mode", ["iid", "sobol"])
def test_gradient_through_integrate(key, mode):
    """Reverse mode through the chunk loop and the robust branch: d/da of the integral of
    exp(-a u) over [0, 1] with common random numbers matches the estimate of its derivative."""
    from jaxmc import points

    kwargs = {"points": points.sobol} if mode == "sobol" else {}

    def integral(a):
        f = lambda u: jnp.exp(-a * u[0])  # noqa: E731
        return jaxmc.integrate(f, 2**14, key=key, dimension=1, chunk_size=2**12, **kwargs).mean

    a = jnp.float32(1.3)
    gradient = jax.grad(integral)(a)
    derivative = jaxmc.integrate(
        lambda u: -u[0] * jnp.exp(-a * u[0]), 2**14, key=key, dimension=1, chunk_size=2**12,
        **kwargs,
    ).mean  # fmt: skip
    np.testing.assert_allclose(gradient, derivative, rtol=1e-4)


def test_structurally_equal_integrands_share_one_program(key):
    """A sweep that builds a new closure per value reuses one jitted program (its constants are
    arguments); another structure, an integer global or a changed nested array gets its own,
    and every result follows its own integrand."""
    from jaxmc._integrate import _PROGRAMS

    _PROGRAMS.clear()

    def within_five_sigma(f, truth):
        estimate = jaxmc.integrate(f, 2**12, key=key, dimension=1)
        return abs(float(estimate.mean) - truth) < 5 * float(estimate.standard_error)

    for a in (0.5, 1.5, 2.5):
        assert within_five_sigma(lambda u: jnp.exp(-a * u[0]), (1 - np.exp(-a)) / a), a
    assert len(_PROGRAMS) == 1
    assert within_five_sigma(lambda u: jnp.sin(u[0]), 1 - np.cos(1))
    assert within_five_sigma(lambda u: jnp.cos(u[0]), np.sin(1))
    assert len(_PROGRAMS) == 3
    for power in (1, 2, 3):  # integer literals are part of the structure
        assert within_five_sigma(lambda u: u[0] ** power, 1 / (power + 1)), power
    table = np.zeros(8, np.float32)
    for level in (1.0, 2.0):  # a captured array: an argument, read anew every call
        table[:] = level
        f = lambda u: jnp.asarray(table)[(u[0] * 8).astype(int)]  # noqa: E731
        assert float(jaxmc.integrate(f, 2**10, key=key, dimension=1).mean) == level


def test_structural_key_tells_programs_apart():
    from jaxmc._compile import structural_key

    def key_of(f):
        return structural_key(jax.make_jaxpr(f)(jnp.ones(2)).jaxpr)

    def with_rule(scale):
        @jax.custom_jvp
        def g(x):
            return jnp.sin(x)

        g.defjvp(lambda p, t: (g(p[0]), scale * t[0]))
        return lambda x: g(x[0])

    assert key_of(lambda x: jnp.sin(x[0])) == key_of(lambda x: jnp.sin(x[0]))
    assert key_of(lambda x: jnp.sin(x[0])) != key_of(lambda x: jnp.cos(x[0]))
    assert key_of(lambda x: x[0] ** 2) != key_of(lambda x: x[0] ** 3)
    assert key_of(lambda x: x[0] + 1.0) != key_of(lambda x: x[0] + 2.0)  # literals (unhoisted)
    # Two custom_jvp functions with the same primal but different rules never share a key;
    # the forward-only key ignores the rules (and so matches for jax.nn.relu across traces).
    assert key_of(with_rule(1.0)) != key_of(with_rule(2.0))

    def forward_key_of(f):
        return structural_key(jax.make_jaxpr(f)(jnp.ones(2)).jaxpr, rules=False)

    assert forward_key_of(with_rule(1.0)) == forward_key_of(with_rule(2.0))
    relu = lambda x: jax.nn.relu(x[0] - 0.5)  # noqa: E731
    assert forward_key_of(relu) == forward_key_of(lambda x: jax.nn.relu(x[0] - 0.5))
    # A callback (an effect) is never keyed by hoist_constants.
    assert hoist_constants(lambda x: jax.debug.print("{}", x) or x[0], jnp.ones(2)).key is None


def test_eager_sweep_with_library_custom_jvp_shares_a_program_and_grad_uses_each_rule(key):
    """`jax.nn.relu` carries a custom_jvp rule rebuilt at every trace: an eager sweep still
    shares one program (rules cannot matter without differentiation), while under `grad` each
    integrand's own rule is used."""
    from jaxmc._integrate import _PROGRAMS

    _PROGRAMS.clear()
    for a in (0.2, 0.4):
        f = lambda u: jax.nn.relu(u[0] - a)  # noqa: E731
        estimate = jaxmc.integrate(f, 2**12, key=key, dimension=1)
        error = abs(float(estimate.mean) - (1 - a) ** 2 / 2)
        assert error < 5 * float(estimate.standard_error), a
    assert len(_PROGRAMS) == 1

    def with_rule(scale):
        @jax.custom_jvp
        def g(x):
            return x * x

        g.defjvp(lambda p, t: (g(p[0]), scale * p[0] * t[0]))
        return g

    for scale in (2.0, 5.0):  # 2.0 is the true derivative's factor, 5.0 a deliberate other rule
        g = with_rule(scale)

        def mean(b, g=g):
            return jaxmc.integrate(lambda u: g(b * u[0]), 2**12, key=key, dimension=1).mean

        gradient = float(jax.grad(mean)(1.0))
        # With this rule, d/db of the estimate at b = 1 is the mean of scale * u^2 over the same
        # samples, whose expectation is scale / 3.
        rule = jaxmc.integrate(lambda u, s=scale: s * u[0] ** 2, 2**12, key=key, dimension=1)
        np.testing.assert_allclose(gradient, float(rule.mean), rtol=1e-5)
        assert abs(float(rule.mean) - scale / 3) < 5 * float(rule.standard_error), scale
