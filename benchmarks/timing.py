"""The tight-loop timer of the breakdown scripts (``evaluation_breakdown.py``, ``tick_breakdown.py``)."""

from __future__ import annotations

import time


def cpu_us(call, n: int = 5000, repeats: int = 7) -> float:
    """Thread CPU time of one ``call()`` [µs]: the best of ``repeats`` loops of ``n`` calls."""
    best = float("inf")
    for _ in range(repeats):
        c0 = time.thread_time()
        for _ in range(n):
            call()
        best = min(best, (time.thread_time() - c0) / n)
    return 1e6 * best
