"""The README's three recipes work as written: each recipe's shell commands and its Python twin run on a tiny
input made here (training budgets capped with ``--steps``, the only change), and the files they promise exist."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rawfield.cli import app

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _recipe(title: str) -> tuple[list[str], str]:
    """The bash commands (one per line, comments dropped) and the Python block of the recipe ``title``."""
    sec = README[README.index(title):]
    sec = sec[: sec.index("\n### ", 1) if "\n### " in sec[1:] else sec.index("\n## ", 1)]
    bash = re.search(r"```bash\n(.*?)```", sec, re.S).group(1)
    py = re.search(r"```python\n(.*?)```", sec, re.S).group(1)
    cmds = [line.split("  #")[0].strip() for line in bash.splitlines() if line.strip()]
    return cmds, py


def _run(cmds: list[str], cap: dict[str, str] | None = None) -> None:
    runner = CliRunner()
    for line in cmds:
        for a, b in (cap or {}).items():
            line = line.replace(a, b)
        args = shlex.split(line)
        assert args[0] == "rawfield", line
        res = runner.invoke(app, args[1:])
        assert res.exit_code == 0, f"{line}\n{res.output}"


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_recipe_develop_a_folder(in_tmp):
    from rawfield.sim.charts import reference_chart, write_synthetic_dng

    (in_tmp / "raws").mkdir()
    chart = reference_chart(48, 64)
    for i, cfa in enumerate(("RGGB", "GRBG")):
        write_synthetic_dng(in_tmp / "raws" / f"IMG_{i}.dng", chart, cfa=cfa)
    cmds, py = _recipe("### 1. Develop a folder of raws")
    _run(cmds)
    assert sorted(p.name for p in (in_tmp / "developed").glob("*.png")) == ["IMG_0.png", "IMG_1.png"]
    assert len(list((in_tmp / "linear").glob("*.exr"))) == 2
    for p in (in_tmp / "developed").iterdir():
        p.unlink()
    ns: dict = {}
    exec(compile(py, "README recipe 1", "exec"), ns)
    assert [r.status for r in ns["results"]] == ["done", "done"]


def test_recipe_merge_a_burst(in_tmp):
    from rawfield.imageio import write_image

    g = np.random.default_rng(0)
    write_image(in_tmp / "photo.png", g.integers(30, 220, (64, 96, 3)).astype(np.uint8))
    cmds, py = _recipe("### 2. Merge a handheld burst")
    _run(cmds)
    assert (in_tmp / "merged.dng").is_file() and (in_tmp / "developed" / "merged.png").is_file()
    (in_tmp / "merged.dng").unlink()
    ns: dict = {}
    exec(compile(py, "README recipe 2", "exec"), ns)
    assert (in_tmp / "merged.dng").is_file() and ns["record"]


@pytest.mark.slow  # ~80 s: a tabletop burst simulated, trained, evaluated and rendered twice (CLI and Python)
def test_recipe_train_render_refocus_reexpose(in_tmp):
    from rawfield.sim.scenes import write_tabletop_burst

    write_tabletop_burst(in_tmp / "scene", frames=6, width=64, height=48, true_cameras=True)
    cmds, py = _recipe("### 3. Train on a capture")
    _run(cmds, {"--seconds 600": "--seconds 600 --steps 12", "--frames 30": "--frames 2"})
    run = in_tmp / "run"
    assert (run / "eval" / "eval.json").is_file()
    assert len(list((run / "renders").rglob("*.png"))) >= 5
    py = py.replace("seconds=600)", "seconds=600, steps=12)").replace("frames=30", "frames=2")
    ns: dict = {}
    exec(compile(py.replace('"run"', '"run_py"'), "README recipe 3", "exec"), ns)
    assert (in_tmp / "run_py" / "eval" / "eval.json").is_file()
