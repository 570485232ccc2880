"""What a photographer meets in the first minute: start-up imports, numba's cache, clean exits
(no nanobind lines), shutter strings, highlight roll-off under BaselineExposure, camera names from
the TIFF tags, stale temporaries swept."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent / "rawfield"


def _run(args: list[str], **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return subprocess.run(args, capture_output=True, text=True, timeout=300, env=env, **kw)


def test_the_fused_develop_imports_neither_torch_nor_colour_science(synthetic_dng, tmp_path):
    dng = synthetic_dng()
    code = ("import sys; from pathlib import Path; from rawfield.workflows.develop import develop_file; "
            "from rawfield.isp.config import get_preset; "
            f"r = develop_file(Path({str(dng)!r}), Path({str(tmp_path)!r}), get_preset('default'), 'png'); "
            "print(r.status, 'torch' in sys.modules, 'colour' in sys.modules, 'numba' in sys.modules)")
    res = _run([sys.executable, "-c", code])
    # nor numba, for one small frame: the numpy Menon costs less than numba's start-up
    assert res.stdout.split() == ["done", "False", "False", "False"], res.stderr


def test_a_second_process_loads_every_numba_kernel_from_the_cache(synthetic_dng, tmp_path):
    dng = synthetic_dng()
    code = ("import numba, torch; from rawfield.capture import read_raw; from rawfield.isp import develop; "
            "from rawfield.isp import kernels; from rawfield.isp.kernels import bilinear, menon, resample; "
            "from rawfield.isp.merge.warp import resample_planes; "
            f"raw = read_raw({str(dng)!r}); develop(raw, demosaic='bilinear'); develop(raw, demosaic='menon2007'); "
            "resample_planes(torch.rand(64, 64), torch.rand(2, 32, 32), 'RGGB'); "
            "ds = [v for m in (bilinear, menon, resample) for v in vars(m).values() "
            "if isinstance(v, numba.core.registry.CPUDispatcher) and v.signatures]; "
            "print(len(ds), sum(sum(d.stats.cache_misses.values()) for d in ds), "
            "sum(sum(d.stats.cache_hits.values()) for d in ds))")
    _run([sys.executable, "-c", code])  # compiles (or loads) and fills the cache
    n, misses, hits = map(int, _run([sys.executable, "-c", code]).stdout.split())
    assert n >= 7 and misses == 0 and hits >= n


@pytest.mark.parametrize("command", ["inspect", "develop", "simulate", "calibrate-noise", "calibrate-color"])
def test_commands_exit_without_nanobind_leak_reports(command, synthetic_dng, tmp_path):
    dng = synthetic_dng()
    args = {"inspect": ["inspect", str(dng)],
            "develop": ["develop", str(dng), "-o", str(tmp_path / "out")],
            "simulate": ["simulate", str(_png(tmp_path)), "-o", str(tmp_path / "sim"), "--frames", "2",
                         "--shutter", "1/60"],
            "calibrate-noise": ["calibrate", "noise", str(_burst(tmp_path))],
            "calibrate-color": ["calibrate", "color", str(_chart_dng(tmp_path)), "--grid",
                                "50,33;549,33;50,231;549,231"]}[command]
    res = _run([str(BIN), *args])
    assert res.returncode == 0, res.stderr
    assert "nanobind" not in res.stderr and "leaked" not in res.stderr, res.stderr[-2000:]


def _png(tmp_path: Path) -> Path:
    from rawfield.imageio import write_image

    return write_image(tmp_path / "img.png", (np.random.default_rng(0).random((40, 60, 3)) * 255).astype(np.uint8))


def _burst(tmp_path: Path) -> Path:
    from rawfield.sim.charts import reference_chart, write_synthetic_dng

    folder = tmp_path / "burst"
    scene = reference_chart(240, 360)
    for i in range(4):
        write_synthetic_dng(folder / f"f{i}.dng", scene, seed=i)
    return folder


def _chart_dng(tmp_path: Path) -> Path:
    from rawfield.sim.charts import write_synthetic_dng

    return write_synthetic_dng(tmp_path / "chart.dng")  # the 400x600 chart: patch (0, 0) centred at (50, 33)


@pytest.mark.parametrize("text, seconds", [("1/60", 1 / 60), ("1/8000", 1 / 8000), ("0.5", 0.5), ("2", 2.0),
                                           ('2"', 2.0), ("1/3s", 1 / 3), (" 1/125 ", 1 / 125), ("30\"", 30.0),
                                           (0.25, 0.25)])
def test_shutter_strings_as_cameras_write_them(text, seconds):
    from rawfield.capture.metadata import parse_shutter

    assert parse_shutter(text) == pytest.approx(seconds)


@pytest.mark.parametrize("text", ["fast", "1/0", "-1/60", "0", "", "1/60/2", "nan"])
def test_bad_shutter_strings_raise_a_typed_error(text):
    from rawfield.capture.metadata import parse_shutter
    from rawfield.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="shutter"):
        parse_shutter(text)


def test_simulate_takes_a_fractional_shutter(tmp_path):
    res = _run([str(BIN), "simulate", str(_png(tmp_path)), "-o", str(tmp_path / "s"), "--frames", "1",
                "--shutter", "1/60", "--json"])
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["shutter"] == pytest.approx(1 / 60)
    bad = _run([str(BIN), "simulate", str(_png(tmp_path)), "-o", str(tmp_path / "s2"), "--shutter", "soon"])
    assert bad.returncode != 0 and "shutter" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_baseline_exposure_keeps_highlights_by_default(tmp_path):
    """A +2.65 EV BaselineExposure DNG of a scene with bright areas: the default look rolls the
    highlights off (clipped output pixels ≤ clipped raw pixels + 1%); --tonemap none still clips; without
    the lift the mid-tones are a clip's and nothing reaches white."""
    import torch

    from rawfield.capture import read_raw
    from rawfield.isp import develop
    from rawfield.sim.charts import write_synthetic_dng

    h, w = 120, 180
    yy, xx = torch.meshgrid(torch.linspace(0, 1, h), torch.linspace(0, 1, w), indexing="ij")
    sky = 0.05 + 0.9 * xx  # a ramp up to near white: lifted by 2.65 EV most of it would clip
    scene = torch.stack([sky * 0.8, sky * 0.9, sky]).clamp(0, 1)
    dng = write_synthetic_dng(tmp_path / "log.dng", scene, ev=0.0, baseline_exposure=2.65)
    raw = read_raw(dng)
    assert raw.metadata.baseline_exposure == pytest.approx(2.65)
    raw_clipped = float((raw.array >= raw.white_level_max()).mean())
    out = develop(raw)
    clipped = float((out == 255).any(-1).mean())
    assert clipped <= raw_clipped + 0.01, (clipped, raw_clipped)
    hard = develop(raw, tonemap="none")
    assert float((hard == 255).any(-1).mean()) > 0.3  # the old look: most of the ramp blown out
    plain = develop(raw, baseline_exposure=False)  # no lift: the mid-tones as a clip renders them
    clip = develop(raw, baseline_exposure=False, tonemap="none")
    from rawfield.isp.kernels.local import LOCAL_KNEE, LOCAL_TARGET

    knee = LOCAL_TARGET * 2.0**-LOCAL_KNEE  # display-linear: the local operator's knee (0.125 of white)
    code = round(255 * (1.055 * (0.8 * knee) ** (1 / 2.4) - 0.055))  # sRGB code of 0.8 × the knee
    mid = (clip < code).all(-1)  # under the knee (with room for the base's smoothing)
    assert mid.mean() > 0.04 and np.abs(plain[mid].astype(int) - clip[mid].astype(int)).max() <= 1
    assert float((plain == 255).any(-1).mean()) == 0.0  # and the highlights roll off short of white


def test_make_and_model_fall_back_to_unique_camera_model(tmp_path):
    from rawfield.capture import read_raw, write_dng

    counts = np.full((32, 32), 1000, np.uint16)
    p = write_dng(tmp_path / "u.dng", counts, make=None, model=None, unique_camera_model="Phone Co Model 7")
    md = read_raw(p).metadata
    assert md.model == "Phone Co Model 7" and md.make == "Phone"
    from rawfield.capture.metadata import _camera_names

    assert _camera_names({"UniqueCameraModel": "Acme Z9"}) == ("Acme", "Acme Z9")
    assert _camera_names({"Make": "  ", "Model": b"M2\x00"}) == ("M2", "M2")
    q = write_dng(tmp_path / "m.dng", counts, make="Acme", model="X1")
    assert (read_raw(q).metadata.make, read_raw(q).metadata.model) == ("Acme", "X1")


def test_a_rerun_sweeps_stale_temporaries_of_a_killed_batch(synthetic_dng, tmp_path):
    from rawfield.isp.config import get_preset
    from rawfield.workflows.develop import develop_batch

    out = tmp_path / "out"
    out.mkdir()
    stale = out / ".img.x1y2z3.tmp.png"
    stale.write_bytes(b"half a file")
    fresh = out / ".img2.abc123.tmp.png"  # a concurrent writer's live file: kept
    fresh.write_bytes(b"being written")
    os.utime(stale, (1e9, 1e9))
    other = out / "notes.tmp.txt"  # not ours: left alone
    other.write_text("keep")
    res = develop_batch([synthetic_dng()], out, get_preset("default"), "png")
    assert res[0].status == "done" and not stale.exists() and other.exists() and fresh.exists()
