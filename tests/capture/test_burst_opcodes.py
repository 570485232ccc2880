"""DNG GainMap opcodes (parsed and applied) and bursts (order, exposure, checks, binning, laziness)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rawfield.capture.burst import Burst, BurstError, bin2x2
from rawfield.capture.dng import write_dng
from rawfield.capture.opcodes import GainMap, apply_gain_maps, opcode_list_bytes, parse_opcode_list, radial_gain_maps
from rawfield.capture.raw import read_raw

H, W, BLACK, WHITE = 48, 64, 512, 16383


def _site_gain(maps, h=H, w=W) -> np.ndarray:
    """Per-pixel gain of Bayer-site maps (oracle: scipy's grid interpolator at the DNG SDK's
    relative pixel coordinates, clamped at the map's edges)."""
    from scipy.interpolate import RegularGridInterpolator

    g = np.ones((h, w))
    for m in maps:
        pv, ph = m.gains.shape[:2]
        interp = RegularGridInterpolator((m.origin[0] + np.arange(pv) * m.spacing[0],
                                          m.origin[1] + np.arange(ph) * m.spacing[1]), m.gains[..., 0])
        rows, cols = np.arange(m.top, h, m.row_pitch), np.arange(m.left, w, m.col_pitch)
        rv = np.clip((rows + 0.5) / h, m.origin[0], m.origin[0] + (pv - 1) * m.spacing[0])
        cv = np.clip((cols + 0.5) / w, m.origin[1], m.origin[1] + (ph - 1) * m.spacing[1])
        rr, cc = np.meshgrid(rv, cv, indexing="ij")
        g[np.ix_(rows, cols)] = interp(np.stack([rr, cc], -1))
    return g


def test_gain_map_bytes_round_trip():
    maps = radial_gain_maps(0.5, points=7, colour=(1.2, 1.0, 1.0, 0.8))
    maps[0].origin = (0.1, 0.05)
    back, others = parse_opcode_list(opcode_list_bytes(maps))
    assert others == []
    assert len(back) == 4
    for a, b in zip(maps, back, strict=True):
        np.testing.assert_array_equal(a.gains, b.gains)
        assert (a.top, a.left, a.row_pitch, a.col_pitch, a.origin, a.spacing) == (
            b.top, b.left, b.row_pitch, b.col_pitch, b.origin, b.spacing)


def test_gain_at_matches_interpolation_oracle():
    rng = np.random.default_rng(0)
    m = GainMap(rng.uniform(0.8, 1.6, (5, 6)).astype(np.float32), top=1, left=0, row_pitch=2, col_pitch=2,
                spacing=(0.2, 0.18), origin=(0.05, 0.02))
    ours = np.ones((H, W))
    rows, cols = np.arange(1, H, 2), np.arange(0, W, 2)
    ours[np.ix_(rows, cols)] = m.gain_at(rows, cols, H, W)
    np.testing.assert_allclose(ours, _site_gain([m]), rtol=1e-6)


def test_read_raw_applies_gain_map_to_vignetted_flat(tmp_path):
    """A flat field shaded by the inverse of the DNG's GainMaps reads back flat; without the
    opcodes (what rawpy alone gives) it is visibly vignetted and colour-shaded."""
    maps = radial_gain_maps(0.6, colour=(1.15, 1.0, 1.0, 0.9))
    flat = 0.4 / _site_gain(maps)
    counts = np.round(BLACK + flat * (WHITE - BLACK)).astype(np.uint16)
    path = write_dng(tmp_path / "shaded.dng", counts, black_level=BLACK, white_level=WHITE, gain_maps=maps)
    raw = read_raw(path)
    x = raw.normalised()
    assert raw.metadata.extra["opcodes_applied"] == ["GainMap x4"]
    assert float((x - 0.4).abs().max()) < 2e-4  # quantisation of 14-bit counts
    plain = read_raw(path, apply_opcodes=False).normalised()
    assert float(plain.std()) > 30 * float(x.std())


def test_gain_map_clips_at_white_and_keeps_black():
    x = torch.tensor([[[0.0, 0.9], [0.5, -0.01]]])
    out = apply_gain_maps(x, [GainMap(np.full((2, 2), 2.0, np.float32))])
    torch.testing.assert_close(out, torch.tensor([[[0.0, 1.0], [1.0, -0.02]]]))


def test_linear_raw_gain_map_per_plane(tmp_path):
    """A LinearRaw (ProRAW-like) DNG: GainMap for plane 2 only changes the blue channel."""
    rgb = np.full((H, W, 3), 8000, np.uint16)
    m = GainMap(np.full((3, 3), 1.5, np.float32), plane=2, planes=1)
    path = write_dng(tmp_path / "linear.dng", rgb, cfa=None, white_level=65535, gain_maps=[m])
    x = read_raw(path).normalised()
    assert x.shape == (3, H, W)
    np.testing.assert_allclose(x[:2].numpy(), 8000 / 65535, rtol=1e-5)
    np.testing.assert_allclose(x[2].numpy(), 1.5 * 8000 / 65535, rtol=1e-5)


def test_malformed_opcode_list_is_a_clear_error():
    from rawfield.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="malformed DNG opcode list"):
        parse_opcode_list(opcode_list_bytes(radial_gain_maps(0.3))[:-10])


# ------------------------------------------------------------------------------------------ bursts


def _frame(path, value=0.3, shutter=1 / 100, iso=100, model="Synthetic", size=(H, W), seed=0):
    rng = np.random.default_rng(seed)
    x = np.clip(value + rng.normal(0, 0.01, size), 0, 1)
    return write_dng(path, np.round(BLACK + x * (WHITE - BLACK)).astype(np.uint16), black_level=BLACK,
                     white_level=WHITE, exposure_time=shutter, iso=iso, f_number=2.8, model=model)


def test_burst_order_exposure_and_lazy_frames(tmp_path):
    for name, shutter, iso in (("c", 1 / 50, 100), ("a", 1 / 100, 100), ("b", 1 / 100, 400)):
        _frame(tmp_path / f"{name}.dng", shutter=shutter, iso=iso)
    (tmp_path / "notes.txt").write_text("not a raw")
    burst = Burst.from_folder(tmp_path)
    assert burst.names == ["a", "b", "c"]  # no timestamps: file order
    # shutter × ISO relative to the longest: a = 1, b = 4, c = 2 → / 4
    np.testing.assert_allclose(burst.gains, [0.25, 1.0, 0.5])
    assert not hasattr(burst.frames[0], "data")  # headers only until indexed
    raw = burst[1]
    assert raw.data.shape == (1, H, W) and raw.cfa == "RGGB"


def test_burst_errors_name_the_odd_file(tmp_path):
    with pytest.raises(BurstError, match="no raw files"):
        Burst.from_folder(tmp_path)
    _frame(tmp_path / "a.dng")
    _frame(tmp_path / "b.dng", model="Other")
    with pytest.raises(BurstError, match=r"b\.dng.*camera.*Other"):
        Burst.from_folder(tmp_path)
    (tmp_path / "b.dng").unlink()
    _frame(tmp_path / "c.dng", size=(H, W + 4))
    with pytest.raises(BurstError, match=r"c\.dng: size 68x48 differs"):
        Burst.from_folder(tmp_path)


def test_bin2x2_keeps_bayer_phase_and_averages():
    # a mosaic whose four CFA sites hold 1, 2, 3, 4 plus a smooth ramp: binning keeps the sites
    y, x = torch.meshgrid(torch.arange(16.0), torch.arange(20.0), indexing="ij")
    site = torch.tensor([[1.0, 2.0], [3.0, 4.0]]).repeat(8, 10)
    b = bin2x2((site * 10 + 0 * x)[None], "RGGB")
    assert b.shape == (1, 8, 10)
    torch.testing.assert_close(b[0], torch.tensor([[10.0, 20.0], [30.0, 40.0]]).repeat(4, 5))
    ramp = bin2x2((y + x)[None], "RGGB")[0]
    # binned pixel (0, 0) = mean of rows {0, 2} × cols {0, 2} of the R site
    assert float(ramp[0, 0]) == pytest.approx(2.0)
    lin = bin2x2(torch.ones(3, 5, 7), None)
    assert lin.shape == (3, 2, 3)


def test_binned_burst_noise_drops_by_two(tmp_path):
    for i in range(2):
        _frame(tmp_path / f"f{i}.dng", seed=i, size=(64, 96))
    full, binned = Burst.from_folder(tmp_path), Burst.from_folder(tmp_path, binning=2)
    a, b = full[0].normalised(), binned[0].normalised()
    assert b.shape == (1, 32, 48)
    assert binned.frames[0].width == 48 and binned.frames[0].height == 32
    assert float(a.std()) / float(b.std()) == pytest.approx(2.0, rel=0.12)
    assert float(b.mean()) == pytest.approx(float(a.mean()), abs=1e-4)


def test_linear_raw_burst_trains_on_all_channels(tmp_path):
    """LinearRaw frames (Apple ProRAW-like) go through the burst → rays path without demosaicing:
    three channels per pixel, all measured (masks of ones)."""
    from rawfield.capture.poses import Poses
    from rawfield.radiance.dataset import burst_frames
    from rawfield.radiance.train import RayBatchSource

    for i in range(3):
        rgb = np.full((H, W, 3), (4000 + 1000 * i, 8000, 6000), np.uint16)
        write_dng(tmp_path / f"p{i}.dng", rgb, cfa=None, white_level=65535, exposure_time=1 / 60, iso=100)
    burst = Burst.from_folder(tmp_path)
    c2w = np.tile(np.eye(4)[:3], (3, 1, 1))
    poses = Poses(burst.names, c2w, np.array([[W, H]] * 3), np.array([[50.0, 50.0, W / 2, H / 2]] * 3),
                  np.zeros((3, 4)))
    cams, imgs = burst_frames(burst, poses)
    assert all(c.cfa is None for c in cams) and imgs[0].shape == (3, H, W)
    np.testing.assert_allclose(imgs[2][:, 0, 0].numpy(), np.array([6000, 8000, 6000]) / 65535, rtol=1e-5)
    rays = RayBatchSource.from_frames(cams, imgs)
    assert bool((rays.masks == 1).all()) and len(rays) == 3 * H * W
