"""Colour (CCM, ΔE2000) and sensor (black level, defects, lens shading) calibration."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rawfield.calibration.colour import (
    apply_ccm,
    calibrate_ccm,
    camera_rgb_of_raw,
    colorchecker_xyz,
    fit_ccm,
    grid_patches,
    load_rawtoaces_camera,
    load_reflectances_csv,
    spectral_capture,
)
from rawfield.calibration.sensor import calibrate_dark, calibrate_flat
from rawfield.capture import read_raw
from rawfield.errors import CalibrationError, UnknownMethodError
from rawfield.isp import lens_shading
from rawfield.isp.noise import NoiseModel
from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, simulate_capture

CAMERAS = ["canon_eos_5d_mark_ii", "nikon_d5100", "sony_ilce-7rm2", "nikon_d7000", "arri_d21"]


@pytest.mark.parametrize("camera", CAMERAS)
def test_spectral_synthetic_capture_loo_delta_e(shared, camera):
    """Measured sensitivities x ColorChecker reflectances (BabelColor) x D65: leave-one-out mean
    ΔE2000 ≤ 1.5 for the 3x3 fit; root-polynomial degree 2 does at least as well."""
    wl, sens = load_rawtoaces_camera(shared("spectral", "rawtoaces", "camera", f"{camera}_380_780_5.json"))
    rwl, refl = load_reflectances_csv(shared("spectral", "colorchecker", "babelcolor_average.csv"))
    rgb, xyz, white = spectral_capture(wl, sens, rwl, refl)
    lin = calibrate_ccm(rgb, xyz, white, "cheung2004")
    root = calibrate_ccm(rgb, xyz, white, "finlayson2015")
    assert lin.delta_e_loo.mean() <= 1.5, lin.delta_e_loo.mean()
    assert root.delta_e_loo.mean() <= lin.delta_e_loo.mean() + 0.05
    assert lin.delta_e.mean() <= lin.delta_e_loo.mean()  # in-sample is optimistic


def test_root_polynomial_is_exposure_invariant_and_3x3_exact_on_linear_data(rng):
    m_true = np.array([[0.6, 0.3, 0.1], [0.25, 0.7, 0.05], [0.02, 0.1, 0.9]])
    rgb = rng.random((24, 3))
    xyz = rgb @ m_true.T
    np.testing.assert_allclose(fit_ccm(rgb, xyz), m_true, atol=1e-9)
    rp = fit_ccm(rgb, xyz, "finlayson2015")
    np.testing.assert_allclose(apply_ccm(rgb * 4, rp, "finlayson2015"), 4 * apply_ccm(rgb, rp, "finlayson2015"),
                               rtol=1e-9)
    with pytest.raises(UnknownMethodError, match="cheung2004"):
        fit_ccm(rgb, xyz, "vandermonde")
    with pytest.raises(CalibrationError):
        fit_ccm(rgb[:3], xyz[:3])
    with pytest.raises(CalibrationError, match="NaN"):
        fit_ccm(np.full((24, 3), np.nan), xyz)


CANON_GRID = [(715, 630), (1252, 630), (702, 928), (1262, 928)]  # corner patch centres, located by hand


def test_canon_colorchecker_ccm(shared):
    """The real ColorChecker capture: patches from the hand-located grid; a 3x3 fit brings the
    patches within a few ΔE2000 (this capture has mixed light and flare), root-polynomial closer."""
    raw = read_raw(shared("raw", "canon550d_colorchecker.dng"))
    rgb = camera_rgb_of_raw(raw, grid_patches(CANON_GRID))
    xyz, white = colorchecker_xyz()
    lin = calibrate_ccm(rgb, xyz, white, "cheung2004")
    root = calibrate_ccm(rgb, xyz, white, "finlayson2015")
    assert lin.delta_e.mean() < 4.0 and root.delta_e.mean() < lin.delta_e.mean()
    assert np.argmax(rgb[:, 0] / rgb[:, 1]) in (14, 6, 11)  # red, orange or orange-yellow has the most red
    assert np.all(np.diff(rgb[18:, 1]) < 0)  # the neutral row darkens left to right


def test_dark_frames_black_level_and_hot_pixels(rng):
    darks = rng.normal(512, 3, (8, 64, 64))
    darks[:, 0::2, 1::2] += 4  # a per-position black pattern
    darks[:, 10, 20] += 300
    darks[:, 33, 7] += 100
    cal = calibrate_dark(darks)
    np.testing.assert_allclose(cal.black_level, [512, 516, 512, 512], atol=0.3)
    assert sorted(map(tuple, cal.hot_pixels.tolist())) == [(10, 20), (33, 7)]
    assert cal.read_std == pytest.approx([3.0] * 4, rel=0.05)
    with pytest.raises(CalibrationError, match="NaN"):
        calibrate_dark(np.full((2, 8, 8), np.nan))


def test_flat_fields_recover_lens_shading_and_dead_pixels():
    cam = Sensor(noise=NoiseModel(shot=[2e-4] * 3, read=[1e-5] * 3), vignetting=(-0.4, 0.0))
    flats = []
    for i in range(4):
        c = simulate_capture(Scene(torch.full((3, 120, 180), 0.6)), cam, CaptureSettings(seed=i))
        flats.append((c.counts.astype(float) - cam.black_level) / (cam.white_level - cam.black_level))
    flats = np.stack(flats)
    flats[:, 50, 60] = 0.01
    cal = calibrate_flat(flats)
    assert cal.gain_map.shape == (4, 13, 17) and cal.gain_map.min() >= 1.0 - 1e-6
    assert cal.gain_map[:, 0, 0].mean() > 1.3  # corners were 40% darker (1 - 0.4 r²)
    corrected = lens_shading(torch.from_numpy(flats.mean(0)).float()[None], torch.from_numpy(cal.gain_map))[0]
    site = corrected[1::2, 0::2].numpy()
    assert np.std(site / np.median(site)) < 0.02  # flat after correction (noise only)
    assert [50, 60] in cal.dead_pixels.tolist()
    with pytest.raises(CalibrationError, match="dark"):
        calibrate_flat(np.zeros((2, 16, 16)))
