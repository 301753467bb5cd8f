"""Wall-clock timing shared by the benchmark tables."""

from __future__ import annotations

import time
from collections.abc import Callable


def best_of(count: int, function: Callable[[], object]) -> tuple[float, object]:
    """Fastest wall time (seconds) of ``count`` runs, and the last run's result."""
    best, result = float("inf"), None
    for _ in range(count):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def best_time(count: int, function: Callable[[], object]) -> float:
    """Fastest wall time (seconds) of ``count`` runs."""
    return best_of(count, function)[0]
