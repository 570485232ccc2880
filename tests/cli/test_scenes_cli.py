"""Scenes through the CLI: `rawfield simulate` of a COLMAP / LLFF scene writes DNGs with their true
cameras (transforms.json), and `rawfield train --loss nll` runs on them with the DNGs' NoiseProfile."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from rawfield.cli import app
from rawfield.imageio import write_image

runner = CliRunner()


def _image_scene(root, layout: str, channels: int = 3):
    from rawfield.capture.poses import Poses, to_colmap, to_llff

    g = np.random.default_rng(0)
    names = [f"{i:03d}" for i in range(4)]
    (root / "images").mkdir(parents=True)
    for n in names:
        write_image(root / "images" / f"{n}.png", g.integers(20, 230, (64, 96, channels)).astype(np.uint8))
    c2w = np.stack([np.concatenate([np.eye(3), [[0.1 * i], [0.0], [0.0]]], 1) for i in range(4)])
    poses = Poses(names, c2w, np.tile([96, 64], (4, 1)), np.tile([80.0, 80.0, 48.0, 32.0], (4, 1)), np.zeros((4, 4)))
    if layout == "colmap":
        to_colmap(poses, root / "sparse" / "0", [f"{n}.png" for n in names])
    else:
        to_llff(poses, root / "poses_bounds.npy", near=1.0, far=4.0)
    return poses


@pytest.mark.parametrize("layout", ["colmap", "llff"])
def test_simulate_a_posed_scene_keeps_its_true_cameras(tmp_path, layout):
    from rawfield.capture.datasets import load_dataset

    truth = _image_scene(tmp_path / "scene", layout)
    res = runner.invoke(app, ["simulate", str(tmp_path / "scene"), "-o", str(tmp_path / "dngs"), "--frames", "0",
                              "--iso", "1600", "--shutter", "1/400"])
    assert res.exit_code == 0, res.output
    ds = load_dataset(tmp_path / "dngs")
    assert ds.layout == "transforms" and ds.kind == "raw" and len(ds.frames) == 4
    np.testing.assert_allclose(ds.poses.c2w, truth.c2w, atol=1e-12)
    np.testing.assert_allclose(ds.poses.intrinsics, truth.intrinsics)
    assert ds.frames[0].shutter == pytest.approx(1 / 400) and ds.frames[0].iso == 1600


def test_train_nll_on_dngs_uses_their_noise_profile_and_true_poses(tmp_path):
    _image_scene(tmp_path / "scene", "colmap")
    assert runner.invoke(app, ["simulate", str(tmp_path / "scene"), "-o", str(tmp_path / "dngs"), "--frames", "0",
                               "--iso", "3200"]).exit_code == 0
    res = runner.invoke(app, ["train", str(tmp_path / "dngs"), "-o", str(tmp_path / "run"), "--loss", "nll",
                              "--steps", "6", "--device", "cpu"])
    assert res.exit_code == 0, res.output
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["layout"] == "transforms" and info["config"]["loss"] == "nll"
    # --preset auto: raw frames of cameras that all look ahead, a forward-facing capture: NDC
    assert info["preset"] == "forward" and info["config"]["space"] == "ndc" and info["capture"]["kind"] == "forward"
    assert info["noise"]["source"] == "dng NoiseProfile" and len(info["noise"]["models"]) == 1
    assert info["noise"]["models"][0]["iso"] == 3200
    poses = json.loads((tmp_path / "run" / "poses" / "poses.json").read_text())
    assert poses["source"] == "transforms"  # the simulator's cameras, not structure from motion
    log = [json.loads(line) for line in (tmp_path / "run" / "logs" / "train.jsonl").read_text().splitlines()]
    assert log and all(np.isfinite(r["loss"]) for r in log)


@pytest.mark.parametrize(("channels", "preset"), [(3, "forward"), (4, "fast")])
def test_train_auto_preset_follows_the_frames(tmp_path, channels, preset):
    """``--preset auto`` (the default): an object cut out of its background (image frames with alpha)
    trains in a box (``fast``), an opaque photograph's capture — these cameras all look ahead, a
    forward-facing capture — in NDC (``forward``); run.json records the choice and why, and an explicit
    --preset overrides it."""
    _image_scene(tmp_path / "scene", "colmap", channels)
    res = runner.invoke(app, ["train", str(tmp_path / "scene"), "-o", str(tmp_path / "run"), "--steps", "3",
                              "--device", "cpu"])
    assert res.exit_code == 0, res.output
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["preset"] == preset and info["config"]["space"] == ("ndc" if preset == "forward" else "box")
    assert info["capture"]["kind"] == "forward"
    assert info["preset_chosen"].startswith("auto: ") and f"preset {preset}" in res.output
    assert info["config"]["loss"] == "srgb" and "loss srgb" in res.output  # 8-bit frames: their sRGB error
    other = "fast" if preset == "forward" else "unbounded"
    res = runner.invoke(app, ["train", str(tmp_path / "scene"), "-o", str(tmp_path / "run2"), "--steps", "3",
                              "--device", "cpu", "--preset", other])
    assert res.exit_code == 0, res.output
    info = json.loads((tmp_path / "run2" / "run.json").read_text())
    assert info["preset"] == other and info["preset_chosen"] is None
    res = runner.invoke(app, ["train", str(tmp_path / "scene"), "-o", str(tmp_path / "run3"), "--preset", "fastest"])
    assert res.exit_code == 1 and "fastest" in res.output and "auto" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "run3" / "poses").exists()  # refused before any pose work


def test_train_gives_a_density_field_the_scenes_points_as_depth_cues(tmp_path, monkeypatch, colmap_points_scene):
    """A COLMAP scene with sparse points: ``rawfield train`` (preset auto: unbounded, a density field) hands
    the trainer cue rays from the training cameras that end on the run's (normalised) points, and run.json
    records their count; ``--no-depth-cues`` hands none and records 0, and ``--resume`` keeps that. (That
    such cues move a density field's depth to them: tests/radiance/test_depth_cues.py.)"""
    from rawfield.capture.poses import Poses
    from rawfield.radiance.train import Trainer

    g = np.random.default_rng(0)
    pts = np.concatenate([g.uniform(-0.8, 1.4, (200, 1)), g.uniform(-0.6, 0.6, (200, 1)),
                          g.uniform(2.5, 3.5, (200, 1))], 1)
    root = colmap_points_scene(4, pts)
    given = []
    init = Trainer.__init__

    def spy(self, *args, cues=None, **kw):
        given.append(cues)
        init(self, *args, cues=cues, **kw)

    monkeypatch.setattr(Trainer, "__init__", spy)
    for run, flag in (("cues", []), ("none", ["--no-depth-cues"])):
        res = runner.invoke(app, ["train", str(root), "-o", str(tmp_path / run), "--steps", "3", "--device", "cpu",
                                  *flag])
        assert res.exit_code == 0, res.output
        info = json.loads((tmp_path / run / "run.json").read_text())
        assert info["preset"] == "forward" and info["config"]["depth_weight"] > 0  # cameras that all look ahead
        assert ("depth cues:" in res.output) == (not flag)
        cues = given[-1]
        if flag:
            assert cues is None and info["depth_cues"] == 0
            continue
        assert cues is not None and cues.metric and info["depth_cues"] == len(cues) > 100
        run_points = Poses.load(tmp_path / run / "poses" / "poses.json").points
        ends = (cues.origins + cues.dirs * cues.depth[:, None]).double().numpy()
        assert np.linalg.norm(ends[:, None] - run_points[None], axis=-1).min(1).max() < 1e-4
    res = runner.invoke(app, ["train", str(root), "-o", str(tmp_path / "none"), "--resume", "--steps", "5",
                              "--device", "cpu"])
    assert res.exit_code == 0, res.output
    assert given[-1] is None  # a resumed run keeps its own choice

