"""Shared by the benchmark scripts (run as ``python benchmarks/<name>.py``): paths and timing."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = (ROOT / ".." / "shared" / "data").resolve()


def best_of(fn: Callable[[], object], repeats: int = 3) -> float:
    """Fastest wall-clock time of ``repeats`` calls, in seconds (the same rule for ours and anchors)."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)
