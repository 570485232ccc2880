"""``rawfield merge`` end to end: simulated handheld bursts and brackets as DNGs, the merged DNG read
back by rawpy and developed, typed errors for bad bursts, inputs untouched, outputs atomic."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import rawpy
import torch
from typer.testing import CliRunner

from rawfield.cli import app
from rawfield.imageio import write_image
from rawfield.isp.merge import SPATIAL

runner = CliRunner()


@pytest.fixture
def scene_png(tmp_path):
    g = torch.Generator().manual_seed(0)
    x = torch.nn.functional.interpolate(torch.rand(1, 3, 30, 40, generator=g), size=(180, 240), mode="bicubic",
                                        align_corners=False)[0].clamp(0, 1)
    return write_image(tmp_path / "scene.png", (x.permute(1, 2, 0).numpy() * 200 + 20).astype(np.uint8))


def _digest(folder) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_merge_a_shaken_burst_into_a_dng_rawpy_and_develop_read(scene_png, tmp_path):
    res = runner.invoke(app, ["simulate", str(scene_png), "-o", str(tmp_path / "burst"), "--frames", "6",
                              "--iso", "1600", "--shutter", "1/1600", "--shake", "1.5", "--cfa", "GRBG", "--json"])
    assert res.exit_code == 0, res.output
    sim = json.loads(res.stdout)
    assert len(sim["motion"]) == 6 and sim["motion"][0] == {"dy": 0.0, "dx": 0.0, "angle_deg": 0.0}
    before = _digest(tmp_path / "burst")
    out = tmp_path / "merged.dng"
    res = runner.invoke(app, ["merge", str(tmp_path / "burst"), "-o", str(out), "--reference", "0"])
    assert res.exit_code == 0, res.output
    assert _digest(tmp_path / "burst") == before  # the inputs are never touched
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["reference_index"] == 0 and len(side["frames"]) == 6 and "DNG NoiseProfile" in side["noise_source"]
    assert side["warp"] == "demosaic" and side["spatial"] == SPATIAL  # the CLI's default is the library's
    res = runner.invoke(app, ["merge", str(tmp_path / "burst"), "-o", str(tmp_path / "planes.dng"), "--warp", "planes",
                              "--spatial", "0"])
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "planes.json").read_text())["warp"] == "planes"
    assert json.loads((tmp_path / "planes.json").read_text())["spatial"] == 0.0
    res = runner.invoke(app, ["merge", str(tmp_path / "burst"), "-o", str(tmp_path / "neg.dng"), "--spatial", "-1"])
    assert res.exit_code != 0 and "spatial" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "neg.dng").exists()
    res = runner.invoke(app, ["merge", str(tmp_path / "burst"), "-o", str(tmp_path / "bad.dng"), "--warp", "sinc"])
    assert res.exit_code != 0 and "warp" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "bad.dng").exists()  # nothing half-written
    with rawpy.imread(str(out)) as r:
        assert r.raw_image_visible.shape == (180, 240) and r.black_level_per_channel == [1024] * 4
        assert r.white_level == 16383 and r.raw_pattern.tolist() == [[1, 0], [2, 3]]  # GRBG
    from rawfield.capture import read_raw

    raw = read_raw(out)
    shot = raw.metadata.noise_profile[1][0]
    assert shot == pytest.approx(sim["profiles"][0]["noise"]["G"]["shot"] / 6, rel=1e-3)  # noise / N
    res = runner.invoke(app, ["develop", str(out), "-o", str(tmp_path / "dev")])
    assert res.exit_code == 0 and (tmp_path / "dev" / "merged.png").is_file()
    res = runner.invoke(app, ["merge", str(tmp_path / "burst"), "-o", str(tmp_path / "merged.exr")])
    assert res.exit_code == 0, res.output
    from rawfield.imageio import read_image

    lin, _ = read_image(tmp_path / "merged.exr")
    assert lin.shape == (180, 240, 3) and lin.dtype == np.float32


def test_bracket_merge_writes_a_baseline_exposure(scene_png, tmp_path):
    burst = tmp_path / "bracket"
    for i, shutter in enumerate(("1/100", "1/400", "1/1600")):
        res = runner.invoke(app, ["simulate", str(scene_png), "-o", str(burst), "--frames", "1", "--seed", str(i),
                                  "--shutter", shutter, "--iso", "400"])
        assert res.exit_code == 0, res.output
        (burst / "scene_000.dng").rename(burst / f"b{i}.dng")
    out = tmp_path / "hdr.dng"
    res = runner.invoke(app, ["merge", str(burst), "-o", str(out), "--hdr"])
    assert res.exit_code == 0, res.output
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["mode"] == "bracket" and side["baseline_exposure_added"] >= 0
    from rawfield.capture import read_raw

    raw = read_raw(out)
    assert raw.metadata.baseline_exposure == pytest.approx(side["baseline_exposure_added"], abs=1e-6)
    assert raw.white_level_max() == 65535


def test_bad_bursts_get_typed_errors_naming_the_file(scene_png, tmp_path):
    one = tmp_path / "one"
    runner.invoke(app, ["simulate", str(scene_png), "-o", str(one), "--frames", "1"])
    res = runner.invoke(app, ["merge", str(one), "-o", str(tmp_path / "m.dng")])
    assert res.exit_code == 1 and "at least 2" in res.output and "Traceback" not in res.output
    still = tmp_path / "still"
    runner.invoke(app, ["simulate", str(scene_png), "-o", str(still), "--frames", "3"])
    res = runner.invoke(app, ["merge", str(still), "-o", str(tmp_path / "h.dng"), "--hdr"])
    assert res.exit_code == 1 and "different exposures" in res.output
    from rawfield.capture import write_dng

    write_dng(still / "odd.dng", np.full((64, 96), 2000, np.uint16))  # another size in the folder
    res = runner.invoke(app, ["merge", str(still), "-o", str(tmp_path / "m2.dng")])
    assert res.exit_code == 1 and "odd.dng" in res.output
    assert not (tmp_path / "m.dng").exists() and not (tmp_path / "m2.dng").exists()  # nothing half-written
