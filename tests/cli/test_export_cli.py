"""``rawfield train --preset sdf`` on a simulated burst, then ``rawfield export`` of its mesh and
point cloud, read back by an independent PLY reader; and the export errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from rawfield.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def sdf_run(tmp_path_factory):
    from rawfield.sim.scenes import write_tabletop_burst

    root = tmp_path_factory.mktemp("export")
    write_tabletop_burst(root / "raws", frames=6, width=64, height=48, iso=400, true_cameras=True)
    res = runner.invoke(app, ["train", str(root / "raws"), "-o", str(root / "run"), "--preset", "sdf",
                              "--steps", "20", "--device", "cpu"])
    assert res.exit_code == 0, res.output
    return root


def test_export_writes_a_coloured_mesh_and_a_point_cloud(sdf_run):
    plyfile = pytest.importorskip("plyfile", reason="plyfile (a dev dependency) reads the PLY back")
    info = json.loads((sdf_run / "run" / "run.json").read_text())
    assert info["config"]["field"] == "sdf"
    res = runner.invoke(app, ["export", str(sdf_run / "run"), "--mesh", str(sdf_run / "m.ply"), "--points",
                              str(sdf_run / "p.ply"), "--resolution", "48", "--stride", "4", "--device", "cpu"])
    assert res.exit_code == 0, res.output
    mesh = plyfile.PlyData.read(str(sdf_run / "m.ply"))
    n = mesh["vertex"].count
    assert n > 100 and f"vertices {n}" in res.output.replace("\n", " ")
    v = mesh["vertex"]
    for c in ("red", "green", "blue"):
        assert v[c].dtype == np.uint8
    assert np.isfinite(np.stack([v["nx"], v["ny"], v["nz"]])).all()
    assert mesh["face"].count > 100
    pts = plyfile.PlyData.read(str(sdf_run / "p.ply"))
    assert pts["vertex"].count > 0 and "face" not in [e.name for e in pts.elements]


def test_export_errors_are_clear(sdf_run, tmp_path):
    res = runner.invoke(app, ["export", str(sdf_run / "run"), "--device", "cpu"])
    assert res.exit_code != 0 and "--mesh" in res.output
    res = runner.invoke(app, ["export", str(tmp_path), "--mesh", str(tmp_path / "m.ply")])
    assert res.exit_code != 0 and "run" in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["export", str(sdf_run / "run"), "--mesh", str(tmp_path / "m.ply"), "--level", "99",
                              "--resolution", "16", "--device", "cpu"])
    assert res.exit_code != 0 and "level" in res.output and not (tmp_path / "m.ply").exists()
