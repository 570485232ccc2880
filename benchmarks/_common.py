"""Shared by the benchmark scripts (run as ``python benchmarks/<name>.py``): paths, timing, output."""

from __future__ import annotations

import json
from pathlib import Path

from rawfield.bench.data import SHARED_DATA as SHARED  # noqa: F401 (one definition of the shared-data path)
from rawfield.bench.data import best_of  # noqa: F401 (the same timing rule for ours and anchors)

ROOT = Path(__file__).resolve().parents[1]


def write_results(out: Path, name: str, results: dict, lines: list[str]) -> None:
    """``out/<name>.json`` and ``out/<name>.md`` (the markdown ``lines``, then the commit they were produced
    from), and print the markdown."""
    from rawfield.bench.report import source_commit

    out.mkdir(parents=True, exist_ok=True)
    results = {"commit": source_commit(), **results}
    lines = [*lines, "", f"_produced from commit {results['commit']}_"]
    (out / f"{name}.json").write_text(json.dumps(results, indent=2))
    (out / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
