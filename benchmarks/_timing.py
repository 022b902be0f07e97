"""Timing helper shared by the benchmark scripts (run them from the repository root)."""

import time


def best_of(fn, *args, repeat=3):
    """Best wall time of ``repeat`` calls of ``fn(*args)``, and the last result."""
    times, out = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn(*args)
        times.append(time.perf_counter() - start)
    return min(times), out
