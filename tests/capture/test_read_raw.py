"""read_raw on real files (../shared/data/raw) and on DNGs the project writes."""

from __future__ import annotations

import numpy as np
import pytest
import rawpy
import torch

from rawfield.capture import read_bayer_array, read_raw, write_dng
from rawfield.errors import RawDecodeError, UnsupportedRawError

# file, CFA, black (all four), white, as-shot WB (G = 1) — from ../shared/data/README.md
REAL = [
    ("canon550d_colorchecker.dng", "RGGB", 2056, 15000, (2.477, 1.0, 2.477 / 1.462), (1156, 1734)),
    ("kodak_dc50.kdc", "GRBG", 0, 16383, (1.0, 1.0, 1.0), (512, 768)),
]


@pytest.mark.parametrize("name,cfa,black,white,wb,size", REAL)
def test_real_bayer_files(shared, name, cfa, black, white, wb, size):
    raw = read_raw(shared("raw", name))
    assert raw.cfa == cfa
    assert raw.data.shape == (1, *size) and raw.data.dtype == torch.float32
    assert raw.black_level_2x2() == [black] * 4
    assert raw.white_level_max() == white
    np.testing.assert_allclose(raw.metadata.as_shot_wb, wb, rtol=2e-3)
    # oracle: LibRaw's own multipliers, normalised to green
    with rawpy.imread(str(shared("raw", name))) as r:
        ref = np.asarray(r.camera_whitebalance[:3], dtype=float)
        np.testing.assert_allclose(raw.metadata.as_shot_wb, ref / ref[1], rtol=1e-4)
        np.testing.assert_array_equal(raw.data[0].numpy(), r.raw_image_visible.astype(np.float32))


def test_canon_dng_colour_tags(shared):
    md = read_raw(shared("raw", "canon550d_colorchecker.dng")).metadata
    assert md.make == "Canon" and md.model == "Canon EOS Kiss X4" and md.is_dng
    assert md.calibration is not None and md.calibration.source == "dng"
    np.testing.assert_allclose(md.calibration.colour_matrices[0][0], [0.6461, -0.1164, -0.0857], atol=1e-6)
    # EXIF says 0 (unknown) for exposure, ISO and aperture: reported as None, not as 0 or LibRaw's 1.0
    assert md.exposure_time is None and md.iso is None and md.f_number is None
    # white-balanced camera white maps to the D50 white (Y = 1)
    np.testing.assert_allclose(md.camera_to_xyz @ np.ones(3), [0.9642, 1.0, 0.8252], atol=1e-3)


def test_lg_linear_raw_with_forward_matrices(shared):
    raw = read_raw(shared("raw", "edge", "lg_g4_linear_lossy.dng"))
    assert raw.cfa is None and raw.is_linear and raw.data.shape == (3, 338, 600)
    md = raw.metadata
    np.testing.assert_allclose(md.as_shot_wb, [1.939, 1.0, 1.524], rtol=1e-3)
    assert (md.iso, md.exposure_time, md.f_number) == (50.0, 0.0005, 1.8)
    assert len(md.calibration.forward_matrices) == 2 and md.calibration.illuminant_cct == (6504.0, 2856.0)
    # the file's ForwardMatrices are rounded (rows sum to D50 within ~1%)
    np.testing.assert_allclose(md.camera_to_xyz @ np.ones(3), [0.9642, 1.0, 0.8252], atol=2e-2)


def test_apple_proraw_pruned_is_metadata_only(shared):
    raw = read_raw(shared("raw", "edge", "apple_proraw_pruned.dng"))
    assert raw.is_linear and raw.data.shape == (3, 3024, 4032) and float(raw.data.abs().max()) == 0.0
    md = raw.metadata
    np.testing.assert_allclose(md.as_shot_wb, [2.227, 1.0, 1.849], rtol=1e-3)
    assert md.orientation == 6 and md.make == "Apple" and md.baseline_exposure == pytest.approx(-0.302, abs=1e-3)


@pytest.mark.parametrize("name", ["nikon_coolscan_rgb.nef", "kodak_c330_yrgb.raw"])
def test_no_cfa_files_read_as_linear(shared, name):
    raw = read_raw(shared("raw", "edge", name))
    assert raw.cfa is None and raw.data.shape[0] == 3
    assert float(raw.data.max()) <= raw.white_level_max()


def test_gopro_gpr_is_unsupported(shared):
    with pytest.raises(UnsupportedRawError) as info:
        read_raw(shared("raw", "edge", "gopro_hero6.gpr"))
    assert "gopro_hero6.gpr" in str(info.value) and "DNG" in str(info.value)


def test_truncated_and_non_raw_files(shared, tmp_path):
    src = shared("raw", "canon550d_colorchecker.dng").read_bytes()
    cut = tmp_path / "cut.dng"
    cut.write_bytes(src[: len(src) // 2])
    with pytest.raises(RawDecodeError, match="cut.dng"):
        read_raw(cut)
    text = tmp_path / "notes.dng"
    text.write_text("not a raw file")
    with pytest.raises(RawDecodeError, match="notes.dng"):
        read_raw(text)
    with pytest.raises(RawDecodeError, match="file not found"):
        read_raw(tmp_path / "missing.dng")


def test_truncated_synthetic_dng(synthetic_dng, tmp_path):
    data = synthetic_dng().read_bytes()
    bad = tmp_path / "short.dng"
    bad.write_bytes(data[:400])
    with pytest.raises(RawDecodeError):
        read_raw(bad)


@pytest.mark.parametrize("cfa", ["RGGB", "BGGR", "GRBG", "GBRG"])
def test_dng_round_trip_all_bayer_orders(tmp_path, rng, cfa):
    m = rng.integers(200, 4000, (32, 48)).astype(np.uint16)
    pattern = np.array([[100, 110], [120, 130]])
    cm = np.array([[0.9, -0.3, -0.07], [-0.45, 1.24, 0.23], [-0.09, 0.19, 0.71]])
    p = write_dng(tmp_path / f"{cfa}.dng", m, cfa=cfa, black_level=pattern, white_level=4095,
                  as_shot_neutral=[0.5, 1.0, 0.8], color_matrix=cm, exposure_time=1 / 60, iso=400,
                  f_number=2.8, focal_length=35, noise_profile=[(1e-3, 2e-5)] * 3)
    raw = read_raw(p)
    assert raw.cfa == cfa
    np.testing.assert_array_equal(raw.data[0].numpy(), m)
    assert raw.black_level_2x2() == [100, 110, 120, 130]  # per CFA position, row-major
    np.testing.assert_array_equal(raw.black[0, :2, :2].numpy(), pattern)
    md = raw.metadata
    np.testing.assert_allclose(md.as_shot_wb, [2.0, 1.0, 1.25], rtol=1e-6)
    assert md.exposure_time == pytest.approx(1 / 60) and md.iso == 400 and md.f_number == pytest.approx(2.8)
    assert md.focal_length == pytest.approx(35)
    assert md.noise_profile == [(1e-3, 2e-5)] * 3
    np.testing.assert_allclose(md.calibration.colour_matrices[0], cm, atol=1e-4)
    assert bool(raw.saturated.any()) is False


def test_linear_dng_round_trip(tmp_path, rng):
    rgb = rng.integers(0, 60000, (48, 64, 3)).astype(np.uint16)
    raw = read_raw(write_dng(tmp_path / "lin.dng", rgb, cfa=None, as_shot_neutral=[0.5, 1, 0.7]))
    assert raw.is_linear
    np.testing.assert_array_equal(raw.data.permute(1, 2, 0).numpy(), rgb)


def test_saturation_mask(tmp_path):
    m = np.full((32, 32), 1000, np.uint16)
    m[2, 3] = 4095
    raw = read_raw(write_dng(tmp_path / "sat.dng", m, cfa="RGGB", black_level=64, white_level=4095))
    assert raw.saturated.sum() == 1 and bool(raw.saturated[0, 2, 3])
    x = raw.normalised()
    assert float(x[0, 2, 3]) == pytest.approx(1.0) and float(x[0, 0, 0]) == pytest.approx((1000 - 64) / (4095 - 64))


ROSE = {"black": 600, "white": 15520, "wb": [1.94921875, 1.0, 1.34375],
        "xyz_to_camera": [[0.9020, -0.2890, -0.0715], [-0.4535, 1.2436, 0.2348], [-0.0934, 0.1919, 0.7086]]}


def _rose(shared, order: str):
    a = np.fromfile(shared("raw", "rose14bit", f"DSC_1339_768x512_{order}.raw"), "<u2").reshape(512, 768)
    return read_bayer_array(a, cfa=order.upper(), **ROSE)


def test_rose14bit_four_orders_develop_alike(shared):
    """The same capture stored in four Bayer orders (each 2x2 tile permuted to match its label):
    developed with the right label, the images agree up to the one-pixel phase shift (compared
    after 4x4 box averaging); developed with a wrong label they do not (the control)."""
    import torch.nn.functional as F

    from rawfield.isp import develop

    def dev(order: str, label: str | None = None) -> torch.Tensor:
        raw = _rose(shared, order)
        if label is not None:
            raw.cfa = label
        img = develop(raw, demosaic="malvar2004", encoding="linear", bits=32)
        return F.avg_pool2d(torch.from_numpy(img).permute(2, 0, 1)[None], 4)[0, :, 2:-2, 2:-2]

    ref = dev("rggb")
    for order in ("bggr", "grbg", "gbrg"):
        rel = float((dev(order) - ref).abs().mean() / ref.mean())
        wrong = float((dev(order, "RGGB") - ref).abs().mean() / ref.mean())
        assert rel < 0.1 and wrong > 0.5, (order, rel, wrong)


def test_read_bayer_array_validates():
    from rawfield.errors import InvalidInputError

    with pytest.raises(InvalidInputError):
        read_bayer_array(np.zeros((4, 4, 3)), cfa="RGGB")
    with pytest.raises(InvalidInputError, match="Bayer"):
        read_bayer_array(np.zeros((4, 4)), cfa="XTRANS")
