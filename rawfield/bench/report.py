"""Section results → one JSON, one markdown report and PNG plots (matplotlib, Agg backend).

A section returns a :class:`Section`: tables (caption, header, rows) and plots it drew with
:func:`plot_lines` / :func:`plot_pareto`; every number in them comes from the run that wrote them.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path


@dataclass
class Table:
    caption: str
    header: list[str]
    rows: list[list]


@dataclass
class Section:
    name: str
    title: str
    tables: list[Table] = field(default_factory=list)
    plots: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    data: dict = field(default_factory=dict)
    seconds: float = 0.0
    date: str = ""
    commit: str = ""
    """The commit the section was measured from (sections of a ``--merge``d report differ)."""

    @classmethod
    def from_dict(cls, d: dict) -> Section:
        return cls(**{**d, "tables": [Table(**t) for t in d.get("tables", [])]})


def source_commit() -> str:
    """The git commit the code was run from (``+dirty`` when the tree has uncommitted changes outside
    ``benchmarks/results``, where the reports themselves are written; ``unknown`` outside a git checkout): every
    report records it, so it can be matched to the code that produced it."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)benchmarks/results"], cwd=root, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def machine() -> dict:
    import numpy as np
    import torch

    info = {"date": time.strftime("%Y-%m-%d %H:%M"), "commit": source_commit(), "platform": platform.platform(),
            "python": platform.python_version(), "cpu_threads": torch.get_num_threads(), "torch": torch.__version__,
            "numpy": np.__version__, "cuda": torch.cuda.is_available()}
    for mod in ("rawpy", "pycolmap", "colour", "kornia", "OpenImageIO"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # optional or versionless: leave it out
            pass
    return info


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1e-2 or abs(v) >= 1e4 else f"{v:.2f}"
    return str(v)


def write_report(out: Path, sections: list[Section], *, mode: str) -> tuple[Path, Path]:
    """``out/bench.json`` and ``out/bench.md`` (plots are already in ``out``)."""
    info = machine()
    doc = {"mode": mode, "machine": info, "sections": [asdict(s) for s in sections]}
    (out / "bench.json").write_text(json.dumps(doc, indent=2, default=str))
    lines = [f"# rawfield benchmark report ({mode})", "",
             f"{info['date']} · commit {info['commit']} · {info['platform']} · Python {info['python']} · "
             f"{info['cpu_threads']} torch threads · "
             f"torch {info['torch']}" + (" · CUDA" if info["cuda"] else " · CPU only"),
             "", "Versions: " + ", ".join(f"{k} {v}" for k, v in info.items()
                                          if k in ("numpy", "rawpy", "pycolmap", "colour", "kornia", "OpenImageIO")),
             "", "Every number below was measured in the run of its section (date, and commit where recorded, under "
             "each heading).", ""]
    for s in sections:
        at = f", commit {s.commit[:12]}" if s.commit else ""
        lines += [f"## {s.title}", "", f"_measured {s.date or info['date']}{at}, {s.seconds:.0f} s_", ""]
        for t in s.tables:
            lines += [f"**{t.caption}**", "", "| " + " | ".join(t.header) + " |", "|" + "---|" * len(t.header)]
            lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in t.rows]
            lines.append("")
        lines += [f"![{Path(p).stem}]({Path(p).name})" for p in s.plots]
        if s.plots:
            lines.append("")
        lines += [f"- {n}" for n in s.notes]
        lines.append("")
    md = out / "bench.md"
    md.write_text("\n".join(lines))
    return out / "bench.json", md


def _axes(title: str, xlabel: str, ylabel: str, logx: bool = False):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if logx:
        ax.set_xscale("log")
    ax.grid(True, alpha=0.3)
    return plt, fig, ax


def plot_lines(path: Path, series: dict[str, tuple[list, list]], *, title: str, xlabel: str, ylabel: str,
               logx: bool = False) -> str:
    """One line per series ``name → (x, y)``; returns the file name."""
    plt, fig, ax = _axes(title, xlabel, ylabel, logx)
    for name, (x, y) in series.items():
        ax.plot(x, y, marker="o", label=name)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path.name


def plot_pareto(path: Path, points: dict[str, tuple[float, float]], *, title: str, xlabel: str, ylabel: str) -> str:
    """Scatter of ``name → (cost, quality)`` (log cost), the Pareto front (lower cost, higher
    quality) drawn as a line; returns the file name."""
    plt, fig, ax = _axes(title, xlabel, ylabel, logx=True)
    items = sorted(points.items(), key=lambda kv: kv[1][0])
    front, best = [], -float("inf")
    for name, (c, q) in items:
        ours = name.startswith("rawfield")
        ax.scatter([c], [q], marker="o" if ours else "s", color="C0" if ours else "C1", zorder=3)
        ax.annotate(name, (c, q), fontsize=6, xytext=(3, 3), textcoords="offset points")
        if q > best + 0.01:  # strictly better quality at a higher cost
            front.append((c, q))
            best = q
    ax.plot(*zip(*front, strict=True), color="grey", alpha=0.5, zorder=1)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path.name
