"""Per-stage checklist: reference values, oracles (colour-science), round trips, batch, module twins."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
import torch

from rawfield import _lazy
from rawfield.errors import InvalidInputError, UnknownMethodError
from rawfield.isp import (
    TONEMAPS,
    ColourMatrix,
    Encode,
    Exposure,
    LensShading,
    Levels,
    Tonemap,
    WhiteBalance,
    apply_matrix,
    apply_white_balance,
    decode,
    detect_defects,
    encode,
    exposure,
    grey_world,
    lens_shading,
    levels,
    mosaic,
    quantise,
    repair_defects,
    saturation_mask,
    tonemap,
    white_patch,
    xyz_d50_to_working_matrix,
)
from rawfield.isp.camera_colour import D50_XY, D65_XY, ColourCalibration, cct_to_xy, xy_to_cct

colour = _lazy.colour()


# -- levels -------------------------------------------------------------------------------------
def test_levels_reference_and_per_frame():
    x = torch.tensor([[[[600.0, 15520.0], [8060.0, 500.0]]]])
    out = levels(x, 600, 15520)
    torch.testing.assert_close(out, torch.tensor([[[[0.0, 1.0], [0.5, -100 / 14920]]]]))
    batch = torch.stack([x[0], x[0]])
    out2 = levels(batch, torch.tensor([600.0, 0.0]), torch.tensor([15520.0, 15520.0]))
    torch.testing.assert_close(out2[1], x[0] / 15520)
    assert saturation_mask(x, 15520).sum() == 1
    torch.testing.assert_close(Levels(600, 15520)(x), out)


# -- defects -----------------------------------------------------------------------------------
def test_defects_found_and_repaired_on_rose(shared):
    d = shared("raw", "rose14bit")
    clean = np.fromfile(d / "DSC_1339_768x512_rggb.raw", "<u2").reshape(512, 768).astype(np.float32)
    bad = np.fromfile(d / "DSC_1339_768x512_rggb_bpc_test.raw", "<u2").reshape(512, 768).astype(np.float32)
    truth = bad != clean
    hot = truth & (bad > 60000)
    dead = truth & (bad <= 600) & ((clean - 600) / 14920 > 0.05)  # dead where the scene is not black
    x = levels(torch.from_numpy(bad)[None], 600, 15520)
    found = detect_defects(x)[0].numpy()
    assert hot.sum() == 200 and dead.sum() > 50
    assert (found & hot).sum() == hot.sum()
    assert (found & dead).sum() >= 0.9 * dead.sum()
    assert (found & ~truth).mean() < 1e-3
    fixed = repair_defects(x)[0].numpy() * (15520 - 600) + 600
    assert np.abs(fixed - clean)[truth].mean() < 0.1 * np.abs(bad - clean)[truth].mean()


def test_repair_leaves_clean_smooth_mosaic_alone():
    img = torch.linspace(0.1, 0.9, 40)[None, None, :].expand(3, 30, 40)
    m = mosaic(img, "RGGB")
    assert not bool(detect_defects(m).any())
    torch.testing.assert_close(repair_defects(m), m)


# -- lens shading --------------------------------------------------------------------------------
def test_lens_shading_interpolates_gain_map():
    gain = torch.tensor([[[1.0, 3.0]], [[2.0, 2.0]], [[1.0, 1.0]], [[4.0, 4.0]]])  # 4 planes, 1x2 grid
    x = torch.ones(1, 4, 5)
    out = lens_shading(x, gain)
    assert float(out[0, 0, 0]) == 1.0 and float(out[0, 0, 4]) == 3.0  # R site: 1 → 3 across
    assert float(out[0, 0, 2]) == pytest.approx(2.0)
    assert float(out[0, 0, 1]) == 2.0 and float(out[0, 1, 1]) == 4.0
    rgb = torch.ones(3, 4, 5)
    torch.testing.assert_close(LensShading(gain[:3])(rgb)[1], torch.full((4, 5), 2.0))
    with pytest.raises(InvalidInputError):
        lens_shading(x, gain[:2])


# -- white balance -------------------------------------------------------------------------------
def test_white_balance_on_mosaic_and_rgb(rng):
    img = torch.from_numpy(rng.random((3, 6, 8))).float()
    g = torch.tensor([2.0, 1.0, 1.5])
    for cfa in ("RGGB", "GBRG"):
        torch.testing.assert_close(apply_white_balance(mosaic(img, cfa), g, cfa), mosaic(img * g[:, None, None], cfa))
    per_frame = apply_white_balance(torch.stack([img, img]), torch.tensor([[1.0, 1, 1], [2.0, 1, 1.5]]))
    torch.testing.assert_close(per_frame[1], img * g[:, None, None])
    torch.testing.assert_close(WhiteBalance(g)(img), per_frame[1])
    with pytest.raises(InvalidInputError):
        apply_white_balance(img, [1.0, 0.0, 1.0])


def test_grey_world_and_white_patch_recover_cast(rng):
    scene = torch.from_numpy(rng.random((3, 64, 64))).float()
    scene = scene / scene.mean(dim=(1, 2), keepdim=True) * 0.3
    cast = torch.tensor([0.5, 1.0, 0.8])
    m = mosaic(scene * cast[:, None, None], "GRBG")
    np.testing.assert_allclose(grey_world(m, "GRBG"), [2.0, 1.0, 1.25], rtol=0.03)
    flat = torch.full((3, 32, 32), 0.5) * cast[:, None, None]
    np.testing.assert_allclose(white_patch(flat), [2.0, 1.0, 1.25], rtol=1e-5)
    with pytest.raises(InvalidInputError, match="no signal"):
        grey_world(torch.zeros(3, 4, 4))


# -- camera colour (DNG) -----------------------------------------------------------------------
CM_A = np.array([[0.8, -0.2, -0.1], [-0.5, 1.3, 0.2], [-0.1, 0.3, 0.6]])
CM_D65 = np.array([[0.9, -0.3, -0.07], [-0.45, 1.24, 0.23], [-0.09, 0.19, 0.71]])


def test_dng_interpolation_weights_and_white():
    cal = ColourCalibration((CM_A, CM_D65), (2856.0, 6504.0))
    np.testing.assert_allclose(cal.xyz_to_camera(2856.0), CM_A)
    np.testing.assert_allclose(cal.xyz_to_camera(10000.0), CM_D65)  # clamped outside the pair
    t = 4000.0
    w = (1 / t - 1 / 6504.0) / (1 / 2856.0 - 1 / 6504.0)
    np.testing.assert_allclose(cal.xyz_to_camera(t), w * CM_A + (1 - w) * CM_D65)
    # the neutral of a D65 scene gives back D65, and white maps to D50 (Y = 1)
    n = cal.xy_to_neutral(D65_XY)
    np.testing.assert_allclose(cal.neutral_to_xy(n), D65_XY, atol=1e-5)
    np.testing.assert_allclose(cal.camera_to_xyz_d50(n) @ np.ones(3), [0.96422, 1.0, 0.82521], atol=1e-4)
    assert xy_to_cct(cct_to_xy(3200.0)) == pytest.approx(3200.0, rel=5e-3)


def test_forward_matrix_path():
    fm = np.array([[0.7, 0.1, 0.16422], [0.3, 0.8, -0.1], [0.0, -0.2, 1.02521]])  # rows sum to D50
    cal = ColourCalibration((CM_D65,), (6504.0,), forward_matrices=(fm,))
    n = cal.xy_to_neutral(D65_XY)
    np.testing.assert_allclose(cal.camera_to_xyz_d50(n), fm, atol=1e-9)


# -- colour spaces -------------------------------------------------------------------------------
@pytest.mark.parametrize("space,name", [("srgb", "sRGB"), ("rec2020", "ITU-R BT.2020"),
                                        ("display-p3", "Display P3"), ("acescg", "ACEScg")])
@pytest.mark.parametrize("cat,cname", [("bradford", "Bradford"), ("cat16", "CAT16")])
def test_working_space_matrix_matches_colour_science(space, name, cat, cname, rng):
    xyz = rng.random((10, 3))
    ref = colour.XYZ_to_RGB(xyz, name, D50_XY, chromatic_adaptation_transform=cname, apply_cctf_encoding=False)
    ours = xyz @ xyz_d50_to_working_matrix(space, cat).T
    np.testing.assert_allclose(ours, ref, atol=1e-4)


def test_apply_matrix_per_frame_and_module(rng):
    x = torch.from_numpy(rng.random((2, 3, 4, 5))).float()
    m = torch.from_numpy(rng.random((2, 3, 3))).float()
    out = apply_matrix(x, m)
    torch.testing.assert_close(out[1, :, 2, 3], m[1] @ x[1, :, 2, 3])
    torch.testing.assert_close(ColourMatrix(m[0])(x[0]), out[0])
    with pytest.raises(UnknownMethodError, match="srgb"):
        xyz_d50_to_working_matrix("prophoto")


# -- exposure, tonemap, encode -------------------------------------------------------------------
def test_exposure_doubles_per_stop():
    x = torch.rand(2, 3, 4, 4)
    torch.testing.assert_close(exposure(x, 1.0), 2 * x)
    torch.testing.assert_close(exposure(x, torch.tensor([0.0, -1.0]))[1], x[1] / 2)
    torch.testing.assert_close(Exposure(2.0)(x), 4 * x)


@pytest.mark.parametrize("name", list(TONEMAPS))
def test_tonemaps_monotone_bounded_neutral(name):
    ramp = torch.logspace(-4, 3, 200)[None, None, :].expand(3, 1, 200).contiguous()
    out = tonemap(ramp, name)
    assert float(out.min()) >= 0.0
    if name != "none":
        assert float(out.max()) <= 1.0 + 1e-6 or name == "reinhard2002"
    assert bool((out[1, 0, 1:] >= out[1, 0, :-1] - 1e-7).all()), "not monotone"
    torch.testing.assert_close(out[0], out[1], atol=2e-3, rtol=0)  # greys stay grey
    torch.testing.assert_close(Tonemap(name)(ramp), out)


def test_tonemap_reference_values():
    one = torch.ones(3, 1, 1)
    assert float(tonemap(one * 4.0, "reinhard2002", white=4.0)[0]) == pytest.approx(1.0)
    assert float(tonemap(one, "reinhard2002", white=1e9)[0]) == pytest.approx(0.5)
    x = 0.5
    aces = (x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14)
    assert float(tonemap(one * x, "aces_narkowicz2015")[0]) == pytest.approx(aces)
    assert float(tonemap(one * 11.2 / 2.0, "hable")[0]) == pytest.approx(1.0)
    with pytest.raises(UnknownMethodError, match="agx"):
        tonemap(one, "filmic")


@pytest.mark.parametrize("enc,cctf", [("srgb", "sRGB"), ("rec709", "ITU-R BT.709")])
def test_encodings_match_colour_science_and_invert(enc, cctf):
    x = torch.linspace(0, 1, 101, dtype=torch.float64)[None, None, :]
    ref = colour.cctf_encoding(x.numpy(), function=cctf) if enc == "srgb" else colour.models.oetf_BT709(x.numpy())
    np.testing.assert_allclose(encode(x, enc).numpy(), ref, atol=1e-9)
    torch.testing.assert_close(decode(encode(x, enc), enc), x)
    torch.testing.assert_close(Encode(enc)(x), encode(x, enc))


def test_quantise():
    x = torch.tensor([[[-0.5, 0.0, 0.5, 1.0, 2.0]]])
    assert quantise(x, 8).tolist() == [[[0, 0, 128, 255, 255]]]
    assert quantise(x, 16).dtype == np.uint16 and int(quantise(x, 16)[0, 0, 3]) == 65535
    with pytest.raises(InvalidInputError):
        quantise(x, 12)


_GAIN = torch.rand(4, 2, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(3)) + 0.5
GRAD_STAGES = {
    "levels": (lambda x: levels(x, 0.1, 0.9), 1),
    "shading": (lambda x: lens_shading(x, _GAIN), 1),
    "white_balance": (lambda x: apply_white_balance(x, [2.0, 1.0, 1.5], "GBRG"), 1),
    "defects": (repair_defects, 1),
    "matrix": (lambda x: apply_matrix(x, torch.eye(3, dtype=torch.float64) * 1.2 + 0.1), 3),
    "exposure": (lambda x: exposure(x, 0.7), 3),
    **{f"tonemap_{t}": (partial(tonemap, method=t), 3) for t in TONEMAPS},
    "encode_srgb": (partial(encode, encoding="srgb"), 3),
    "encode_rec709": (partial(encode, encoding="rec709"), 3),
}


@pytest.mark.parametrize("stage", list(GRAD_STAGES))
def test_gradcheck_float64(stage):
    fn, c = GRAD_STAGES[stage]
    x = (torch.rand(c, 6, 6, dtype=torch.float64) * 0.8 + 0.1).requires_grad_()
    assert torch.autograd.gradcheck(fn, (x,), eps=1e-6, atol=1e-5)


def test_grey_world_ignores_invalid_pixels():
    img = torch.full((3, 8, 8), 0.2)
    img[0, :4] = 1.0  # a saturated red region
    valid = torch.ones(3, 8, 8, dtype=torch.bool)
    valid[:, :4] = False
    np.testing.assert_allclose(grey_world(img, valid=valid), [1.0, 1.0, 1.0], rtol=1e-6)
    assert grey_world(img)[0] < 0.5  # without the mask the red region biases the estimate


def test_local_tonemap_keeps_texture_in_highlights_a_global_shoulder_flattens():
    """A sky pushed 3 stops over white: textured (±20% detail) on a gradient. The local operator (base/detail
    split, guided filter) keeps far more of the sky's texture in display values than the per-pixel shoulder
    with the same white, keeps each pixel's RGB ratios (the roll-off scales the channels alike) and never reaches
    white; without the shoulder's floor the dark part is untouched (below the knee), with it the sky keeps at
    least the floor's² share of its large-scale gradient (the knee moves down); its numpy twin (the fused
    develop's second pass) gives the same image."""
    from rawfield.isp.kernels.local import local_display
    from rawfield.isp.tonemap import guided_filter

    g = torch.Generator().manual_seed(0)
    h, w = 128, 192
    sky = 8.0 * (0.6 + 0.4 * torch.linspace(0, 1, w))[None, :].expand(h // 2, w)
    sky = sky * (1 + 0.2 * torch.nn.functional.interpolate(torch.randn(1, 1, h // 8, w // 4, generator=g),
                                                            size=(h // 2, w), mode="bicubic")[0, 0])
    ground = torch.full((h // 2, w), 0.05)
    lum = torch.cat([sky, ground]).clamp_min(1e-4)
    x = lum[None] * torch.tensor([1.0, 0.9, 0.8])[:, None, None]
    loc, glob = tonemap(x, "local"), tonemap(x, "shoulder", white=float(lum.max()))
    assert float(loc.max()) < 1.0 and bool(torch.isfinite(loc).all())

    def tex(y: torch.Tensor) -> float:  # the sky's texture in display (sRGB-encoded) values: minus a local mean
        from rawfield.isp.encode import encode

        v = encode(y, "srgb")[1:2, : h // 2]
        return float((v - torch.nn.functional.avg_pool2d(v[None], 9, 1, 4, count_include_pad=False)[0])[:, 8:-8, 8:-8]
                     .std())

    assert tex(loc) > 2.0 * tex(glob)
    no_floor = tonemap(x, "local", floor=0.0)
    torch.testing.assert_close(no_floor[:, -8:], x[:, -8:], atol=1e-4, rtol=1e-3)  # the ground, far from the sky
    assert float((loc[:, -8:] - x[:, -8:]).abs().max()) > 1e-3  # the floor lowers the knee under the ground

    def gradient(y: torch.Tensor) -> float:  # stops from the sky's dim end to its bright end (8-px columns)
        m = y.amax(0)[: h // 2]
        return float(torch.log2(m[:, -8:].mean() / m[:, :8].mean()))

    from rawfield.isp.kernels.local import LOCAL_FLOOR

    mean_slope = gradient(loc) / gradient(x)
    # the shoulder's slope at its top is LOCAL_FLOOR² (rational curve, mean slope LOCAL_FLOOR), less the roll-off
    assert mean_slope >= 0.8 * LOCAL_FLOOR**2 and mean_slope > 4.0 * gradient(no_floor) / gradient(x)
    ratio = loc[0] / loc[2].clamp_min(1e-6)
    assert float((ratio - 1.25).abs().max()) < 1e-3  # hue kept everywhere
    twin = local_display(x.permute(1, 2, 0).numpy().astype(np.float32))
    np.testing.assert_allclose(twin, loc.permute(1, 2, 0).numpy(), atol=2e-3)
    from rawfield.isp.tonemap import local  # the twin takes the same settings (look_tune.py chooses them)

    kw = dict(target=0.6, detail=1.5, knee_stops=2.0)
    other = local(x, **kw)
    assert float((other - loc).abs().max()) > 0.01
    np.testing.assert_allclose(local_display(x.permute(1, 2, 0).numpy().astype(np.float32), **kw),
                               other.permute(1, 2, 0).numpy(), atol=2e-3)
    step = torch.cat([torch.zeros(16, 16), torch.ones(16, 16)], 1)
    smooth = guided_filter(step, step, 4, 0.01)
    assert float((smooth - step).abs().max()) < 0.05  # the guided filter keeps an edge a box blur would spread

