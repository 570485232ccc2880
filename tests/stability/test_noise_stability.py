"""Hard cases for noise models, the simulator and calibration: zero and saturated signal, tiny
variances, extreme values, too few or mismatched frames — finite results or a clear error."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rawfield.calibration.noise import calibrate_files, fit_burst
from rawfield.capture import write_dng
from rawfield.errors import CalibrationError, InvalidInputError
from rawfield.isp.noise import NoiseModel, anscombe, inverse_anscombe
from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, simulate_capture

MODEL = NoiseModel(shot=[1e-3] * 3, read=[1e-6] * 3, row=1e-7, prnu=0.01, dsnu=1e-4, bits=12)


@pytest.mark.parametrize("x", [torch.zeros(3, 8, 8), torch.ones(3, 8, 8) * 1e4, -torch.ones(3, 8, 8),
                               torch.full((3, 8, 8), 1e-8), torch.rand(3, 2, 2)])
def test_noise_model_finite_everywhere(x):
    v = MODEL.variance(x)
    assert bool(torch.isfinite(v).all()) and float(v.min()) > 0
    y = MODEL.sample(x, generator=torch.Generator().manual_seed(0))
    assert bool(torch.isfinite(y).all())
    xg = x.clone().double().requires_grad_()
    (-MODEL.log_likelihood(torch.zeros_like(xg), xg)).sum().backward()
    assert bool(torch.isfinite(xg.grad).all())


def test_zero_noise_model_is_finite_and_nan_input_raises():
    zero = NoiseModel()
    assert bool(torch.isfinite(zero.log_likelihood(torch.zeros(3, 4, 4), torch.zeros(3, 4, 4))).all())
    bad = torch.zeros(3, 4, 4)
    bad[0, 0, 0] = float("nan")
    with pytest.raises(InvalidInputError, match="NaN"):
        MODEL.sample(bad)


def test_anscombe_extremes():
    z = torch.tensor([-1.0, 0.0, 1e-9, 1e6], dtype=torch.float64)
    d = anscombe(z, 0.01, 0.02)
    assert bool(torch.isfinite(d).all()) and float(d.min()) >= 0
    assert bool(torch.isfinite(inverse_anscombe(d, 0.01, 0.02)).all())


def test_simulator_on_black_and_blinding_scenes():
    for level in (0.0, 1e3):
        cap = simulate_capture(Scene(torch.full((3, 16, 16), level)), Sensor(), CaptureSettings(iso=6400))
        assert cap.counts.dtype == np.uint16 and cap.counts.max() <= 16383
    with pytest.raises(InvalidInputError, match="NaN"):
        simulate_capture(Scene(torch.full((3, 4, 4), float("inf"))))


def test_calibration_never_returns_nan(tmp_path):
    zeros = np.zeros((5, 64, 64))
    with pytest.raises(CalibrationError):
        fit_burst(zeros, "RGGB", min_pixels=100)  # zero signal: no levels to fit
    with pytest.raises(CalibrationError):
        fit_burst(np.ones((5, 64, 64)), "RGGB", min_pixels=100)  # all saturated
    a = write_dng(tmp_path / "a.dng", np.full((32, 32), 1000, np.uint16), iso=100)
    b = write_dng(tmp_path / "b.dng", np.full((32, 48), 1000, np.uint16), iso=100)
    with pytest.raises(CalibrationError, match="differ"):
        calibrate_files([a, b])
    with pytest.raises(CalibrationError, match="no frames"):
        calibrate_files([])
