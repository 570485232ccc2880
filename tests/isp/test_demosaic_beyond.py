"""Beyond the classics: residual interpolation (mlri2016, ari2017), the learned gharbi2016 (the
``learned`` extra) and BM3D raw denoising (the ``denoise`` extra)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from rawfield.errors import InvalidInputError, MissingExtraError
from rawfield.imageio import read_image
from rawfield.isp import BAYER_PATTERNS, Demosaic, demosaic, mosaic
from rawfield.isp.noise import NoiseModel
from rawfield.metrics import cpsnr


def _smooth(h: int, w: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(1, 1, h // 8, w // 8, generator=g, dtype=torch.float64)
    return torch.nn.functional.interpolate(x, size=(h, w), mode="bicubic", align_corners=False)[0, 0]


def _kodak_crops(shared, names=("kodim01", "kodim05", "kodim08", "kodim13"), size=160) -> list[torch.Tensor]:
    out = []
    for n in names:
        img = read_image(shared("demosaic", "kodak24", f"{n}.png"))[0][..., :3].astype(np.float32) / 255
        h, w = img.shape[:2]
        y, x = (h - size) // 2, (w - size) // 2
        out.append(torch.from_numpy(np.ascontiguousarray(img[y : y + size, x : x + size])).permute(2, 0, 1))
    return out


CHART_SIZE, GRID = 192, (48, 6)  # the analytic chart; the IPOL reference is sampled at [48:-48:6]


def chart() -> np.ndarray:
    """A smooth, colourful analytic chart ``(CHART_SIZE, CHART_SIZE, 3)`` float64 in [0.19, 0.82]
    (no clipping anywhere in the IPOL reference): colours partly independent of green."""
    y, x = np.mgrid[0:CHART_SIZE, 0:CHART_SIZE].astype(np.float64)
    tau = 2 * np.pi
    g = 128 + 40 * np.sin(tau * x / 17 + 0.3) * np.cos(tau * y / 29) + 20 * np.sin(tau * (x + y) / 11)
    r = 0.6 * g + 51 + 15 * np.sin(tau * x / 13 + 1.0) + 10 * np.cos(tau * y / 19)
    b = 0.5 * g + 64 + 12 * np.cos(tau * (x - y) / 15) + 8 * np.sin(tau * y / 9 + 2.0)
    return np.stack([r, g, b], -1) / 255.0


# -- mlri2016 ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("weighted,name", [(False, "MLRI"), (True, "WMLRI")])
def test_mlri_equals_the_ipol_reference(weighted, name):
    """The IPOL reference code (Jin et al. 2021; ``data/make_ipol_mlri.py`` regenerates its outputs)
    on the analytic chart, away from the borders (they replicate, we mirror): equal to rounding
    (measured 1.3e-12 / 4.9e-10 of 255)."""
    ref = json.loads((Path(__file__).parent / "data" / "ipol_mlri.json").read_text())
    img = torch.from_numpy(chart()).permute(2, 0, 1)
    with torch.no_grad():
        out = demosaic(mosaic(img, "RGGB"), "RGGB", "mlri2016", weighted=weighted).permute(1, 2, 0).numpy()
    a, s = GRID
    np.testing.assert_allclose(out[a:-a:s, a:-a:s], np.asarray(ref[name]), atol=1e-9, rtol=0)


def test_mlri_tiles_equal_an_untiled_run_and_peak_scales():
    img = torch.from_numpy(chart()).permute(2, 0, 1)
    m = mosaic(img, "GRBG")
    whole = demosaic(m, "GRBG", "mlri2016", tile=0)
    torch.testing.assert_close(demosaic(m, "GRBG", "mlri2016", tile=48, margin=48), whole, atol=1e-10, rtol=0)
    torch.testing.assert_close(demosaic(m * 1000, "GRBG", "mlri2016", peak=1000.0) / 1000, whole, atol=1e-9,
                               rtol=1e-6)
    assert not torch.equal(demosaic(m, "GRBG", "mlri2016", weighted=False), whole)
    with pytest.raises(ValueError, match="sigma"):
        demosaic(m, "GRBG", "mlri2016", sigma=0.0)


@pytest.mark.slow
def test_mlri_between_malvar_and_ari_on_fine_colour_detail(shared):
    """Kodak crops with fine detail (the fences): MLRI above the linear Malvar 2004 and below ARI, which
    iterates it (Monno et al. 2017). Menon 2007 scores above MLRI on these crops (35.03 against 34.64
    dB): Kodak's colours follow green closely, where colour differences do well."""
    scores = {k: [] for k in ("malvar2004", "mlri2016", "ari2017")}
    for t in _kodak_crops(shared):
        mos = mosaic(t, "RGGB")
        for k, v in scores.items():
            v.append(cpsnr(demosaic(mos, "RGGB", k), t))
    means = {k: float(np.mean(v)) for k, v in scores.items()}
    assert means["malvar2004"] + 1.0 < means["mlri2016"] < means["ari2017"], means


# -- ari2017 ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("cfa", BAYER_PATTERNS)
def test_ari_nearly_exact_when_colours_are_affine_in_green(cfa):
    """Residual interpolation's premise: where R and B are locally affine functions of G, the guided
    filter predicts them and the residual is ~0 — ARI nearly recovers the image (measured 63 dB),
    the colour-difference and linear methods stay near 50 dB."""
    g = 0.2 + 0.6 * _smooth(64, 72)
    img = torch.stack([0.5 * g + 0.1, g, 0.8 * g + 0.05])
    m = mosaic(img, cfa)
    ari = cpsnr(demosaic(m, cfa, "ari2017"), img)
    assert ari > 60.0
    for classic in ("bilinear", "malvar2004", "menon2007"):
        assert ari > cpsnr(demosaic(m, cfa, classic), img) + 10.0, classic


@pytest.mark.slow
def test_ari_beats_menon_on_fine_colour_detail(shared):
    """Kodak crops with fine detail (the fence of kodim01/05/08/13): ARI above Menon 2007 by ≥ 0.5 dB
    mean (measured here: see the bench's demosaic section for the whole Kodak24)."""
    a, m = [], []
    for t in _kodak_crops(shared):
        mos = mosaic(t, "RGGB")
        a.append(cpsnr(demosaic(mos, "RGGB", "ari2017"), t))
        m.append(cpsnr(demosaic(mos, "RGGB", "menon2007"), t))
    assert np.mean(a) > np.mean(m) + 0.5, (a, m)


def test_ari_fewer_iterations_is_a_valid_trade_and_bad_count_raises():
    g = 0.2 + 0.6 * _smooth(32, 32, seed=3)
    img = torch.stack([g.flip(0), g, g.flip(1)])
    m = mosaic(img, "RGGB")
    one, full = demosaic(m, "RGGB", "ari2017", iterations=1), demosaic(m, "RGGB", "ari2017")
    assert bool(torch.isfinite(one).all()) and not torch.equal(one, full)
    torch.testing.assert_close(Demosaic("RGGB", "ari2017", iterations=1)(m), one)
    with pytest.raises(ValueError, match="iterations"):
        demosaic(m, "RGGB", "ari2017", iterations=0)


@pytest.mark.slow
def test_ari_tiles_match_an_untiled_run(shared):
    """Tiles with 64 px of context against the whole image (kodim01 crop): the same but where a
    per-pixel near tie flips on rounding."""
    t = _kodak_crops(shared, ("kodim01",), size=256)[0]
    m = mosaic(t, "RGGB")
    with torch.no_grad():
        d = (demosaic(m, "RGGB", "ari2017", tile=0) - demosaic(m, "RGGB", "ari2017", tile=64, margin=64)).abs()
    assert float(d.mean()) < 1e-5 and float(torch.quantile(d.flatten(), 0.999)) < 1e-3


def test_ari_scale_follows_peak():
    """``peak`` states the nominal white: a mosaic ×1000 with peak=1000 gives the same image ×1000."""
    g = 0.2 + 0.6 * _smooth(32, 40, seed=5)
    img = torch.stack([g ** 2, g, g.sqrt()])
    m = mosaic(img, "GBRG")
    a = demosaic(m, "GBRG", "ari2017")
    b = demosaic(m * 1000, "GBRG", "ari2017", peak=1000.0) / 1000
    torch.testing.assert_close(a, b, atol=1e-9, rtol=1e-6)


# -- gharbi2016 (the learned extra) ----------------------------------------------------------------
def test_learned_without_the_extra_names_it(monkeypatch):
    from rawfield.isp import demosaic_learned

    monkeypatch.setitem(sys.modules, "demosaicnet", None)  # import now fails
    monkeypatch.setattr(demosaic_learned, "_MODELS", {})
    with pytest.raises(MissingExtraError, match="demosaicnet") as e:
        demosaic(torch.rand(1, 8, 8), "RGGB", "gharbi2016")
    assert "rawfield[learned]" in str(e.value)


@pytest.fixture
def learned():
    pytest.importorskip("demosaicnet", reason="the learned extra (demosaicnet) is not installed")


@pytest.mark.parametrize("cfa", BAYER_PATTERNS)
def test_learned_tiles_have_no_seams_for_any_cfa(learned, cfa):
    """Tiles overlap by the network's whole receptive border: a tiled run equals the untiled one."""
    g = 0.2 + 0.6 * _smooth(90, 70, seed=1)
    img = torch.stack([g.flip(0), g, g.flip(1)]).float()
    m = mosaic(img, cfa)
    with torch.no_grad():
        whole = demosaic(m, cfa, "gharbi2016", tile=1024)
        tiled = demosaic(m, cfa, "gharbi2016", tile=32)
    assert whole.shape == (3, 90, 70)
    assert float((whole - tiled).abs().max()) <= 1e-4
    assert cpsnr(whole, img) > 35.0  # a smooth image: the network demosaics it, in every Bayer order


def test_learned_beats_the_classics_on_kodak(learned, shared):
    s_net, s_menon = [], []
    for t in _kodak_crops(shared):
        mos = mosaic(t, "GRBG")
        with torch.no_grad():
            s_net.append(cpsnr(demosaic(mos, "GRBG", "gharbi2016"), t))
        s_menon.append(cpsnr(demosaic(mos, "GRBG", "menon2007"), t))
    assert np.mean(s_net) > np.mean(s_menon) + 1.0, (s_net, s_menon)


def test_learned_is_differentiable(learned):
    x = (0.3 + 0.4 * _smooth(40, 40, seed=2)).float()[None].requires_grad_()
    demosaic(x, "RGGB", "gharbi2016").square().sum().backward()
    assert x.grad is not None and bool(torch.isfinite(x.grad).all()) and float(x.grad.abs().sum()) > 0


# -- BM3D raw denoising (the denoise extra) --------------------------------------------------------
@pytest.fixture
def bm3d():
    pytest.importorskip("bm3d", reason="the denoise extra (bm3d) is not installed")


def test_bm3d_denoises_a_dark_poisson_gaussian_mosaic_without_bias(bm3d):
    from rawfield.isp.denoise import denoise_bm3d

    clean = (0.02 + 0.06 * _smooth(96, 96, seed=4)).float()[None]  # dark: 2–8 % of white
    noise = NoiseModel(shot=[4e-4, 2e-4, 5e-4], read=[4e-6] * 3)
    g = torch.Generator().manual_seed(0)
    var = noise.variance(clean, "RGGB")
    noisy = clean + torch.randn(clean.shape, generator=g) * var.sqrt()
    out = denoise_bm3d(noisy, "RGGB", noise)
    assert out.shape == noisy.shape and out.dtype == noisy.dtype

    def psnr(a: torch.Tensor) -> float:
        return 10 * math.log10(0.08**2 / float(((a - clean) ** 2).mean()))

    assert psnr(out) > psnr(noisy) + 6.0
    assert abs(float(out.mean() / clean.mean()) - 1) < 0.01  # the exact unbiased inverse: no dark bias


def test_bm3d_odd_sizes_tiny_mosaics_and_the_missing_extra(bm3d, monkeypatch):
    from rawfield.isp.denoise import denoise_bm3d

    nm = NoiseModel(shot=[1e-3] * 3, read=[1e-5] * 3)
    x = torch.rand(2, 1, 33, 35)
    assert denoise_bm3d(x, "GBRG", nm).shape == x.shape
    with pytest.raises(InvalidInputError, match="16"):
        denoise_bm3d(torch.rand(1, 8, 32), "RGGB", nm)
    monkeypatch.setitem(sys.modules, "bm3d", None)
    with pytest.raises(MissingExtraError, match="rawfield\\[denoise\\]"):
        denoise_bm3d(torch.rand(1, 32, 32), "RGGB", NoiseModel(shot=[1e-3] * 3, read=[1e-5] * 3))


# -- develop --denoise bm3d ------------------------------------------------------------------------
def test_develop_denoise_uses_the_noiseprofile_and_brings_the_frame_closer_to_clean(bm3d, tmp_path):
    from rawfield.calibration.noise import frame_noise
    from rawfield.capture import read_raw
    from rawfield.isp import develop
    from rawfield.isp.config import get_preset
    from rawfield.isp.kernels import can_fuse
    from rawfield.sim.charts import reference_chart, write_synthetic_dng

    scene = reference_chart(96, 128)
    noisy = read_raw(write_synthetic_dng(tmp_path / "n.dng", scene, shot_noise=2e-3, read_noise=2e-5))
    clean = read_raw(write_synthetic_dng(tmp_path / "c.dng", scene, shot_noise=0.0, read_noise=0.0))
    nm = frame_noise(noisy)
    assert nm.shot[1] == pytest.approx(2e-3, rel=1e-3)  # the DNG NoiseProfile, not an estimate
    cfg = get_preset("default").replace(bits=32, encoding="linear", tonemap="none")
    assert not can_fuse(cfg.replace(denoise="bm3d")) and can_fuse(cfg)
    ref = develop(clean, cfg)
    err_plain = float(np.mean((develop(noisy, cfg) - ref) ** 2))
    err_bm3d = float(np.mean((develop(noisy, cfg, denoise="bm3d") - ref) ** 2))
    assert err_bm3d < err_plain / 2  # measured 2.2× lower (+3.5 dB)
    with pytest.raises(InvalidInputError, match="denoise"):
        cfg.replace(denoise="nlm")


def test_cli_develop_denoise(bm3d, tmp_path):
    from typer.testing import CliRunner

    from rawfield.cli import app
    from rawfield.sim.charts import reference_chart, write_synthetic_dng

    dng = write_synthetic_dng(tmp_path / "n.dng", reference_chart(64, 96), shot_noise=1e-3)
    res = CliRunner().invoke(app, ["develop", str(dng), "-o", str(tmp_path / "out"), "--denoise", "bm3d"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "out" / "n.png").is_file()
