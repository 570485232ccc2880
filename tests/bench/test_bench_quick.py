"""``rawfield bench --quick``: every section runs at tiny sizes and the report, JSON and plots
exist and hold numbers measured in the run."""

from __future__ import annotations

import json
import math

import pytest
from typer.testing import CliRunner

from rawfield.cli import app


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    res = CliRunner().invoke(app, ["bench", "--quick", "-o", str(out)])
    assert res.exit_code == 0, res.output
    return out


def test_report_has_every_section_with_numbers(report):
    doc = json.loads((report / "bench.json").read_text())
    assert doc["mode"] == "quick" and doc["machine"]["torch"]
    names = [s["name"] for s in doc["sections"]]
    assert names == ["demosaic", "develop", "radiance", "shutter", "fourier", "calibration", "merge"]
    md = (report / "bench.md").read_text()
    for s in doc["sections"]:
        assert s["title"] in md
        assert s["tables"], s["name"]
        values = [v for t in s["tables"] for row in t["rows"] for v in row if isinstance(v, int | float)]
        assert values and all(math.isfinite(v) for v in values), s["name"]
        for p in s["plots"]:
            png = report / p
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
            assert f"({p})" in md


def test_measured_relations_hold(report):
    doc = {s["name"]: s for s in json.loads((report / "bench.json").read_text())["sections"]}
    cpsnr = doc["demosaic"]["data"]["cpsnr_db"]
    # Menon beats bilinear in quality; our fused bilinear is faster than LibRaw's AHD
    assert cpsnr["rawfield menon2007"] > cpsnr["rawfield bilinear"] + 3
    ms = doc["demosaic"]["data"]["ms_per_mp"]
    assert ms["rawfield fused bilinear (numba)"] < ms["LibRaw AHD"]
    rows = doc["shutter"]["data"]["rows"]
    noisy = rows["noisy input"]
    assert noisy[1] == pytest.approx(23.33, abs=0.3)  # the sensor is set to the paper's 1/7 s input PSNR
    assert all(a > b for a, b in zip(noisy[1:], noisy[2:], strict=False))  # less light, more noise
    assert doc["fourier"]["data"]["rows"][0][0] == "none"
    shot_err = doc["calibration"]["data"]["noise"]["shot_err_pct"]
    assert max(shot_err) < 10


def test_unknown_section_is_a_clear_error(tmp_path):
    res = CliRunner().invoke(app, ["bench", "nope", "-o", str(tmp_path)])
    assert res.exit_code == 1 and "shutter" in res.output


def test_shutter_experiment_on_any_scene_with_its_parameters(shared, tmp_path):
    lego = shared("multiview", "lego")
    res = CliRunner().invoke(app, ["bench", "shutter", "--scene", str(lego), "--size", "12", "--seconds", "0.2",
                                   "--views", "6,1", "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    sec = json.loads((tmp_path / "bench.json").read_text())["sections"][0]
    assert sec["name"] == "shutter" and sec["data"]["scene"] == "lego" and sec["data"]["size"] == 12
    assert sec["data"]["seconds"] == 0.2 and "6 training views" in sec["tables"][0]["caption"]
    res = CliRunner().invoke(app, ["bench", "shutter", "--views", "6", "-o", str(tmp_path)])
    assert res.exit_code == 1 and "TRAIN,TEST" in res.output
