"""The benchmarks' one timing helper (run as ``python bench/NAME.py``: this folder is on
``sys.path``)."""
from __future__ import annotations

import statistics
import time


def time_calls(fn, repeat: int, number: int) -> tuple[float, float, float]:
    """``(median, min, max)`` over ``repeat`` batches of the mean cost of ``number`` calls
    of ``fn``, in microseconds (time.perf_counter)."""
    means = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        means.append((time.perf_counter() - t0) / number * 1e6)
    return statistics.median(means), min(means), max(means)
