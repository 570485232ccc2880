"""rawfield develop as a batch: parallel jobs, Dask, real files as a subprocess, OCIO views, EXR."""

from __future__ import annotations

import json
import os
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


@pytest.fixture
def folder(tmp_path, synthetic_dng):
    src = tmp_path / "raws"
    src.mkdir()
    for i, cfa in enumerate(["RGGB", "GBRG", "BGGR", "GRBG"]):
        shutil.copy(synthetic_dng(cfa, read_noise=1e-4, seed=i), src / f"frame_{i}.dng")
    return src


def outputs(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.suffix != ".json"}


def test_jobs_give_identical_outputs(folder, tmp_path):
    for jobs in (1, 2):
        res = runner.invoke(app, ["develop", str(folder), "-o", str(tmp_path / f"j{jobs}"), "--jobs", str(jobs)])
        assert res.exit_code == 0, res.output
    assert outputs(tmp_path / "j1") == outputs(tmp_path / "j2") and len(outputs(tmp_path / "j1")) == 4


def test_dask_cluster_gives_identical_outputs(folder, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        res = runner.invoke(app, ["develop", str(folder), "-o", str(tmp_path / "dask"),
                                  "--scheduler", cluster.scheduler_address])
        assert res.exit_code == 0, res.output
    assert runner.invoke(app, ["develop", str(folder), "-o", str(tmp_path / "local"), "--jobs", "1"]).exit_code == 0
    assert outputs(tmp_path / "dask") == outputs(tmp_path / "local")


@pytest.mark.slow
def test_unreachable_scheduler_is_a_clear_error(folder, tmp_path):
    pytest.importorskip("distributed")
    res = runner.invoke(app, ["develop", str(folder), "-o", str(tmp_path / "x"), "--scheduler", "tcp://127.0.0.1:9"])
    assert res.exit_code == 1 and "scheduler" in res.output and "Traceback" not in res.output


def test_view_and_half_exr(folder, tmp_path):
    f = folder / "frame_0.dng"
    res = runner.invoke(app, ["develop", str(f), "-o", str(tmp_path / "aces"), "--view",
                              "ACES 2.0 - SDR 100 nits (Rec.709)", "--format", "jpg"])
    assert res.exit_code == 0, res.output
    img, _ = read_image(tmp_path / "aces" / "frame_0.jpg")
    assert img.shape == (120, 180, 3) and img.dtype == np.uint8
    assert json.loads((tmp_path / "aces" / "frame_0.json").read_text())["settings"]["view"].startswith("ACES 2.0")
    res = runner.invoke(app, ["develop", str(f), "-o", str(tmp_path / "half"), "--format", "exr", "--half"])
    assert res.exit_code == 0
    exr, attrs = read_image(tmp_path / "half" / "frame_0.exr")
    assert exr.dtype == np.float16 and attrs["oiio:format"] == "half"
    res = runner.invoke(app, ["develop", str(f), "-o", str(tmp_path / "bad"), "--view", "Filmic"])
    assert res.exit_code == 1 and "ACES 2.0" in res.output


@pytest.mark.skipif(not BIN.exists(), reason="console script not installed in this environment")
def test_real_files_as_a_subprocess(shared, tmp_path):
    src = tmp_path / "real"
    src.mkdir()
    for rel in (("raw", "canon550d_colorchecker.dng"), ("raw", "kodak_dc50.kdc"),
                ("raw", "edge", "lg_g4_linear_lossy.dng"), ("raw", "edge", "gopro_hero6.gpr")):
        shutil.copy(shared(*rel), src / rel[-1])
    out = tmp_path / "out"
    res = subprocess.run([str(BIN), "develop", str(src), "-o", str(out), "--format", "tiff", "--jobs", "2"],
                         capture_output=True, text=True, env={**os.environ, "COLUMNS": "200"}, timeout=300)
    assert res.returncode == 1, res.stderr  # the GoPro file fails, the rest is developed
    assert "gopro_hero6.gpr" in res.stdout + res.stderr and "Traceback" not in res.stderr
    expect = {"canon550d_colorchecker": (1156, 1734), "kodak_dc50": (512, 768), "lg_g4_linear_lossy": (338, 600)}
    for stem, (h, w) in expect.items():
        img, attrs = read_image(out / f"{stem}.tif")
        assert img.shape == (h, w, 3) and img.dtype == np.uint16, stem
        assert attrs.get("Software", "").startswith("rawfield")
    _, attrs = read_image(out / "lg_g4_linear_lossy.tif")
    assert attrs["Make"] == "LG Mobile" and attrs["FNumber"] == pytest.approx(1.8)
    assert attrs["ExposureTime"] == pytest.approx(0.0005)
    assert not (out / "gopro_hero6.tif").exists()
