"""Timing shared by the benchmark scripts (imported as a sibling module when a script runs)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def time_call(function: Callable, repeats: int) -> tuple[float, float]:
    """(compile seconds, median run seconds) of `function()`, each call ended by
    `jax.block_until_ready`: the first call minus the median warm call is compilation."""
    import jax  # late: a script may set XLA_FLAGS before JAX is imported

    start = time.perf_counter()
    jax.block_until_ready(function())
    first = time.perf_counter() - start
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(function())
        runs.append(time.perf_counter() - start)
    median = statistics.median(runs)
    return max(first - median, 0.0), median
