"""Every committed report is indexed in ``benchmarks/results/README.md``, exists, and names a commit of this
repository's history."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def _rows() -> list[list[str]]:
    rows = []
    for line in (RESULTS / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and cells[0].startswith("["):
            rows.append(cells)
    return rows


def test_every_indexed_report_exists_with_a_commit_and_a_date():
    rows = _rows()
    assert len(rows) >= 10
    for report, question, command, commit, date in rows:
        path = RESULTS / re.search(r"\]\((.*?)\)", report).group(1)
        assert path.is_file(), path
        assert question and command.startswith("`") and re.fullmatch(r"\d{4}-\d{2}-\d{2}", date), report
        assert re.fullmatch(r"[0-9a-f]{7,40}", commit), (report, commit)


def test_every_report_on_disk_is_indexed():
    indexed = {re.search(r"\]\((.*?)\)", r[0]).group(1).split("/")[0] for r in _rows()}
    for p in RESULTS.iterdir():
        if p.name == "README.md":
            continue
        key = p.name if p.is_dir() else p.name
        stem = p.with_suffix(".md").name if p.suffix in (".json", ".log") else p.name
        assert key in indexed or stem in indexed, f"{p.name} is not indexed in benchmarks/results/README.md"


def test_indexed_commits_are_in_the_history():
    try:
        subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the commits cannot be looked up")
    for report, *_, commit, _ in _rows():
        res = subprocess.run(["git", "cat-file", "-e", f"{commit}^{{commit}}"], cwd=ROOT, capture_output=True)
        assert res.returncode == 0, f"{report}: commit {commit} is not in this repository's history"
