"""End to end from a folder of raws: ``rawfield demo`` as a real subprocess on a tiny simulated
burst, then poses / train --resume / render / refocus / reexpose on its run folder, and the
errors for bad folders."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rawfield.cli import app
from rawfield.imageio import read_image

runner = CliRunner()
BIN = Path(sys.executable).with_name("rawfield")


def _demo(tmp_path_factory, steps: int):
    if not BIN.exists():
        pytest.skip("console script not installed in this environment")
    out = tmp_path_factory.mktemp("demo")
    res = subprocess.run([str(BIN), "demo", "-o", str(out), "--frames", "8", "--width", "320", "--height", "240",
                          "--steps", str(steps), "--seconds", "120"], capture_output=True,
                         text=True, env={**os.environ, "COLUMNS": "200"}, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "nanobind" not in res.stderr, res.stderr[-3000:]  # a clean exit: no leak report
    return out, res.stdout


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo at a tiny step budget: every file it promises, and a run folder the other commands take."""
    return _demo(tmp_path_factory, 40)


@pytest.fixture(scope="module")
def demo_trained(tmp_path_factory):
    """The demo trained far enough (1500 steps) for its render to beat the noisy input."""
    return _demo(tmp_path_factory, 1500)


def test_demo_writes_every_file_it_promises(demo):
    out, stdout = demo
    assert len(list((out / "raws").glob("*.dng"))) == 8
    novel, refocus = out / "run" / "renders" / "novel_view", out / "run" / "renders" / "refocused"
    for f in (novel / "view.exr", novel / "view_ev+0.png", novel / "view_ev+2.png", novel / "view_ev-2.png",
              refocus / "view.exr", refocus / "view_ev+0.png", out / "contact_sheet.png",
              out / "run" / "run.json", out / "run" / "poses" / "poses.json", out / "run" / "checkpoints" / "last.pt",
              out / "raws" / "transforms.json", out / "run" / "logs" / "train.jsonl", out / "demo.json"):
        assert f.is_file(), f
    exr, spec = read_image(novel / "view.exr")
    assert exr.shape == (120, 160, 4) and exr.dtype == np.float32  # RGB + depth (binned 2x2 training size)
    assert np.isfinite(exr).all() and float(exr[..., :3].max()) > 0.05
    sheet = read_image(out / "contact_sheet.png")[0]
    assert sheet.shape == (2 * 120, 3 * 160, 3)  # noisy input | render | truth / +2 EV | -2 EV | refocused
    plus2 = read_image(novel / "view_ev+2.png")[0].astype(float)
    minus2 = read_image(novel / "view_ev-2.png")[0].astype(float)
    assert plus2.mean() > read_image(novel / "view_ev+0.png")[0].mean() > minus2.mean()
    info = json.loads((out / "run" / "run.json").read_text())
    assert info["layout"] == "transforms" and info["binning"] == 2  # the simulator's true cameras
    assert "results in" in stdout and "noise-free capture" in stdout


@pytest.mark.slow
def test_demo_render_beats_its_noisy_input_against_the_known_ground_truth(demo_trained):
    """The scene is ours, so the novel view has a ground truth: the render must score above a noisy
    input frame developed the same way (CI size: 8 frames at 160x120, 1500 steps)."""
    out, _ = demo_trained
    doc = json.loads((out / "demo.json").read_text())
    assert doc["render_size"] == [160, 120]
    assert doc["psnr"]["render"] > doc["psnr"]["input"] + 2.0, doc["psnr"]


def test_resume_render_refocus_reexpose(demo):
    out, _ = demo
    run = out / "run"
    steps = json.loads((run / "run.json").read_text())
    import torch

    done = torch.load(run / "checkpoints" / "last.pt", weights_only=False)["step"]
    res = runner.invoke(app, ["train", str(out / "raws"), "-o", str(run)])
    assert res.exit_code == 1 and "already holds a trained model" in res.output and "--resume" in res.output
    res = runner.invoke(app, ["train", str(out / "raws"), "-o", str(run), "--resume", "--steps", str(done + 5)])
    assert res.exit_code == 0, res.output
    assert torch.load(run / "checkpoints" / "last.pt", weights_only=False)["step"] == done + 5
    lines = (run / "logs" / "train.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["step"] == done + 5 and steps["frames"]

    res = runner.invoke(app, ["render", str(run), "--path", "spiral", "--frames", "2", "--scale", "0.5",
                              "--format", "exr", "--format", "png", "--ev", "1"])
    assert res.exit_code == 0, res.output
    spiral = run / "renders" / "spiral"
    assert sorted(p.name for p in spiral.iterdir()) == ["000.exr", "000_ev+1.png", "001.exr", "001_ev+1.png",
                                                       "render.json"]
    assert read_image(spiral / "000.exr")[0].shape == (60, 80, 4)

    res = runner.invoke(app, ["refocus", str(run), "--focus", "3.0", "--aperture-radius", "0.05",
                              "--lens-samples", "2"])
    assert res.exit_code == 0, res.output
    assert (run / "renders" / "frame0_focus3_ap0.05" / "view.exr").is_file()
    res = runner.invoke(app, ["refocus", str(run)])
    assert res.exit_code == 1 and "needs an aperture" in res.output

    res = runner.invoke(app, ["reexpose", str(run), "--ev", "1", "--ev", "-1", "--frame", "2"])
    assert res.exit_code == 0, res.output
    d = run / "renders" / "frame2_reexpose"
    assert {"view.exr", "view_ev+1.png", "view_ev-1.png"} <= {p.name for p in d.iterdir()}


def test_bad_folders_give_clear_errors(tmp_path):
    from rawfield.capture.dng import write_dng

    empty = tmp_path / "empty"
    empty.mkdir()
    res = runner.invoke(app, ["poses", str(empty), "-o", str(tmp_path / "r")])
    assert res.exit_code == 1 and "no raw files" in res.output and "Traceback" not in res.output
    mixed = tmp_path / "mixed"
    for i, model in enumerate(("A", "A", "B")):
        write_dng(mixed / f"f{i}.dng", np.full((32, 32), 900, np.uint16), black_level=512, white_level=16383,
                  model=model)
    res = runner.invoke(app, ["poses", str(mixed), "-o", str(tmp_path / "r")])
    assert res.exit_code == 1 and "f2.dng" in res.output and "camera" in res.output
    two = tmp_path / "two"
    for i in range(2):
        write_dng(two / f"f{i}.dng", np.full((32, 32), 900, np.uint16), black_level=512, white_level=16383)
    res = runner.invoke(app, ["poses", str(two), "-o", str(tmp_path / "r")])
    assert res.exit_code == 1 and "at least 3" in res.output
    res = runner.invoke(app, ["render", str(tmp_path / "nowhere")])
    assert res.exit_code == 1 and "not a run folder" in res.output
