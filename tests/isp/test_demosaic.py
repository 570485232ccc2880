"""Demosaicing: colour-demosaicing's own outputs as oracles, Kodak24 CPSNR, and the stage checklist."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rawfield.errors import InvalidInputError, UnknownMethodError
from rawfield.imageio import read_image
from rawfield.isp import BAYER_PATTERNS, DEMOSAIC_METHODS, Demosaic, demosaic, mosaic

# the hand-written methods: exact on flat colour, measured samples kept, float64 gradients;
# gharbi2016 (a float32 network re-estimating every sample) is tested in test_demosaic_learned.py
EXACT = [m for m in DEMOSAIC_METHODS if m != "gharbi2016"]
ORACLES = {"bilinear": ("Bilinear", {}, 2), "malvar2004": ("Malvar2004", {}, 2),
           "menon2007": ("Menon2007", {}, 6)}


@pytest.mark.parametrize("method", list(ORACLES))
def test_matches_colour_demosaicing_lighthouse(shared, method):
    """Identical to colour-demosaicing inside the image (|diff| < 1e-5). The border band
    differs on purpose: colour-demosaicing pads with scipy 'reflect' (edge repeated), which breaks
    the CFA phase; we mirror without repeating the edge, which keeps it."""
    name, kw, border = ORACLES[method]
    d = shared("demosaic", "lighthouse")
    cfa = read_image(d / "Lighthouse_CFA_RGGB.exr", float32=True)[0][..., 0]
    ref = read_image(d / f"Lighthouse_{name}_RGGB.exr", float32=True)[0]
    out = demosaic(torch.from_numpy(np.ascontiguousarray(cfa)).double()[None], "RGGB", method, **kw)
    out = out.permute(1, 2, 0).numpy()
    b = border
    assert np.abs(out - ref)[b:-b, b:-b].max() < 1e-5


def test_menon_without_refining_matches_oracle(shared):
    d = shared("demosaic", "lighthouse")
    cfa = read_image(d / "Lighthouse_CFA_RGGB.exr", float32=True)[0][..., 0]
    ref = read_image(d / "Lighthouse_Menon2007_NR_RGGB.exr", float32=True)[0]
    out = demosaic(torch.from_numpy(np.ascontiguousarray(cfa)).double()[None], "RGGB", "menon2007", refining=False)
    assert np.abs(out.permute(1, 2, 0).numpy() - ref)[4:-4, 4:-4].max() < 1e-5


def kodak_cpsnr(shared, method: str) -> float:
    """Mean CPSNR over Kodak24: RGGB re-mosaic of the 8-bit sRGB truth, demosaic in that domain,
    clip to [0, 1], 10 px border crop."""
    scores = []
    for i in range(1, 25):
        truth = read_image(shared("demosaic", "kodak24", f"kodim{i:02d}.png"))[0][..., :3].astype(np.float32) / 255
        t = torch.from_numpy(truth).permute(2, 0, 1)
        with torch.no_grad():
            if method == "ari2017":
                from rawfield.isp import kernels

                out = torch.from_numpy(kernels.ari_planes(mosaic(t, "RGGB")[0].double().numpy(), "RGGB")).float()
            else:
                out = demosaic(mosaic(t, "RGGB"), "RGGB", method)
            out = out.clamp(0, 1)
        err = (out - t)[:, 10:-10, 10:-10]
        scores.append(float(10 * torch.log10(1.0 / err.pow(2).mean())))
    return float(np.mean(scores))


SLOW = pytest.mark.slow


@pytest.mark.parametrize("method,floor", [("bilinear", 30.0), ("malvar2004", 35.5),
                                          pytest.param("menon2007", 39.0, marks=SLOW),
                                          pytest.param("mlri2016", 39.2, marks=SLOW),
                                          pytest.param("ari2017", 39.5, marks=SLOW),
                                          pytest.param("gharbi2016", 41.5, marks=SLOW)])
def test_kodak24_cpsnr(shared, method, floor):
    """The issue's targets for ari2017 (measured 40.02 dB) and gharbi2016 (42.22 dB) included; mlri2016
    measured 39.38 dB (the IPOL reference's WMLRI: 39.43). ari2017 runs through its numba kernel (equal to
    the torch ``ari2017`` to 1e-5: ``tests/isp/test_kernels.py``), 8× faster."""
    if method == "gharbi2016":
        pytest.importorskip("demosaicnet", reason="the learned extra (demosaicnet) is not installed")
    score = kodak_cpsnr(shared, method)
    assert score >= floor, f"{method}: {score:.2f} dB < {floor}"


@pytest.mark.parametrize("method", EXACT)
@pytest.mark.parametrize("cfa", BAYER_PATTERNS)
def test_flat_colour_is_reproduced_for_every_cfa(method, cfa):
    colour = torch.tensor([0.7, 0.4, 0.2])
    img = colour[:, None, None].expand(3, 17, 23)
    out = demosaic(mosaic(img, cfa), cfa, method)
    torch.testing.assert_close(out, img.expand_as(out), atol=1e-6, rtol=0)


@pytest.mark.parametrize("method", EXACT)
def test_measured_green_samples_kept_and_no_wraparound(method):
    """Borders mirror: a bright first column must not leak into the last one (no wrap-around)."""
    img = torch.zeros(3, 16, 16)
    img[:, :, 0] = 1.0
    out = demosaic(mosaic(img, "RGGB"), "RGGB", method)
    assert float(out[:, :, -3:].abs().max()) < 1e-6
    m = mosaic(img, "GRBG")
    g_sites = torch.zeros(16, 16, dtype=torch.bool)
    g_sites[0::2, 0::2] = True
    g_sites[1::2, 1::2] = True
    assert torch.equal(demosaic(m, "GRBG", method)[1][g_sites], m[0][g_sites])


@pytest.mark.parametrize("method", list(DEMOSAIC_METHODS))
def test_batch_shapes_and_module_twin(method, rng):
    x = torch.from_numpy(rng.random((2, 3, 1, 12, 10))).float()
    out = demosaic(x, "BGGR", method)
    assert out.shape == (2, 3, 3, 12, 10) and out.dtype == torch.float32
    torch.testing.assert_close(out[1, 2], demosaic(x[1, 2], "BGGR", method))
    torch.testing.assert_close(Demosaic("BGGR", method)(x), out)


@pytest.mark.parametrize("method", EXACT)
def test_gradcheck(method, rng):
    """Analytical gradients against finite differences (float64); the iterative residual methods through
    gradcheck's fast mode (a random projection of the Jacobian: their full Jacobian takes minutes)."""
    x = torch.from_numpy(rng.random((1, 8, 8))).double().requires_grad_()
    fast = method in ("ari2017", "mlri2016")
    assert torch.autograd.gradcheck(lambda t: demosaic(t, "RGGB", method), (x,), eps=1e-6, atol=1e-5,
                                    fast_mode=fast)


def test_bad_input():
    with pytest.raises(UnknownMethodError, match="bilinear"):
        demosaic(torch.zeros(1, 4, 4), "RGGB", "ahd")
    with pytest.raises(InvalidInputError, match="Bayer"):
        demosaic(torch.zeros(1, 4, 4), "RGBW")
    with pytest.raises(InvalidInputError, match="channel"):
        demosaic(torch.zeros(3, 4, 4), "RGGB")
    with pytest.raises(InvalidInputError, match="float"):
        demosaic(torch.zeros(1, 4, 4, dtype=torch.int32), "RGGB")
