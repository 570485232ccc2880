"""rawfield.metrics against independent oracles: kornia's PSNR, colour-science's sRGB encoding,
the CIEDE2000 test pairs of Sharma et al. 2005, hand-computed CPSNR."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rawfield import metrics


def test_psnr_matches_kornia_and_the_definition(rng):
    import kornia

    a = torch.from_numpy(rng.random((3, 20, 30))).float()
    b = (a + 0.05 * torch.from_numpy(rng.standard_normal((3, 20, 30))).float()).clamp(0, 1)
    assert metrics.psnr(a, b) == pytest.approx(float(kornia.metrics.psnr(a, b, 1.0)), abs=1e-4)
    assert metrics.psnr(a, a + 0.1) == pytest.approx(20.0, abs=1e-4)  # MSE 0.01
    assert metrics.psnr(a, a) == math.inf


def test_cpsnr_crops_clips_and_reads_either_layout(rng):
    truth = rng.random((40, 50, 3)).astype(np.float32)
    pred = truth.copy()
    pred[:5] = 0.0  # damage only inside the 10 px border: cropped away
    pred[20, 25] += 2.0  # clipped to 1 before the error
    err = np.clip(pred, 0, 1)[10:-10, 10:-10] - truth[10:-10, 10:-10]
    expect = 10 * np.log10(1 / np.mean(err.astype(np.float64) ** 2))
    assert metrics.cpsnr(pred, truth, channels_last=True) == pytest.approx(expect, rel=1e-6)
    chw = metrics.cpsnr(np.moveaxis(pred, -1, 0), np.moveaxis(truth, -1, 0))
    assert chw == pytest.approx(expect, rel=1e-6)


def test_srgb8_psnr_quantises_the_colour_science_encoding(rng):
    from rawfield._lazy import colour

    lin = torch.from_numpy(rng.random((3, 8, 8)) * 1.2).float()
    q = metrics.quantise_srgb8(lin)
    ref = np.round(np.clip(colour().cctf_encoding(np.clip(lin.numpy(), 0, 1), "sRGB"), 0, 1) * 255) / 255
    assert np.abs(q.numpy() - ref).max() <= 1 / 255 + 1e-6  # at most one code apart (float32 rounding)
    assert float((q * 255 - torch.round(q * 255)).abs().max()) < 1e-4  # 8-bit codes
    assert metrics.srgb8_psnr(lin, lin) == math.inf


def test_ssim_is_one_for_equal_images_and_falls_with_noise(rng):
    a = torch.from_numpy(rng.random((3, 32, 32))).float()
    assert metrics.ssim(a, a) == pytest.approx(1.0, abs=1e-6)
    noisy = [(a + s * torch.randn(3, 32, 32, generator=torch.Generator().manual_seed(0))).clamp(0, 1)
             for s in (0.05, 0.2)]
    s1, s2 = (metrics.ssim(n, a) for n in noisy)
    assert 1.0 > s1 > s2 > 0


@pytest.mark.parametrize("lab1, lab2, expect", [  # Sharma, Wu & Dalal 2005, Table 1: pairs 1, 7, 17
    ((50.0, 2.6772, -79.7751), (50.0, 0.0, -82.7485), 2.0425),
    ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),
    ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492),
])
def test_delta_e2000_on_sharma_2005_pairs(lab1, lab2, expect):
    from rawfield._lazy import colour

    c = colour()
    white = c.xy_to_XYZ(c.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])
    wxy = c.XYZ_to_xy(white)
    xyz1, xyz2 = c.Lab_to_XYZ(np.array(lab1), wxy), c.Lab_to_XYZ(np.array(lab2), wxy)
    assert float(metrics.delta_e2000(xyz1, xyz2, white)) == pytest.approx(expect, abs=1e-3)
