"""Wall-clock timing of one estimator call, and keys for replicates."""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

# The warm-up call's fold_in index: replicates use 0 .. replicates - 1, far below it.
WARM_UP_INDEX = 2**32 - 1


def seed_from_key(key: Any) -> int:
    """A 63-bit non-negative integer seed derived deterministically from a JAX key.

    For peer estimators that draw with numpy (`np.random.default_rng(seed_from_key(key))`): the
    same key always gives the same seed, different keys (e.g. `fold_in(key, r)` for different
    r) give different seeds with overwhelming probability. The key's words are hashed on the
    host (BLAKE2b), so this costs microseconds and no JAX compilation.

    Args:
        key: one typed key (`jax.random.key(seed)`, any implementation) or one legacy raw key.

    Returns:
        An int in [0, 2^63).
    """
    from .._points._common import check_key

    key = check_key(key)
    if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        words = np.asarray(jax.random.key_data(key))
    else:
        words = np.asarray(key)
    digest = hashlib.blake2b(words.astype(np.uint32).tobytes(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1


def replicate_keys(key: Any, replicates: int) -> tuple[list[Any], Any]:
    """The keys of replicates 0..replicates-1 (`fold_in(key, r)`) and a separate warm-up key."""
    keys = [jax.random.fold_in(key, r) for r in range(replicates)]
    warm_up = jax.random.fold_in(key, np.uint32(WARM_UP_INDEX))
    # Key derivation is asynchronous: finish it here so that it is not timed with the first run.
    jax.block_until_ready((keys, warm_up))
    return keys, warm_up


def timed_call(estimator: Callable, key: Any, budget: Any) -> tuple[Any, float]:
    """Call `estimator(key, budget)` and return `(result, seconds)`.

    The clock (`time.perf_counter`) stops after `jax.block_until_ready(result)`, so asynchronous
    JAX work is included; for results without JAX arrays the block is a no-op.
    """
    start = time.perf_counter()
    result = estimator(key, budget)
    jax.block_until_ready(result)
    return result, time.perf_counter() - start
