"""Burst align-and-merge and bracket merge (rawfield.isp.merge) against known motion, noise and truth."""

from __future__ import annotations

import math

import pytest
import torch

from rawfield.errors import InvalidInputError
from rawfield.isp.cfa import mosaic
from rawfield.isp.merge import SPATIAL, WARPS, align_tiles, merge_bracket, merge_burst, to_planes
from rawfield.isp.merge.warp import demosaic_planes, displacement_field, resample_planes
from rawfield.isp.noise import NoiseModel
from rawfield.sim.sources import moved, with_moving_square

H, W = 256, 384
SHOT, READ = 8e-4, 2e-5  # about ISO 800 of the default sensor


def texture(seed: int = 0) -> torch.Tensor:
    """A textured linear scene ``(3, H, W)``: band-limited random detail in [0.05, 0.65]."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(1, 3, H // 6, W // 6, generator=g)
    up = torch.nn.functional.interpolate(x, size=(H, W), mode="bicubic", align_corners=False)[0]
    return up.clamp(0, 1) * 0.6 + 0.05


def natural(seed: int = 0) -> torch.Tensor:
    """A scene with natural colour statistics ``(3, H, W)``: band-limited grey detail times a slowly
    varying colour (channels correlate, as a demosaic assumes; :func:`texture`'s independent
    channels are its worst case: there plane shifts beat the demosaic warp by up to 5 dB)."""
    g = torch.Generator().manual_seed(seed)
    up = lambda x: torch.nn.functional.interpolate(x, size=(H, W), mode="bicubic", align_corners=False)[0]  # noqa: E731
    lum, chroma = up(torch.rand(1, 1, H // 6, W // 6, generator=g)), up(torch.rand(1, 3, H // 48, W // 48, generator=g))
    return lum.clamp(0, 1) * (0.5 + 0.5 * chroma.clamp(0, 1)) * 0.6 + 0.05


def shift(img: torch.Tensor, dy: float, dx: float) -> torch.Tensor:
    """Exact (Fourier) translation of a periodic image: its content moved by (dy, dx) pixels."""
    f = torch.fft.fft2(img.double())
    ky, kx = torch.fft.fftfreq(img.shape[-2])[:, None], torch.fft.fftfreq(img.shape[-1])[None, :]
    return torch.fft.ifft2(f * torch.exp(-2j * math.pi * (ky * dy + kx * dx))).real.float()


def capture(img: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    return NoiseModel(shot=[SHOT] * 3, read=[READ] * 3).sample(mosaic(img, "RGGB"), "RGGB", generator=g)[0]


def psnr(a: torch.Tensor, b: torch.Tensor, crop: int = 16) -> float:
    return 10 * math.log10(1 / float(((a - b)[crop:-crop, crop:-crop] ** 2).mean()))


NOISE = dict(shot=torch.full((4,), SHOT), read=torch.full((4,), READ))


@pytest.mark.parametrize("dy, dx", [(4.0, -6.0), (-10.0, 2.0), (1.3, -2.7), (-0.6, 5.4)])
def test_alignment_recovers_integer_and_subpixel_shifts_at_iso_800(dy, dx):
    """HDR+'s quadratic fit within 0.1 px; the Lucas–Kanade refinement within 0.05 px and clearly
    finer than the quadratic fit on the same frames (measured 0.71–0.80× its median error); per tile,
    before the field's regularisation."""
    scene, g = texture(), torch.Generator().manual_seed(1)
    ref, alt = capture(scene, g), capture(shift(scene, dy, dx), g)
    grey = to_planes(torch.stack([ref, alt])).mean(1)
    med = {}
    for subpixel, tol in ((True, 0.1), ("lk", 0.05)):
        d = align_tiles(grey[0], grey[1], tile=16, subpixel=subpixel, regular=False)[1:-1, 1:-1] * 2  # mosaic px
        err = (d - torch.tensor([dy, dx])).norm(dim=-1)
        med[subpixel] = float(err.median())
        assert med[subpixel] <= tol and float((err < 0.25).float().mean()) > 0.9, (subpixel, med)
    assert med["lk"] <= 0.85 * med[True], med


@pytest.mark.slow
@pytest.mark.parametrize("warp", WARPS)
def test_merging_a_static_burst_lowers_the_noise_by_sqrt_n(warp):
    scene, g, n = texture(2), torch.Generator().manual_seed(3), 8
    clean = mosaic(scene, "RGGB")[0]
    frames = torch.stack([capture(scene, g) for _ in range(n)])
    merged, stats = merge_burst(frames, **NOISE, reference=0, cfa="RGGB", warp=warp, spatial=0.0)  # temporal only
    single = float((frames[0] - clean)[16:-16, 16:-16].std())
    got = float((merged - clean)[16:-16, 16:-16].std())
    assert got == pytest.approx(single / math.sqrt(n), rel=0.10)
    # HDR+'s spatial step (the default) then takes off part of what is left, without adding error
    default = merge_burst(frames, **NOISE, reference=0, cfa="RGGB", warp=warp)[0]
    denoised = float((default - clean)[16:-16, 16:-16].std())
    assert denoised < 0.9 * got
    assert stats["reference"] == 0 and len(stats["frames"]) == n


def test_the_spatial_step_keeps_dark_levels_unbiased():
    """Shrinking a tile's mean toward 0 would darken the shadows (−3% at 0.2% of white, ISO 3200 noise)."""
    g, mu, shot, read = torch.Generator().manual_seed(0), 0.002, 2e-3, 4e-5
    frames = mu + math.sqrt(shot * mu + read) * torch.randn(8, H, W, generator=g)
    merged = merge_burst(frames, shot=torch.full((4,), shot), read=torch.full((4,), read), reference=0, cfa="RGGB")[0]
    assert abs(float(merged[16:-16, 16:-16].mean()) / mu - 1) < 0.01


@pytest.mark.parametrize("warp", WARPS)
def test_a_shaken_burst_merges_within_1_db_of_a_still_one_and_a_moving_region_does_not_ghost(warp):
    scene, g, n = natural(4), torch.Generator().manual_seed(5), 8
    rng = torch.Generator().manual_seed(6)
    shifts = [(0.0, 0.0)] + [tuple((torch.randn(2, generator=rng) * 3).tolist()) for _ in range(n - 1)]
    clean = mosaic(scene, "RGGB")[0]
    still = torch.stack([capture(scene, g) for _ in range(n)])
    shaken = torch.stack([capture(shift(scene, *s), g) for s in shifts])
    kw = dict(NOISE, reference=0, cfa="RGGB", warp=warp)
    # the temporal merge of the shaken burst within 0.5 dB of the still one's (measured 0.22 / 0.31 dB); with the
    # spatial step within 1.25 dB (measured 1.07 / 0.68: it gains less where the resampled alternates averaged
    # less; 2.5 dB and more over the temporal merge either way)
    for spatial, tol in ((0.0, 0.5), (SPATIAL, 1.25)):
        p_still = psnr(merge_burst(still, **kw, spatial=spatial)[0], clean)
        p_shaken = psnr(merge_burst(shaken, **kw, spatial=spatial)[0], clean)
        assert p_shaken >= p_still - tol, (spatial, p_still, p_shaken)
    # a square moving 12 px a frame: where it is in the reference, the merge must not be worse than that frame
    movers = torch.stack([capture(with_moving_square(scene, i, 12.0), g) for i in range(n)])
    truth = mosaic(with_moving_square(scene, 0, 12.0), "RGGB")[0]
    merged = merge_burst(movers, **kw)[0]
    s = H // 6
    x0, y0 = W // 4, H // 2 - s // 2
    region = (slice(y0, y0 + s), slice(x0, x0 + s))
    temporal = merge_burst(movers, **{**kw, "spatial": 0.0})[0]
    err_merge = float(((merged - truth)[region] ** 2).mean())
    err_temporal = float(((temporal - truth)[region] ** 2).mean())
    err_single = float(((movers[0] - truth)[region] ** 2).mean())
    assert err_temporal <= 1.05 * err_single  # measured 1.02×: the reference wins (a ghost would be several ×)
    # there the merge averaged nothing, so the spatial step denoises at the full single-frame noise (ν ≈ 1)
    assert err_merge <= 0.8 * err_temporal


def test_resampling_through_the_demosaic_is_exact_on_still_and_whole_plane_moves():
    """A zero field gives the frame's planes back (to float rounding of the sampling grid); a
    whole-plane move (2 mosaic px) gives the shifted planes; sub-pixel parts under the dead zone are
    dropped."""
    frame = capture(texture(12), torch.Generator().manual_seed(12))
    planes = to_planes(frame)
    h, w = planes.shape[-2:]
    assert torch.allclose(resample_planes(frame, torch.zeros(2, h, w), "GRBG"), planes, atol=1e-5)
    assert torch.allclose(resample_planes(frame, torch.full((2, h, w), 0.05), "RGGB"), planes, atol=1e-5)
    moved_planes = resample_planes(frame, torch.stack([torch.full((h, w), 3.0), torch.full((h, w), -2.0)]), "RGGB")
    assert torch.allclose(moved_planes[:, 8:-8, 8:-8], planes[:, 11 : h - 5, 6 : w - 10], atol=1e-5)


@pytest.mark.parametrize("cfa", ["RGGB", "GRBG", "BGGR", "GBRG"])
def test_the_plane_convolution_demosaic_equals_malvar2004(cfa):
    from rawfield.isp.demosaic import malvar2004

    m = torch.rand(66, 94, generator=torch.Generator().manual_seed(15))
    assert torch.allclose(demosaic_planes(m, cfa), malvar2004(m[None, None], cfa)[0], atol=1e-6)  # borders too


@pytest.mark.parametrize("cfa", ["RGGB", "GBRG"])
def test_the_numba_resampling_equals_torchs_grid_sample(cfa):
    """The CPU kernel (rawfield.isp.kernels.resample) against the torch path other devices take
    (grid_sample, bicubic, border padding): a rough field reaching past every border, the dead zone
    on still pixels. They differ by torch's float32 round trip through [-1, 1] coordinates (~1e-4 px)."""
    g = torch.Generator().manual_seed(21)
    frames = torch.stack([capture(texture(21 + i), g) for i in range(2)])
    h, w = H // 2, W // 2
    disp = torch.randn(2, h // 16, w // 16, 2, generator=g) * 3
    disp[0, :2] = 0.04  # under the dead zone: those sites come back exactly
    field = displacement_field(disp, h, w, 16)
    fast = resample_planes(frames, field, cfa, jit=True)
    ref = resample_planes(frames, field, cfa, jit=False)
    assert fast.shape == ref.shape == (2, 4, h, w)
    assert float((fast - ref).abs().max()) < 2e-4 and float((fast - ref).abs().mean()) < 1e-5
    assert torch.equal(fast[0, :, :8], to_planes(frames[0])[:, :8])


@pytest.mark.slow
@pytest.mark.parametrize("warp", WARPS)
def test_the_merge_is_differentiable_in_the_frames_and_takes_integer_frames(warp):
    """Gradients reach the frames through the torch path (the numba kernel is for inputs without
    gradients), the spatial step included; integer frames merge as their float values."""
    g = torch.Generator().manual_seed(24)
    scene = natural(24)
    frames = torch.stack([capture(shift(scene, 1.3 * i, -0.8 * i), g) for i in range(3)])
    x = frames.clone().requires_grad_()
    merged = merge_burst(x, **NOISE, reference=0, cfa="RGGB", warp=warp)[0]
    merged.sum().backward()
    assert x.grad is not None and bool(torch.isfinite(x.grad).all()) and float(x.grad.abs().sum()) > 0
    counts = (frames * 4000).round().to(torch.int32)
    a = merge_burst(counts, **NOISE, reference=0, cfa="RGGB", warp=warp)[0]
    b = merge_burst(counts.float(), **NOISE, reference=0, cfa="RGGB", warp=warp)[0]
    assert torch.equal(a, b)


def test_aligning_alternates_together_equals_one_by_one():
    g = torch.Generator().manual_seed(22)
    scene = texture(22)
    frames = torch.stack([capture(shift(scene, 1.7 * i, -2.2 * i), g) for i in range(4)])
    grey = to_planes(frames).mean(1)
    for subpixel in (True, "lk"):
        together = align_tiles(grey[0], grey[1:], subpixel=subpixel)
        alone = torch.stack([align_tiles(grey[0], grey[z], subpixel=subpixel) for z in range(1, 4)])
        assert together.shape == (3, H // 2 // 16, W // 2 // 16, 2)
        assert torch.equal(together, alone)


def test_the_pyramid_blur_equals_kornias_gaussian():
    """The strided separable blur of the alignment pyramid against kornia.filters.gaussian_blur2d."""
    import kornia

    from rawfield.isp.merge.align import _gauss_down

    x = torch.rand(3, 1, 70, 90, generator=torch.Generator().manual_seed(23))
    for f in (2, 4):
        s, k = 0.5 * f, 2 * f + 1
        ref = kornia.filters.gaussian_blur2d(x, (k, k), (s, s), border_type="reflect")[..., ::f, ::f]
        assert torch.allclose(_gauss_down(x, f), ref, atol=1e-6)


def test_displacement_field_is_bilinear_between_tile_centres():
    disp = torch.tensor([[[0.0, 0.0], [0.0, 4.0]]])  # one row of two 16 px tiles: dx 0 then 4
    f = displacement_field(disp, 16, 32, 16)
    assert f.shape == (2, 16, 32)
    assert float(f[1, 0, 7]) == pytest.approx(0.0, abs=1e-6) and float(f[1, 0, 24]) == pytest.approx(4.0, abs=1e-6)
    assert float(f[1, 5, 15]) == pytest.approx(4.0 * 7.5 / 16, abs=1e-5)  # between the centres 7.5 and 23.5
    assert torch.all(f[0] == 0)


def test_the_demosaic_warp_beats_plane_shifts_on_aliased_detail():
    """Fine grey detail (random at half the mosaic rate; the channels correlate, as in real scenes)
    aliases in each CFA plane: moving a frame by sub-pixel amounts through the demosaic predicts the
    reference far better than shifting planes."""
    g = torch.Generator().manual_seed(13)
    x = torch.rand(1, 1, H // 2, W // 2, generator=g) * torch.tensor([0.8, 1.0, 0.6])[None, :, None, None]
    scene = torch.nn.functional.interpolate(x, size=(H, W), mode="bicubic", align_corners=False)[0].clamp(0, 1)
    scene = scene * 0.5 + 0.1
    rng = torch.Generator().manual_seed(14)
    shifts = [(0.0, 0.0)] + [tuple((torch.randn(2, generator=rng) * 2).tolist()) for _ in range(7)]
    frames = torch.stack([capture(shift(scene, *s), g) for s in shifts])
    clean = mosaic(scene, "RGGB")[0]
    p = {wp: psnr(merge_burst(frames, **NOISE, reference=0, cfa="RGGB", warp=wp)[0], clean) for wp in WARPS}
    assert p["demosaic"] >= p["planes"] + 2.0, p  # measured +3.4 dB
    with pytest.raises(InvalidInputError, match="CFA"):
        merge_burst(frames, **NOISE, warp="demosaic")
    with pytest.raises(InvalidInputError, match="warp"):
        merge_burst(frames, **NOISE, cfa="RGGB", warp="sinc")


def test_bracket_merge_is_unbiased_across_the_exposure_range():
    """Three exposures (1, 1/4, 1/16 of the reference light) of a textured ramp that the reference
    clips: the merge follows the truth within 1% everywhere, above white too (means of 4-column
    groups: one column's mean still carries ~0.3% of noise, so its worst of 368 is ~1% by chance).
    Before the bracket's affine alignment this was 2.4% where the reference starts to clip: tiles of
    the 1/16 frame found flat, clipped matches 10–70 px away."""
    ramp = torch.linspace(0.02, 3.0, W)[None, None, :] * (0.75 + 0.5 * texture(11).mean(0, keepdim=True))
    ramp = ramp.expand(3, H, W).contiguous()
    g = torch.Generator().manual_seed(7)
    gains = torch.tensor([1.0, 0.25, 0.0625])
    frames = torch.stack([capture((ramp * k).clamp(max=1.0), g) for k in gains]).clamp(max=1.0)  # sensor clips at white
    merged, stats = merge_bracket(frames, gains, **NOISE, reference=0)
    col = merged[8:-8].mean(0)[8:-8]
    truth = mosaic(ramp, "RGGB")[0][8:-8].mean(0)[8:-8]
    n = col.numel() // 4 * 4
    rel = ((col[:n].reshape(-1, 4).mean(1) - truth[:n].reshape(-1, 4).mean(1)) / truth[:n].reshape(-1, 4).mean(1)).abs()
    assert float(rel.max()) <= 0.01, float(rel.max())  # measured 0.44%
    assert float(rel.median()) <= 0.002
    assert stats["frames"][0]["used_fraction"] < 0.5  # the reference's clipped half was dropped
    assert max(f.get("max_shift_px", 0.0) for f in stats["frames"]) < 1.0  # nothing moved: no far matches


def test_bracket_alignment_is_the_robust_affine_fit_of_the_tiles():
    from rawfield.isp.merge.align import robust_affine

    yy, xx = torch.meshgrid(torch.arange(8.0), torch.arange(12.0), indexing="ij")
    true = torch.stack([0.5 + 0.02 * xx, -1.0 - 0.02 * yy], -1)  # a shift and a small roll
    noisy = true + 0.05 * torch.randn(8, 12, 2, generator=torch.Generator().manual_seed(0))
    noisy[2, 3] = torch.tensor([15.0, -9.0])  # tiles won by noise or clipping
    noisy[5, 8] = torch.tensor([-30.0, 4.0])
    noisy[6, 1] = torch.tensor([3.0, 3.0])
    assert float((robust_affine(noisy) - true).abs().max()) < 0.06


def test_bracket_merge_falls_back_to_the_reference_where_frames_disagree():
    scene, g = texture(8) * 0.5, torch.Generator().manual_seed(9)
    gains = torch.tensor([1.0, 0.5])
    ghost = with_moving_square(scene, 0, 0.0) * 0.5  # an object only in the second frame
    frames = torch.stack([capture(scene, g), capture(ghost, g)])
    merged, _ = merge_bracket(frames, gains, **NOISE, reference=0)
    s = H // 6
    region = (slice(H // 2 - s // 2, H // 2 - s // 2 + s), slice(W // 4, W // 4 + s))
    clean = mosaic(scene, "RGGB")[0]
    assert float((merged - clean)[region].abs().mean()) <= float((frames[0] - clean)[region].abs().mean()) * 1.05


def test_moved_translates_like_the_exact_shift():
    scene = texture(10)
    a, b = moved(scene, 2.0, -3.0)[:, 20:-20, 20:-20], shift(scene, 2.0, -3.0)[:, 20:-20, 20:-20]
    assert float((a - b).abs().mean()) < 0.01  # bilinear against exact


def test_merges_create_every_tensor_on_the_frames_device():
    """``meta`` as the default device: any tensor the alignment, either warp or the merges make without
    the frames' device lands there and fails (the mistake that stops a run on a CUDA machine)."""
    import os

    dev = os.environ.get("RAWFIELD_TEST_DEVICE", "cpu")  # benchmarks/gpu_check.sh sets cuda
    g = torch.Generator().manual_seed(16)
    scene = natural(16)
    frames = torch.stack([capture(shift(scene, 1.5 * i, -0.7 * i), g) for i in range(3)]).to(dev)
    noise = {k: v.to(dev) for k, v in NOISE.items()}
    gains = torch.tensor([1.0, 0.5, 0.25], device=dev)
    with torch.device("meta"):
        out = {w: merge_burst(frames, **noise, reference=0, cfa="GRBG", warp=w)[0] for w in WARPS}
        bracket = merge_bracket(frames, gains, **noise, reference=0)[0]
        from rawfield.isp.merge.superres import merge_super_resolution

        sr = merge_super_resolution(frames, **noise, cfa="GRBG", scale=2, reference=0)[0]  # torch scatter off the CPU
    assert sr.shape == (3, 2 * frames.shape[-2], 2 * frames.shape[-1])
    for m in (*out.values(), bracket, sr):
        assert m.device.type == torch.device(dev).type and bool(torch.isfinite(m).all())


def test_super_resolution_accumulation_numba_equals_torch_and_is_differentiable():
    from rawfield.isp.merge import superres

    g = torch.Generator().manual_seed(0)
    frames = torch.rand(3, 64, 96, generator=g)
    yy, xx = torch.meshgrid(torch.arange(64.0), torch.arange(96.0), indexing="ij")
    pos = torch.stack([torch.stack([yy, xx]) + torch.randn(2, 64, 96, generator=g) for _ in range(3)])
    w = torch.rand(3, 64, 96, generator=g)
    kern = superres._kernels(torch.rand(32, 48, generator=g), torch.full((32, 48), 1e-4))
    for scale in (1, 2):
        fast = superres.accumulate(frames, pos, w, "GRBG", kern, scale, jit=True)
        ref = superres.accumulate(frames, pos, w, "GRBG", kern, scale, jit=False)
        assert fast.shape == (3, 64 * scale, 96 * scale)
        torch.testing.assert_close(fast, ref, atol=2e-5, rtol=1e-4)
    x = frames.clone().requires_grad_(True)
    superres.accumulate(x, pos, w, "GRBG", kern, 2).sum().backward()  # the torch path when gradients are wanted
    assert x.grad is not None and bool(torch.isfinite(x.grad).all()) and float(x.grad.abs().sum()) > 0


def test_super_resolution_of_a_still_burst_keeps_a_flat_field_and_rejects_bad_scales():
    from rawfield.isp.merge.superres import merge_super_resolution

    g = torch.Generator().manual_seed(1)
    flat = torch.full((3, 96, 128), 0.3)
    burst = torch.stack([capture(flat, g) for _ in range(4)])
    rgb, st = merge_super_resolution(burst, cfa="RGGB", scale=2, reference=0, **NOISE)
    assert rgb.shape == (3, 192, 256) and st["reference"] == 0
    inner = rgb[:, 16:-16, 16:-16]
    truth = mosaic(flat, "RGGB")[0, 0, 0]  # the camera value of the flat grey (one per colour: the same here)
    assert float((inner.mean((1, 2)) - truth).abs().max()) < 3e-3  # unbiased
    assert float(inner.std((1, 2)).max()) < 0.6 * float(burst[0].std())  # and the frames' noise averaged down
    with pytest.raises(InvalidInputError, match="scale"):
        merge_super_resolution(burst, cfa="RGGB", scale=0, **NOISE)
