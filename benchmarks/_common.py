"""Shared by the benchmark scripts (run as ``python benchmarks/<name>.py``): paths and timing."""

from __future__ import annotations

from pathlib import Path

from rawfield.bench.isp import best_of  # noqa: F401 (the same timing rule for ours and anchors)

ROOT = Path(__file__).resolve().parents[1]
SHARED = (ROOT / ".." / "shared" / "data").resolve()
