"""The camera's own noise for the nll loss: profile → DNG NoiseProfile → an estimate from single
frames (calibration.noise.frame_noise_models, fit_frames), one model per ISO."""

from __future__ import annotations

import numpy as np
import pytest

from rawfield.calibration.noise import fit_frames, frame_noise_models
from rawfield.capture.burst import Burst
from rawfield.capture.dng import write_dng


def _bracket(folder, isos=(100, 100, 400, 400)):
    g = np.random.default_rng(0)
    paths = []
    for i, iso in enumerate(isos):
        prof = [(1e-4 * iso / 100, 2e-6 * (iso / 100) ** 2)] * 3
        paths.append(write_dng(folder / f"f{i}.dng", g.integers(600, 9000, (64, 64)).astype(np.uint16),
                               black_level=512, white_level=16383, exposure_time=0.01 * 100 / iso, iso=iso,
                               noise_profile=prof))
    return paths


def test_bracket_with_two_isos_gets_two_models_from_the_noise_profile(tmp_path):
    paths = _bracket(tmp_path)
    models, ids, rec = frame_noise_models(Burst.from_files(paths))
    assert rec["source"] == "dng NoiseProfile" and len(models) == 2 and ids == [0, 0, 1, 1]
    np.testing.assert_allclose(models[0].shot, 1e-4, rtol=1e-6)
    np.testing.assert_allclose(models[1].shot, 4e-4, rtol=1e-6)
    np.testing.assert_allclose(models[1].read, 2e-6 * 16, rtol=1e-6)
    binned, _, _ = frame_noise_models(Burst.from_files(paths, binning=2))  # a mean of 4 samples: variance / 4
    np.testing.assert_allclose(binned[1].shot, 1e-4, rtol=1e-6)
    assert [m["iso"] for m in rec["models"]] == [100, 400]


def test_a_profile_comes_first(tmp_path):
    paths = _bracket(tmp_path)
    profile = {"camera": "x", "profiles": [{"iso": 100, "noise": {c: {"shot": 3e-4, "read": 1e-6} for c in "RGB"}}]}
    models, ids, rec = frame_noise_models(Burst.from_files(paths), profile)
    assert rec["source"] == "profile" and ids == [0, 0, 1, 1]
    np.testing.assert_allclose(models[0].shot, 3e-4)
    np.testing.assert_allclose(models[1].shot, 12e-4)  # scaled to ISO 400: shot ∝ gain, read ∝ gain²
    np.testing.assert_allclose(models[1].read, 16e-6)


@pytest.fixture(scope="module")
def tabletop_frames():
    from rawfield.sim.scenes import Tabletop, arc_cameras, render_truth
    from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, noise_at_iso, simulate_capture

    sensor, iso = Sensor(), 3200.0
    st = CaptureSettings(shutter=1 / 100 * 100 / iso, iso=iso)
    frames = []
    for i, cam in enumerate(arc_cameras(3, 320, 240)):
        cap = simulate_capture(Scene(render_truth(Tabletop(), cam)[0]), sensor,
                               CaptureSettings(shutter=st.shutter, iso=iso, seed=i))
        frames.append((cap.counts.astype(np.float64) - sensor.black_level) / (sensor.white_level - sensor.black_level))
    return frames, noise_at_iso(sensor, st)


def test_single_frame_estimate_of_a_textured_multiview_burst(tabletop_frames):
    """Three different views (no temporal statistics possible) of a finely textured scene at ISO
    3200: the estimate lands within 20% of the simulator's noise (measured: −3…+13% shot, +9…+12%
    read). The oracle is the simulator's own noise model, which the estimator never sees."""
    frames, truth = tabletop_frames
    fit = fit_frames(frames, "RGGB")
    for c in "RGB":
        assert fit.shot[c] == pytest.approx(truth.shot[0], rel=0.2)
        assert fit.read[c] == pytest.approx(truth.read[0], rel=0.2)


def test_estimate_is_the_fallback_and_needs_a_cfa(tmp_path):
    g = np.random.default_rng(1)
    flat = np.full((256, 256), 3000.0) + np.linspace(0, 8000, 256)[None]
    paths = []
    for i in range(2):
        noisy = flat + g.normal(0, 40, flat.shape)
        paths.append(write_dng(tmp_path / f"n{i}.dng", noisy.astype(np.uint16), black_level=512, white_level=16383,
                               exposure_time=0.01, iso=200))
    models, ids, rec = frame_noise_models(Burst.from_files(paths))
    assert rec["source"] == "estimate from the frames" and ids == [0, 0]
    read = (40 / (16383 - 512)) ** 2  # pure read noise here (constant σ = 40 counts)
    np.testing.assert_allclose(models[0].read, read, rtol=0.25)
    linear = write_dng(tmp_path / "lin.dng", np.full((64, 64, 3), 3000, np.uint16), cfa=None, black_level=512,
                       white_level=16383, exposure_time=0.01, iso=200)
    from rawfield.errors import CalibrationError

    with pytest.raises(CalibrationError, match="without a CFA"):
        frame_noise_models(Burst.from_files([linear]))
