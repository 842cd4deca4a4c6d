"""Shared test configuration: strict promotion, fixed keys, a float32/float64 switch."""

import contextlib

import jax
import jax.numpy as jnp
import pytest

# Before any computation starts JAX's backend: jaxmc sets XLA_FLAGS at import (jaxmc/_xla.py).
import jaxmc  # noqa: F401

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
