"""The capture simulator runs only the effects a scene calls for, and every planned effect matters."""

from __future__ import annotations

import numpy as np
import pytest
import rawpy
import torch

from rawfield.capture import read_raw
from rawfield.isp.noise import NoiseModel
from rawfield.sim import sensor as sim
from rawfield.sim.charts import reference_chart
from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, plan, simulate_capture, write_capture

QUIET = NoiseModel(shot=[0.0] * 3, read=[0.0] * 3)


@pytest.fixture
def chart_scene():
    return Scene(reference_chart(60, 90) * 0.8)


def test_flat_pinhole_still_scene_plans_the_minimum(chart_scene):
    cam = Sensor(noise=QUIET)
    assert plan(chart_scene, cam, CaptureSettings()) == ["camera_colour", "mosaic", "noise:clip", "quantise"]
    flat_in_focus = Scene(chart_scene.radiance, depth=torch.full((60, 90), 2.0))
    st = CaptureSettings(f_number=2.0, focus_distance=2.0)
    assert "defocus" not in plan(flat_in_focus, cam, st)
    assert "defocus" in plan(Scene(chart_scene.radiance, depth=torch.full((60, 90), 0.5)), cam, st)
    assert "motion_blur" not in plan(chart_scene, cam, CaptureSettings(motion=(0.1, 0.0)))


def test_skipped_effects_are_never_called(chart_scene, monkeypatch):
    called: list[str] = []
    for name in list(sim.EFFECTS):
        fn = sim.EFFECTS[name]
        monkeypatch.setitem(sim.EFFECTS, name, (lambda n, f: lambda x, ctx: called.append(n) or f(x, ctx))(name, fn))
    simulate_capture(chart_scene, Sensor(noise=QUIET), CaptureSettings())
    assert called == ["camera_colour", "mosaic", "noise:clip"]
    for skipped in ("exposure", "defocus", "motion_blur", "vignetting", "noise:shot", "noise:read", "noise:row"):
        assert skipped not in called


EVERY = dict(
    camera=Sensor(noise=NoiseModel(shot=[2e-4] * 3, read=[1e-5] * 3, row=1e-6, prnu=0.01, dsnu=1e-4),
                  vignetting=(-0.3, 0.0), focal_length_mm=10.0),
    settings=CaptureSettings(shutter=1 / 50, iso=200, f_number=1.4, focus_distance=1.0, motion=(3.0, 1.0), seed=4),
)


def test_every_planned_effect_changes_the_output(chart_scene, monkeypatch):
    scene = Scene(chart_scene.radiance * 0.5, depth=torch.linspace(0.5, 4.0, 90).expand(60, 90).contiguous())
    steps = plan(scene, EVERY["camera"], EVERY["settings"])
    assert steps == ["exposure", "defocus", "motion_blur", "vignetting", "camera_colour", "mosaic", "noise:prnu",
                     "noise:shot", "noise:read", "noise:dsnu", "noise:row", "noise:clip", "quantise"]
    full = simulate_capture(scene, EVERY["camera"], EVERY["settings"], normalised=True).counts
    for name in steps[:-1]:
        if name in ("camera_colour", "mosaic"):
            continue  # structural: without them the output is not a raw mosaic at all
        monkeypatch.setitem(sim.EFFECTS, name, lambda x, ctx: x)
        without = simulate_capture(scene, EVERY["camera"], EVERY["settings"], normalised=True).counts
        monkeypatch.undo()
        assert float((without - full).abs().max()) > 1e-4, f"{name} made no difference"


def test_defocus_blurs_off_the_focus_plane(chart_scene):
    near, far = torch.full((60, 45), 1.0), torch.full((60, 45), 6.0)
    scene = Scene(chart_scene.radiance, depth=torch.cat([near, far], 1))
    st = CaptureSettings(f_number=1.4, focus_distance=1.0)
    cam = Sensor(noise=QUIET, focal_length_mm=10.0)  # blur circle of the far half: ~10 px
    assert float(sim.circle_of_confusion_px(torch.tensor([6.0]), cam, st)) == pytest.approx(10.0, rel=0.05)
    sharp = simulate_capture(Scene(chart_scene.radiance), cam, CaptureSettings(), normalised=True)
    out = simulate_capture(scene, cam, st, normalised=True)
    d = (out.counts - sharp.counts).abs()[0]
    assert float(d[:, 5:35].max()) < 1e-6 and float(d[:, 55:85].mean()) > 1e-3


def test_exposure_iso_and_noise_scaling():
    cam = Sensor(noise=NoiseModel(shot=[1e-4] * 3, read=[1e-6] * 3), read_post_gain=0.0)  # all read pre-gain
    m = sim.noise_at_iso(cam, CaptureSettings(iso=400))
    assert m.shot == pytest.approx((4e-4,) * 3) and m.read == pytest.approx((1.6e-5,) * 3)
    assert sim.exposure_gain(cam, CaptureSettings(shutter=1 / 50, iso=200)) == pytest.approx(4.0)
    post = Sensor(noise=NoiseModel(shot=[1e-4] * 3, read=[1e-6] * 3), read_post_gain=0.75)
    assert sim.noise_at_iso(post, CaptureSettings(iso=400)).read == pytest.approx((0.75e-6 + 0.25e-6 * 16,) * 3)


def test_default_sensor_read_noise_follows_brooks_2019_and_rarely_clips_at_black():
    """Read variance at the gain where shot noise is Brooks et al.'s largest (0.012 ≈ ISO 6400 here)
    sits on their fitted line log read = 2.18 log shot + 1.20 (their σ is 0.26 in log); and at ISO
    6400 fewer than 0.1% of black pixels clip at 0 counts."""
    import math

    cam = Sensor()
    for iso in (800, 3200, 6400):
        m = sim.noise_at_iso(cam, CaptureSettings(iso=iso))
        brooks = math.exp(2.18 * math.log(m.shot[0]) + 1.20)
        if m.shot[0] > 5e-3:  # where the pre-gain term dominates, as in Brooks' high-gain data
            assert abs(math.log(m.read[0] / brooks)) < 0.26
    dark = simulate_capture(Scene(torch.zeros(3, 200, 300)), cam, CaptureSettings(iso=6400, seed=1))
    assert float((dark.counts == 0).mean()) < 1e-3


def test_dng_burst_reads_back_with_rawpy(tmp_path, chart_scene):
    cam = Sensor(cfa="GRBG", black_level=256, white_level=4095, noise=NoiseModel(shot=[3e-4] * 3, read=[2e-5] * 3))
    files = []
    for i in range(3):
        st = CaptureSettings(shutter=1 / 30, iso=800, seed=i)
        files.append(write_capture(tmp_path / f"f{i}.dng", simulate_capture(chart_scene, cam, st), cam))
    with rawpy.imread(str(files[0])) as r:
        assert r.raw_pattern.tolist() == [[1, 0], [2, 3]] and r.black_level_per_channel == [256] * 4
        assert r.white_level == 4095 and r.other.shutter_speed == pytest.approx(1 / 30, rel=1e-4)
        assert r.other.iso_speed == 800
        wb = np.asarray(r.camera_whitebalance[:3])
        cap = simulate_capture(chart_scene, cam, CaptureSettings(shutter=1 / 30, iso=800, seed=0))
        np.testing.assert_allclose(wb / wb[1], cap.neutral[1] / cap.neutral, rtol=1e-4)  # LibRaw's WB = 1/neutral
    raw = read_raw(files[1])
    md = raw.metadata
    assert raw.cfa == "GRBG" and md.iso == 800 and md.exposure_time == pytest.approx(1 / 30)
    g = 800 / 100 * (1 / 30) / (1 / 100)  # exposure gain 26.7: the scene saturates partly
    f = cam.read_post_gain  # NoiseProfile = the noise at ISO 800: read = base · (f + (1 − f)·8²)
    assert md.noise_profile == [pytest.approx((3e-4 * 8, 2e-5 * (f + (1 - f) * 64)))] * 3
    np.testing.assert_allclose(md.calibration.colour_matrices[0], cam.xyz_to_camera, atol=1e-4)
    assert g > 1 and bool(raw.saturated.any())
    a, b = (read_raw(f).data for f in files[:2])
    assert float((a - b).abs().mean()) > 0  # different seeds, different noise
