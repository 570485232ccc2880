"""Noise calibration recovers the simulator's gain and read noise (photon transfer)."""

from __future__ import annotations

import numpy as np
import pytest

from rawfield.calibration.noise import fit_burst, fit_flat_pairs
from rawfield.errors import CalibrationError
from rawfield.isp.noise import NoiseModel
from rawfield.sim.charts import reference_chart
from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, simulate_capture

TRUE_SHOT, TRUE_READ = [3e-4, 2e-4, 4e-4], [2e-5, 1e-5, 3e-5]


def burst(n: int, scene: Scene, iso: float = 100.0) -> tuple[np.ndarray, Sensor]:
    cam = Sensor(noise=NoiseModel(shot=TRUE_SHOT, read=TRUE_READ), read_post_gain=0.0)  # read ∝ gain²
    frames = []
    for i in range(n):
        c = simulate_capture(scene, cam, CaptureSettings(iso=iso, seed=i))
        frames.append((c.counts.astype(np.float64) - cam.black_level) / (cam.white_level - cam.black_level))
    return np.stack(frames), cam


@pytest.mark.parametrize("iso", [100.0, 400.0])
def test_burst_of_a_static_scene_recovers_noise_within_5_percent(iso):
    """16 frames of a 240x360 chart (gradients + patches span the signal range)."""
    frames, _ = burst(16, Scene(reference_chart(240, 360)), iso)
    fit = fit_burst(frames, "RGGB", iso=iso)
    g = iso / 100
    for i, c in enumerate("RGB"):
        assert fit.shot[c] == pytest.approx(TRUE_SHOT[i] * g, rel=0.05), c
        assert fit.read[c] == pytest.approx(TRUE_READ[i] * g * g, rel=0.05), c


def test_flat_field_pairs_cancel_fixed_pattern():
    cam = Sensor(noise=NoiseModel(shot=TRUE_SHOT, read=TRUE_READ, prnu=0.02))
    pairs = []
    import torch

    for level in (0.0, 0.05, 0.2, 0.5, 0.8):
        flat = Scene(torch.full((3, 128, 128), level))
        pair = []
        for s in (0, 1):
            c = simulate_capture(flat, cam, CaptureSettings(seed=int(level * 100) * 2 + s))
            pair.append((c.counts.astype(np.float64) - cam.black_level) / (cam.white_level - cam.black_level))
        pairs.append(tuple(pair))
    fit = fit_flat_pairs(pairs, "RGGB", n_bins=16, min_pixels=500)
    # flat colour: the camera sees a neutral flat with per-channel levels, so each channel gets its own points
    for i, c in enumerate("RGB"):
        assert fit.shot[c] == pytest.approx(TRUE_SHOT[i], rel=0.1)
        assert fit.read[c] == pytest.approx(TRUE_READ[i], rel=0.1)


def test_bad_inputs_give_calibration_errors():
    with pytest.raises(CalibrationError, match="at least 2"):
        fit_burst(np.zeros((1, 8, 8)), "RGGB")
    with pytest.raises(CalibrationError, match="levels"):
        fit_burst(np.full((4, 64, 64), 0.3) + np.random.default_rng(0).normal(0, 1e-3, (4, 64, 64)), "RGGB",
                  min_pixels=100)
    with pytest.raises(CalibrationError, match="usable"):
        fit_burst(np.ones((4, 32, 32)), "RGGB")  # all saturated
    with pytest.raises(CalibrationError, match="NaN"):
        fit_burst(np.full((3, 8, 8), np.nan), "RGGB")
    with pytest.raises(CalibrationError, match="sizes"):
        fit_flat_pairs([(np.zeros((4, 4)), np.zeros((4, 6))), (np.zeros((4, 4)), np.zeros((4, 4)))], "RGGB")
    fit = fit_burst(np.random.default_rng(1).normal(0.5, 1e-9, (3, 64, 64)) * np.linspace(0.1, 1, 64), "RGGB",
                    min_pixels=100)  # tiny variances: a finite fit, never NaN
    assert all(np.isfinite(v) for v in [*fit.shot.values(), *fit.read.values()])


@pytest.mark.slow
@pytest.mark.parametrize("iso", [100, 1600, 6400])
def test_calibration_from_dngs_within_3_percent_up_to_iso_6400(iso, tmp_path):
    """16 DNGs of the chart from the default sensor, exposure held (shutter ∝ 1/ISO), through
    `calibrate_files` as `rawfield calibrate noise` runs it: the fit sees counts floored at 0 and
    clipped at white, and recovers shot and read noise within 3% on every channel (before the fix:
    R shot −6.5% at ISO 1600; a negative shot noise at ISO 6400)."""
    from rawfield.calibration.noise import calibrate_files
    from rawfield.sim.sensor import noise_at_iso, write_capture

    sensor, scene = Sensor(), Scene(reference_chart(400, 600))
    files = []
    for i in range(16):
        st = CaptureSettings(shutter=(1 / 100) * 100 / iso, iso=iso, seed=1000 * iso + i)
        files.append(write_capture(tmp_path / f"f{i:02d}.dng", simulate_capture(scene, sensor, st), sensor))
    fit = calibrate_files(files)["profiles"][0]["noise"]
    truth = noise_at_iso(sensor, CaptureSettings(iso=iso))
    for k, c in enumerate("RGB"):
        assert fit[c]["shot"] == pytest.approx(truth.shot[k], rel=0.03), c
        assert fit[c]["read"] == pytest.approx(truth.read[k], rel=0.03), c

