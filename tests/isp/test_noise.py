"""Noise models: variance against samples, log-likelihood, constructors, Anscombe round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rawfield.errors import InvalidInputError
from rawfield.isp.noise import NoiseModel, anscombe, inverse_anscombe


def test_poisson_gaussian_variance_matches_samples():
    m = NoiseModel(shot=[1e-3, 2e-3, 3e-3], read=[1e-5, 2e-5, 3e-5])
    x = torch.full((3, 256, 256), 0.3)
    y = m.sample(x, generator=torch.Generator().manual_seed(0))
    emp = y.var(dim=(1, 2))
    np.testing.assert_allclose(emp.numpy(), m.variance(x)[:, 0, 0].numpy(), rtol=0.03)
    np.testing.assert_allclose(y.mean(dim=(1, 2)).numpy(), [0.3] * 3, atol=2e-4)
    approx = m.sample(x, generator=torch.Generator().manual_seed(1), exact_poisson=False)
    np.testing.assert_allclose(approx.var(dim=(1, 2)).numpy(), emp.numpy(), rtol=0.05)


def test_mosaic_uses_per_channel_parameters():
    m = NoiseModel(shot=[1e-3, 0.0, 4e-3], read=[0.0, 1e-6, 0.0])
    y = m.sample(torch.full((1, 128, 128), 0.5), "RGGB", generator=torch.Generator().manual_seed(2))[0]
    assert float(y[0::2, 0::2].var()) == pytest.approx(5e-4, rel=0.1)
    assert float(y[1::2, 1::2].var()) == pytest.approx(2e-3, rel=0.1)
    assert float(y[0::2, 1::2].var()) == pytest.approx(1e-6, rel=0.15)


def test_each_term_and_only_nonzero_terms():
    assert NoiseModel(clip=False).terms() == []
    full = NoiseModel(shot=1e-3, read=1e-5, row=1e-6, prnu=0.01, dsnu=1e-3, bits=12)
    assert full.terms() == ["prnu", "shot", "read", "dsnu", "row", "clip", "quantise"]
    x = torch.full((3, 64, 64), 0.5)
    rows = NoiseModel(row=1e-4, clip=False).sample(x, generator=torch.Generator().manual_seed(3))
    assert float(rows.std(dim=-1).max()) < 1e-6 and float(rows[0, :, 0].var()) == pytest.approx(1e-4, rel=0.3)
    fpn = NoiseModel(prnu=0.02, clip=False, pattern_seed=7)
    torch.testing.assert_close(fpn.sample(x), fpn.sample(x))  # fixed pattern: the same every frame
    q = NoiseModel(bits=4, clip=False).sample(torch.rand(3, 8, 8))
    torch.testing.assert_close(q * 15, torch.round(q * 15))
    assert float(NoiseModel().sample(torch.full((3, 4, 4), 2.0)).max()) == 1.0  # clipping


def test_log_likelihood_is_a_loss():
    m = NoiseModel(shot=[1e-3] * 3, read=[1e-5] * 3)
    y = torch.full((3, 4, 4), 0.4)
    x = torch.full((3, 4, 4), 0.2, requires_grad=True)
    nll = -m.log_likelihood(y, x).mean()
    nll.backward()
    assert bool(torch.isfinite(x.grad).all()) and float(x.grad.mean()) < 0  # pulls x up towards y
    v = 1e-3 * 0.4 + 1e-5
    expect = -0.5 * (0.0 + math.log(v) + math.log(2 * math.pi))
    assert float(m.log_likelihood(y, y.clone())[0, 0, 0]) == pytest.approx(expect, rel=1e-5)


def test_constructors():
    dng = NoiseModel.from_dng([(1e-3, 1e-5)])
    assert dng.shot == (1e-3,) * 3 and dng.read == (1e-5,) * 3
    prof = NoiseModel.from_profile({"noise": {"shot": [1, 2, 2, 3], "read": [4, 5, 5, 6], "row": 0.5}})
    assert prof.shot == (1, 2, 3) and prof.read == (4, 5, 6) and prof.row == 0.5
    levels = [NoiseModel.sample_brooks2019(np.random.default_rng(i)) for i in range(200)]
    shots = np.array([m.shot[0] for m in levels])
    reads = np.array([m.read[0] for m in levels])
    assert shots.min() >= 1e-4 and shots.max() <= 0.012
    resid = np.log(reads) - (2.18 * np.log(shots) + 1.20)
    assert abs(resid.mean()) < 0.06 and resid.std() == pytest.approx(0.26, rel=0.2)
    with pytest.raises(InvalidInputError):
        NoiseModel(shot=-1.0)


@pytest.mark.parametrize("x", [0.0005, 0.01, 0.3])
def test_anscombe_stabilises_and_inverts_without_bias(x):
    gain, sigma = 0.01, 0.02
    g = torch.Generator().manual_seed(5)
    lam = torch.full((400_000,), x, dtype=torch.float64)
    z = gain * torch.poisson(lam / gain, generator=g) + sigma * torch.randn(lam.shape, generator=g, dtype=torch.float64)
    d = anscombe(z, gain, sigma)
    assert float(d.var()) == pytest.approx(1.0, abs=0.2)
    est = float(inverse_anscombe(d.mean().reshape(1), gain, sigma)[0])
    assert est == pytest.approx(x, rel=0.05, abs=1e-4)  # unbiased: inverse of the expectation
    algebraic = ((float(d.mean()) * gain / 2) ** 2 - 0.375 * gain**2 - sigma**2) / gain
    if x < 0.02:
        assert abs(algebraic - x) > 3 * abs(est - x)  # the plain algebraic inverse is biased here
