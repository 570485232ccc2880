"""``rawfield eval``: held-out views scored with the same metrics a hand computation gives, the split of
``--holdout``, the settings file of ``--config``, and the errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from rawfield.cli import app
from rawfield.imageio import write_image

runner = CliRunner()


def _llff_scene(root, frames: int = 9):
    """LLFF layout: ``frames`` textured 48×32 PNGs from cameras 0.1 apart along x, all looking ahead."""
    from rawfield.capture.poses import Poses, to_llff

    g = np.random.default_rng(0)
    names = [f"{i:03d}" for i in range(frames)]
    (root / "images").mkdir(parents=True)
    for n in names:
        write_image(root / "images" / f"{n}.png", g.integers(20, 230, (32, 48, 3)).astype(np.uint8))
    c2w = np.stack([np.concatenate([np.eye(3), [[0.1 * i], [0.0], [0.0]]], 1) for i in range(frames)])
    poses = Poses(names, c2w, np.tile([48, 32], (frames, 1)), np.tile([40.0, 40.0, 24.0, 16.0], (frames, 1)),
                  np.zeros((frames, 4)))
    to_llff(poses, root / "poses_bounds.npy", near=1.0, far=4.0)
    return root


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("eval")
    scene = _llff_scene(tmp / "scene")
    (tmp / "run.toml").write_text("[sampler]\ncoarse_samples = 32\n[loss]\ntv_weight = 0.01\n")
    res = runner.invoke(app, ["train", str(scene), "-o", str(tmp / "run"), "--steps", "20", "--device", "cpu",
                              "--config", str(tmp / "run.toml")])
    assert res.exit_code == 0, res.output
    return tmp


def test_holdout_and_config_are_recorded(trained):
    info = json.loads((trained / "run" / "run.json").read_text())
    assert info["test_frames"] == ["000", "008"] and info["holdout"] == 8  # LLFF's every 8th, from frame 0
    assert "000" not in info["frames"] and len(info["frames"]) == 7
    assert info["config"]["coarse_samples"] == 32 and info["config"]["tv_weight"] == 0.01
    assert info["capture"]["kind"] == "forward" and info["space"]["kind"] == "ndc"


def test_the_run_writes_its_settings_by_component_and_reads_them_back(trained):
    """RUN/config.toml holds the resolved config a table per component; --config of it gives the same config."""
    import tomllib

    from rawfield.radiance.config import RadianceConfig
    from rawfield.radiance.presets import load_settings

    doc = tomllib.loads((trained / "run" / "config.toml").read_text())
    assert doc["sampler"]["coarse_samples"] == 32 and doc["loss"]["tv_weight"] == 0.01
    assert doc["space"]["space"] == "ndc"
    info = json.loads((trained / "run" / "run.json").read_text())
    assert RadianceConfig(**load_settings(trained / "run" / "config.toml")) == RadianceConfig.from_saved(info["config"])


def test_eval_psnr_equals_the_metrics_of_a_hand_rendered_view(trained):
    from rawfield.imageio import load_linear
    from rawfield.metrics import affine_srgb8_psnr, srgb8_psnr
    from rawfield.radiance.views import render_view
    from rawfield.workflows.radiance import load_model

    res = runner.invoke(app, ["eval", str(trained / "run"), "--json", "--train-views", "2"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert [v["frame"] for v in doc["test"]["views"]] == ["000", "008"] and len(doc["train"]["views"]) == 2
    assert doc == json.loads((trained / "run" / "eval" / "eval.json").read_text())
    model, cams, info = load_model(trained / "run", "cpu")
    from rawfield.capture.poses import Poses

    poses = Poses.load(trained / "run" / "poses" / "poses.json")
    cam = cams[poses.index("008")]
    with torch.no_grad():
        pred = render_view(model, cam)["rgb"].clamp_min(0)
    truth = load_linear(trained / "scene" / "images" / "008.png", background=0.0)
    view = doc["test"]["views"][1]
    assert view["psnr"] == pytest.approx(srgb8_psnr(pred, truth), abs=1e-6)
    assert view["psnr_affine"] == pytest.approx(affine_srgb8_psnr(pred, truth), abs=1e-6)
    assert doc["test"]["mean"]["psnr"] == pytest.approx(np.mean([v["psnr"] for v in doc["test"]["views"]]))
    png = trained / "run" / "eval" / "test_008.png"
    from rawfield.imageio import read_image

    assert read_image(png)[0].shape == (32, 3 * 48, 3)  # render | truth | error


def test_eval_errors_are_clear(tmp_path):
    res = runner.invoke(app, ["eval", str(tmp_path / "nowhere")])
    assert res.exit_code == 1 and "run.json" in res.output and "Traceback" not in res.output
    scene = _llff_scene(tmp_path / "scene", frames=4)
    res = runner.invoke(app, ["train", str(scene), "-o", str(tmp_path / "run"), "--steps", "2", "--holdout", "0"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["eval", str(tmp_path / "run")])
    assert res.exit_code == 1 and "--holdout" in res.output
    (tmp_path / "bad.toml").write_text("stepz = 3\n")
    res = runner.invoke(app, ["train", str(scene), "-o", str(tmp_path / "r2"), "--config", str(tmp_path / "bad.toml")])
    assert res.exit_code == 1 and "stepz" in res.output and "bad.toml" in res.output
    (tmp_path / "bad.toml").write_text("[sampler]\nlr = 0.01\n")  # a setting under another component's table
    res = runner.invoke(app, ["train", str(scene), "-o", str(tmp_path / "r2"), "--config", str(tmp_path / "bad.toml")])
    assert res.exit_code == 1 and "lr (of the optimiser table)" in res.output and "Traceback" not in res.output
