"""rawfield simulate → calibrate noise round trip, calibrate color, develop --profile."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rawpy
from typer.testing import CliRunner

from rawfield.cli import app
from rawfield.imageio import write_image

runner = CliRunner()


@pytest.fixture
def image(tmp_path):
    from rawfield.isp import encode, quantise
    from rawfield.sim.charts import reference_chart

    path = tmp_path / "chart.png"
    write_image(path, quantise(encode(reference_chart(400, 600), "srgb"), 8).transpose(1, 2, 0))
    return path


def test_simulate_then_calibrate_noise_agree(image, tmp_path):
    out = tmp_path / "burst"
    # ISO 3200 at 1/3200 s: the chart's exposure unchanged, read noise large enough to be measured
    # (at ISO 400 it is under 20% of the darkest patch's variance: ±15% from 12 frames, a statistical limit)
    res = runner.invoke(app, ["simulate", str(image), "-o", str(out), "--frames", "12", "--iso", "3200",
                              "--shutter", "1/3200", "--json"])
    assert res.exit_code == 0, res.output
    sim = json.loads(res.stdout)
    assert len(sim["files"]) == 12 and sim["profiles"][0]["iso"] == 3200
    with rawpy.imread(sim["files"][0]) as r:
        assert r.other.shutter_speed == pytest.approx(1 / 3200, rel=1e-3) and r.raw_pattern.tolist() == [[0, 1], [3, 2]]
    res = runner.invoke(app, ["calibrate", "noise", str(out), "--json", "-o", str(tmp_path / "prof.toml")])
    assert res.exit_code == 0, res.output
    fit = json.loads(res.stdout)
    truth, got = sim["profiles"][0]["noise"], fit["profiles"][0]["noise"]
    assert fit["profiles"][0]["iso"] == 3200 and fit["profiles"][0]["frames"] == 12
    for c in "RGB":  # same form and units, and the fit recovers what was simulated
        assert got[c]["shot"] == pytest.approx(truth[c]["shot"], rel=0.05)
        assert got[c]["read"] == pytest.approx(truth[c]["read"], rel=0.05)
    # the written profile drives the simulator
    res = runner.invoke(app, ["simulate", str(image), "-o", str(tmp_path / "again"), "--frames", "1", "--iso", "3200",
                              "--profile", str(tmp_path / "prof.toml"), "--json"])
    again = json.loads(res.stdout)["profiles"][0]["noise"]
    assert again["G"]["shot"] == pytest.approx(got["G"]["shot"], rel=1e-6)


def test_simulate_multiview_scene(shared, tmp_path):
    res = runner.invoke(app, ["simulate", str(shared("multiview", "lego")), "-o", str(tmp_path / "lego"),
                              "--frames", "3", "--max-size", "100", "--iso", "1600", "--json"])
    assert res.exit_code == 0, res.output
    files = json.loads(res.stdout)["files"]
    assert len(files) == 3
    with rawpy.imread(files[0]) as r:
        assert r.raw_image_visible.shape == (100, 100)


def test_calibrate_noise_errors(tmp_path, image):
    res = runner.invoke(app, ["simulate", str(image), "-o", str(tmp_path / "one"), "--frames", "1"])
    assert res.exit_code == 0
    res = runner.invoke(app, ["calibrate", "noise", str(tmp_path / "one")])
    assert res.exit_code == 1 and "at least 2" in res.output and "Traceback" not in res.output


def test_calibrate_color_and_develop_with_profile(shared, tmp_path):
    raw = shared("raw", "canon550d_colorchecker.dng")
    prof = tmp_path / "canon.json"
    res = runner.invoke(app, ["calibrate", "color", str(raw), "--grid", "715,630;1252,630;702,928;1262,928",
                              "--json", "-o", str(prof)])
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    assert len(rep["delta_e2000"]) == 24 and rep["loo_mean_delta_e2000"] >= rep["mean_delta_e2000"]
    assert np.asarray(json.loads(prof.read_text())["ccm"]["matrix"]).shape == (3, 3)
    res = runner.invoke(app, ["develop", str(raw), "-o", str(tmp_path / "dev"), "--profile", str(prof), "--wb",
                              "grey-world"])
    assert res.exit_code == 0, res.output
    side = json.loads((tmp_path / "dev" / "canon550d_colorchecker.json").read_text())
    assert side["settings"]["ccm"] is not None
    res = runner.invoke(app, ["calibrate", "color", str(raw)])
    assert res.exit_code == 1 and "--grid" in res.output


def test_calibrate_color_detects_the_chart(shared):
    pytest.importorskip("colour_checker_detection")
    from rawfield.calibration.colour import detect_patches, grid_patches
    from rawfield.capture import read_raw

    raw_path = shared("raw", "canon550d_colorchecker.dng")
    centres = detect_patches(read_raw(raw_path))
    hand = grid_patches([(715, 630), (1252, 630), (702, 928), (1262, 928)])
    assert np.abs(centres - hand).max() < 40  # the same 24 patches, in the same order
    res = runner.invoke(app, ["calibrate", "color", str(raw_path), "--detect", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["mean_delta_e2000"] < 4.0
