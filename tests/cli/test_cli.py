"""The CLI through typer's CliRunner and as a real subprocess: inspect, develop."""

from __future__ import annotations

import json
import shutil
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


def test_help_is_fast_and_lazy():
    code = "import sys, rawfield.cli; sys.exit(int('torch' in sys.modules or 'colour' in sys.modules))"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
    assert "inspect" in runner.invoke(app, ["--help"]).output


def test_inspect_json_on_real_files(shared):
    files = [shared("raw", "canon550d_colorchecker.dng"), shared("raw", "kodak_dc50.kdc"),
             shared("raw", "edge", "lg_g4_linear_lossy.dng")]
    res = runner.invoke(app, ["inspect", "--json", *map(str, files)])
    assert res.exit_code == 0, res.output
    recs = json.loads(res.stdout)
    keys = {"path", "make", "model", "width", "height", "cfa", "black_level", "white_level", "as_shot_wb", "iso",
            "exposure_time", "f_number"}
    assert all(keys <= set(r) for r in recs)
    canon, kodak, lg = recs
    assert (canon["cfa"], canon["black_level"], canon["white_level"]) == ("RGGB", [2056.0] * 4, 15000.0)
    assert (canon["width"], canon["height"]) == (1734, 1156)
    assert kodak["cfa"] == "GRBG" and kodak["iso"] == 84 and kodak["exposure_time"] == pytest.approx(0.00435)
    assert lg["cfa"] is None and lg["f_number"] == 1.8


def test_inspect_bad_file_is_reported_without_traceback(shared, tmp_path):
    bad = tmp_path / "broken.nef"
    bad.write_bytes(b"\x00" * 1000)
    res = runner.invoke(app, ["inspect", str(bad), str(shared("raw", "edge", "gopro_hero6.gpr"))])
    assert res.exit_code == 1
    assert "Traceback" not in res.output and "broken.nef" in res.output and "gopro_hero6.gpr" in res.output


def test_develop_folder_with_a_truncated_file(shared, tmp_path, synthetic_dng):
    src = tmp_path / "in"
    src.mkdir()
    good = shutil.copy(synthetic_dng("RGGB"), src / "a_good.DNG")  # upper-case extension
    data = shared("raw", "kodak_dc50.kdc").read_bytes()
    (src / "b_cut.kdc").write_bytes(data[: len(data) // 3])
    shutil.copy(shared("raw", "kodak_dc50.kdc"), src / "c_kodak.kdc")
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in src.iterdir()}
    out = tmp_path / "out"
    res = runner.invoke(app, ["develop", str(src), "-o", str(out), "--format", "png"])
    assert res.exit_code == 1, res.output
    assert "b_cut.kdc" in res.output and "Traceback" not in res.output
    names = sorted(p.name for p in out.iterdir())
    assert names == ["a_good.json", "a_good.png", "c_kodak.json", "c_kodak.png"]  # nothing partial
    img, _ = read_image(out / "a_good.png")
    assert img.shape == (120, 180, 3) and img.dtype == np.uint8
    side = json.loads((out / "a_good.json").read_text())
    assert side["settings"]["demosaic"] == "menon2007" and side["rawfield_version"]
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in src.iterdir()} == before
    # a second run skips what is done; --overwrite redoes it
    mtime = (out / "a_good.png").stat().st_mtime_ns
    res2 = runner.invoke(app, ["develop", str(good), "-o", str(out)])
    assert res2.exit_code == 0 and "skipped" in res2.output and (out / "a_good.png").stat().st_mtime_ns == mtime
    res3 = runner.invoke(app, ["develop", str(good), "-o", str(out), "--overwrite", "--ev", "1"])
    assert res3.exit_code == 0 and json.loads((out / "a_good.json").read_text())["settings"]["ev"] == 1.0


def test_develop_exr_is_linear_and_matches_png(tmp_path, synthetic_dng):
    """The EXR (linear float) through the default look (``local``) and our display path equals the PNG within
    quantisation."""
    import torch

    from rawfield.isp import encode, quantise, tonemap

    dng = synthetic_dng()
    for fmt in ("exr", "png", "tiff"):
        assert runner.invoke(app, ["develop", str(dng), "-o", str(tmp_path / fmt), "--format", fmt]).exit_code == 0
    exr, attrs = read_image(tmp_path / "exr" / f"{dng.stem}.exr", float32=True)
    png, _ = read_image(tmp_path / "png" / f"{dng.stem}.png")
    tif, _ = read_image(tmp_path / "tiff" / f"{dng.stem}.tif")
    assert exr.shape == (120, 180, 3) and tif.dtype == np.uint16
    assert attrs["Make"] == "rawfield" and len(attrs["chromaticities"]) == 8
    ours = quantise(encode(tonemap(torch.from_numpy(exr).permute(2, 0, 1), "local"), "srgb"), 8).transpose(1, 2, 0)
    assert np.abs(ours.astype(int) - png.astype(int)).max() <= 1


def test_develop_bad_option_and_missing_input(tmp_path):
    res = runner.invoke(app, ["develop", str(tmp_path / "nope.dng"), "-o", str(tmp_path)])
    assert res.exit_code == 1 and "nope.dng" in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["develop", str(tmp_path), "-o", str(tmp_path / "o"), "--demosaic", "ahd"])
    assert res.exit_code == 1 and "menon2007" in res.output


def test_python_dash_m_rawfield_is_the_cli():
    """``python -m rawfield`` (the entry point ``torchrun -m rawfield train`` uses) runs the same app: its help
    lists the commands, and a bad command is a usage error, not a traceback."""
    ok = subprocess.run([sys.executable, "-m", "rawfield", "--help"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0 and all(c in ok.stdout for c in ("develop", "merge", "train", "render")), ok.stderr
    bad = subprocess.run([sys.executable, "-m", "rawfield", "no-such-command"], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr, bad.stderr
