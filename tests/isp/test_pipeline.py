"""The configured pipeline: presets, TOML, round trip through a synthetic DNG, real ColorChecker."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rawfield.capture import read_raw
from rawfield.errors import ConfigError, UnknownMethodError
from rawfield.isp import Pipeline, PipelineConfig, develop, get_preset

# patch centres of the synthetic chart (120 x 180): 4 rows x 6 columns, see reference_chart()
PATCH_ROWS, PATCH_COLS = 4, 6


def chart_patch_means(img: np.ndarray, h: int = 120, w: int = 180) -> np.ndarray:
    """Means of the 24 patch centres of the synthetic chart (4 rows x 6 columns, see reference_chart)."""
    top = int(h * 2 / 3)
    ph, pw = top // 4, w // 6
    out = []
    for i in range(24):
        r, c = divmod(i, 6)
        y = r * ph + ph // 8 + ph * 3 // 8
        x = c * pw + pw // 8 + pw * 3 // 8
        out.append(img[y - 3 : y + 3, x - 4 : x + 4].reshape(-1, img.shape[-1]).mean(0))
    return np.array(out)


@pytest.mark.parametrize("cfa", ["RGGB", "BGGR", "GRBG", "GBRG"])
def test_synthetic_dng_develops_back_to_the_scene(synthetic_dng, chart, cfa):
    """Unprocess → DNG (real file) → read_raw → develop(linear) reproduces the scene's patches."""
    raw = read_raw(synthetic_dng(cfa))
    out = develop(raw, get_preset("linear"), ev=0.5)  # the synthetic capture is 0.5 EV under
    truth = chart_patch_means(chart.permute(1, 2, 0).numpy())
    ours = chart_patch_means(out)
    in_gamut = (truth > 0).all(1)
    np.testing.assert_allclose(ours[in_gamut], truth[in_gamut], atol=2e-3)


def test_display_output_types_and_orientation(synthetic_dng):
    raw = read_raw(synthetic_dng())
    img8 = develop(raw)
    assert img8.dtype == np.uint8 and img8.shape == (120, 180, 3)
    assert develop(raw, bits=16).dtype == np.uint16
    raw.metadata.orientation = 6  # rotate 90° clockwise
    rot = develop(raw)
    assert rot.shape == (180, 120, 3)
    np.testing.assert_array_equal(rot, np.rot90(img8, -1))


def test_presets_toml_and_errors(tmp_path):
    assert get_preset("preview").demosaic == "bilinear" and get_preset("linear").bits == 32
    cfg_file = tmp_path / "isp.toml"
    cfg_file.write_text('[isp]\ndemosaic = "malvar2004"\nev = 1.5\nwb = "5500"\n')
    cfg = PipelineConfig.from_toml(cfg_file)
    assert (cfg.demosaic, cfg.ev, cfg.wb) == ("malvar2004", 1.5, "5500")
    cfg_file.write_text('demosiac = "bilinear"\n')
    with pytest.raises(ConfigError, match="demosiac"):
        PipelineConfig.from_toml(cfg_file)
    with pytest.raises(UnknownMethodError, match="preview"):
        get_preset("fancy")
    with pytest.raises(UnknownMethodError, match="grey-world"):
        PipelineConfig(wb="daylight")


def test_kelvin_white_balance_of_the_scene_light(synthetic_dng):
    """The synthetic scene is lit by D65: 6504 K on the Planckian locus (D65 lies 0.003 Duv off it)
    gives gains within 4% of as-shot."""
    raw = read_raw(synthetic_dng())
    g_shot = Pipeline().resolve(raw).wb_gains
    g_k = Pipeline(wb="6504").resolve(raw).wb_gains
    np.testing.assert_allclose(g_k, g_shot, rtol=0.04)
    g_warm = Pipeline(wb="3000").resolve(raw).wb_gains
    assert g_warm[2] > g_shot[2] * 1.3  # tungsten needs much more blue gain


def test_gradients_flow_through_render(synthetic_dng):
    raw = read_raw(synthetic_dng())
    pipe = Pipeline(get_preset("default"), tonemap="agx")
    gains = torch.tensor([2.0, 1.0, 1.5], requires_grad=True)
    matrix = torch.eye(3, requires_grad=True)
    ev = torch.tensor(0.3, requires_grad=True)
    x = raw.normalised().requires_grad_()
    out = pipe.render(x, raw.cfa, gains, matrix, ev)
    out.mean().backward()
    for t in (gains, matrix, ev, x):
        assert t.grad is not None and bool(torch.isfinite(t.grad).all()) and float(t.grad.abs().sum()) > 0


# ColorChecker Passport in ../shared/data/raw/canon550d_colorchecker.dng: the six neutral patches of
# the 24-patch side (bottom row), located by hand on the developed image (the chart is upright and
# the file has no orientation flag): centres at row 928, columns below; 20x20 px boxes.
GREY_COLUMNS = (702, 815, 920, 1025, 1135, 1262)


def grey_patches(img: np.ndarray) -> np.ndarray:
    return np.array([img[918:938, x - 10 : x + 10].reshape(-1, 3).mean(0) for x in GREY_COLUMNS])


def test_colorchecker_greys(shared):
    """As-shot: the file's AsShotNeutral (Magic Lantern) was set for another light than the scene's,
    so the greys carry a warm cast — the same one LibRaw renders (oracle: rawpy postprocess with
    the camera WB, linear, bilinear). White-balanced on the brightest grey patch (measured on the
    mosaic), the bright greys come out neutral; the darker ones drift green in this capture (flare /
    mixed light on the glossy chart), and LibRaw with the same gains drifts identically, so the
    drift is in the data, not added by our levels, white balance or colour matrix."""
    import rawpy

    path = shared("raw", "canon550d_colorchecker.dng")
    raw = read_raw(path)

    def libraw(**kw) -> np.ndarray:
        with rawpy.imread(str(path)) as r:
            return r.postprocess(no_auto_bright=True, gamma=(1, 1), output_bps=16,
                                 demosaic_algorithm=rawpy.DemosaicAlgorithm.LINEAR, **kw).astype(np.float64)

    def chroma(img: np.ndarray) -> np.ndarray:
        g = grey_patches(img)
        return g / g[:, 1:2]

    as_shot = chroma(develop(raw, get_preset("linear")))
    np.testing.assert_allclose(as_shot[:5], chroma(libraw(use_camera_wb=True))[:5], rtol=0.06)
    assert np.all(as_shot[:4, 0] > 1.8)  # the warm as-shot cast

    x = raw.normalised()[0]
    box = x[918:938, 692:712].numpy()  # brightest grey; 918 and 692 are even: RGGB phase
    r_, g_, b_ = box[0::2, 0::2].mean(), (box[0::2, 1::2].mean() + box[1::2, 0::2].mean()) / 2, box[1::2, 1::2].mean()
    gains = (g_ / r_, 1.0, g_ / b_)
    balanced = chroma(develop(raw, get_preset("linear"), wb="manual", wb_gains=gains))
    assert np.abs(balanced[:3] - 1).max() < 0.08
    np.testing.assert_allclose(balanced[:5], chroma(libraw(user_wb=[gains[0], 1.0, gains[2], 1.0]))[:5], rtol=0.05)
