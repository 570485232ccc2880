"""The shutter experiment's pieces that can be checked exactly: the scoring's alignment, and the dark
captures (rawfield.bench.shutter)."""

from __future__ import annotations

import math

import torch

from rawfield.bench.shutter import T_REF, DarkSensor, align_affine
from rawfield.metrics import psnr


def _scene(h: int = 64, w: int = 96) -> torch.Tensor:
    y, x = torch.meshgrid(torch.linspace(0, 1, h), torch.linspace(0, 1, w), indexing="ij")
    return torch.stack([0.2 + 0.6 * x, 0.3 + 0.4 * y, 0.5 + 0.3 * torch.sin(6 * x * y)])


def test_alignment_does_not_raise_the_psnr_of_pure_noise():
    """multinerf's direction (fit the truth to the estimate, then invert) cannot turn noise into a
    score; the opposite regression (the truth on the estimate) would: 11 dB → 18 dB here."""
    gt = _scene()
    noise = 0.5 + 0.3 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(0))
    before, after = psnr(noise, gt), psnr(align_affine(noise, gt), gt)
    assert after <= before
    e, g = noise.reshape(3, -1), gt.reshape(3, -1)  # the oracle shrinkage the old bench used
    cov = ((e - e.mean(1, keepdim=True)) * (g - g.mean(1, keepdim=True))).mean(1) / e.var(1, unbiased=False)
    shrunk = (g.mean(1, keepdim=True) + cov[:, None] * (e - e.mean(1, keepdim=True))).reshape(gt.shape)
    assert psnr(shrunk, gt) > before + 5


def test_alignment_removes_gain_and_offset_exactly():
    gt = _scene()
    est = torch.stack([1.7 * gt[0] + 0.05, 0.4 * gt[1] - 0.01, 2.5 * gt[2]])
    assert torch.allclose(align_affine(est, gt), gt, atol=1e-5)


def test_dark_captures_are_unbiased_and_keep_negative_values():
    """At 1/240 s the brightest value (0.9 of white at 1/7 s) is 34x darker: its mean is unbiased
    within 1% (exact Poisson, no clipping at white or 0), and a black field keeps its negative
    samples after black subtraction (the loss sees them)."""
    sensor = DarkSensor(electrons=100.0)
    g = torch.Generator().manual_seed(0)
    level = 0.9 * (1 / 240) / T_REF
    x = sensor.capture(torch.full((400, 500), level), g)
    assert abs(float(x.double().mean()) / level - 1) < 0.01
    black = sensor.capture(torch.zeros(400, 500), g)
    assert float(black.min()) < 0 and abs(float(black.double().mean())) < 1e-4
    sigma = 3.0 / 100.0  # read noise in normalised units
    assert math.isclose(float(black.double().std()), sigma, rel_tol=0.02)
    assert sensor.black >= 6 * sigma * (sensor.white - sensor.black)  # 0 counts are never reached
