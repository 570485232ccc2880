"""Training on an analytic spheres scene, exact resume, refocus and re-exposure."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from spheres import Spheres, orbit_cameras
from torch import nn

from rawfield.isp.noise import NoiseModel
from rawfield.metrics import psnr
from rawfield.radiance import RayBatchSource, Trainer, get_preset, reexpose, render_view
from rawfield.radiance.views import autofocus
from rawfield.sim.scenes import render_truth

SCENE = Spheres()


def noisy_frames(n: int, size: int, cfa: str | None = "RGGB", seed: int = 0):
    cams = orbit_cameras(n, size=size, cfa=cfa)
    noise = NoiseModel(shot=[1e-4] * 3, read=[1e-6] * 3)
    g = torch.Generator().manual_seed(seed)
    imgs = [noise.sample(render_truth(SCENE, c)[0], generator=g) for c in cams]
    return cams, imgs


CFG = dict(steps=400, batch_rays=512, coarse_samples=48, fine_samples=0, grid_resolution=48, lr=2e-2,
           lr_final=2e-3, background=0.05, occupancy=False)


@pytest.mark.slow
def test_training_lowers_the_loss_and_reaches_a_stated_psnr():
    """12 noisy RGGB frames of 32x32, RawNeRF loss, 400 steps (~30 s on 2 cores): the loss falls
    10x and a held-out view (full RGB) scores >= 21 dB against the exact render (measured 23.5)."""
    cams, imgs = noisy_frames(13, 32)
    trainer = Trainer(get_preset("fast").replace(**CFG), RayBatchSource.from_frames(cams[:12], imgs[:12]), SCENE.aabb)
    hist = trainer.train(progress=False)
    first, last = sum(h["loss"] for h in hist[:20]) / 20, sum(h["loss"] for h in hist[-20:]) / 20
    assert last < first / 10
    test = dataclasses.replace(cams[12], cfa=None)
    out = render_view(trainer.model, test)
    assert psnr(out["rgb"].clamp(0, 1), render_truth(SCENE, test)[0]) >= 21.0


def test_resume_reproduces_the_uninterrupted_run(tmp_path):
    cams, imgs = noisy_frames(4, 12)
    rays = RayBatchSource.from_frames(cams, imgs)
    cfg = get_preset("fast").replace(steps=12, batch_rays=64, coarse_samples=8, fine_samples=8, grid_resolution=16,
                                     occupancy_every=4, occupancy_warmup=0, target_samples=256, shrink_step=5,
                                     grid_start=8, upsample_steps=(3, 8))  # resumes across shrink and upsampling
    full = Trainer(cfg, rays, SCENE.aabb)
    full.train(progress=False)
    part = Trainer(cfg, rays, SCENE.aabb)
    part.train(6, progress=False, checkpoint=tmp_path / "ck.pt")
    resumed = Trainer(cfg, rays, SCENE.aabb)
    resumed.load(tmp_path / "ck.pt")
    assert resumed.step == 6
    resumed.train(progress=False)
    assert full.model.field.sigma_grid.resolution == 16  # upsampled from 8
    for (n, a), (_, b) in zip(full.model.state_dict().items(), resumed.model.state_dict().items(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=n)


class AnalyticModel(nn.Module):
    """The exact scene behind the ``render_rays`` interface (an oracle for the lens code)."""

    def __init__(self) -> None:
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(1))

    def render_rays(self, o, d, **kw):
        c, t = SCENE.trace(o, d)  # (R, 3) colours along the rays
        return {"rgb": c, "depth": torch.where(torch.isfinite(t), t, torch.full_like(t, 10.0)),
                "acc": torch.isfinite(t).float()}


def _edge_energy(img: torch.Tensor, region: tuple[slice, slice]) -> float:
    """Sum of squared horizontal differences: blur spreads an edge, which lowers this."""
    g = img[1]  # green, (H, W)
    gx = (g[:, 1:] - g[:, :-1])[region[0], region[1]]
    return float((gx**2).sum())


def test_refocus_keeps_the_focus_plane_sharp_and_blurs_the_rest():
    cam = orbit_cameras(1, size=64, cfa=None)[0]
    model = AnalyticModel()
    pinhole = render_view(model, cam)
    zero = render_view(model, cam, aperture_radius=0.0, focus_distance=2.5)
    assert torch.equal(zero["rgb"], pinhole["rgb"])  # aperture 0 is exactly the pinhole render
    f = autofocus(pinhole["depth"], cam, (32, 32))  # the big sphere at the centre
    assert f == pytest.approx(2.5, abs=0.1)
    near = render_view(model, cam, aperture_radius=0.3, focus_distance=f, lens_samples=32)
    far = render_view(model, cam, aperture_radius=0.3, focus_distance=6.0, lens_samples=32)  # ~5 px blur
    centre = (slice(20, 44), slice(20, 43))
    sharp_ref = _edge_energy(pinhole["rgb"], centre)
    assert _edge_energy(far["rgb"], centre) < 0.5 * sharp_ref  # focused behind the sphere: blurred
    assert _edge_energy(near["rgb"], centre) > 1.5 * _edge_energy(far["rgb"], centre)
    # on the sphere's face near the focus point, the refocused render matches the sharp one
    face = (slice(28, 36), slice(28, 36))
    err_near = float((near["rgb"] - pinhole["rgb"])[:, face[0], face[1]].abs().mean())
    err_far = float((far["rgb"] - pinhole["rgb"])[:, face[0], face[1]].abs().mean())
    assert err_near < err_far / 3


def test_reexposure_is_linear():
    x = torch.rand(3, 4, 4)
    torch.testing.assert_close(reexpose(x, 1.0), 2 * x)
    torch.testing.assert_close(reexpose(reexpose(x, 1.5), -1.5), x)


def test_fast_preset_sizes_samples_and_grid_to_the_frames():
    """``fast`` keeps its thumbnail settings up to 100 px and scales samples ∝ size, grid ∝ √size above
    (capped), once: the trainer sizes it from the rays, and a sized config is not sized again."""
    from rawfield.radiance.config import sized_for

    fast = get_preset("fast")
    assert fast.size_reference == 100
    small = sized_for(fast, 80)
    assert (small.coarse_samples, small.grid_resolution, small.size_reference) == (64, 96, 0)
    big = sized_for(fast, 400)
    assert (big.coarse_samples, big.grid_resolution, big.target_samples) == (256, 192, 4 * fast.target_samples)
    assert sized_for(big, 4000) == big  # sized once
    huge = sized_for(fast, 4000)
    assert (huge.coarse_samples, huge.grid_resolution) == (512, 300)
    assert sized_for(get_preset("unbounded"), 400) == get_preset("unbounded")
    cams, imgs = noisy_frames(2, 12)
    cams = [dataclasses.replace(c, width=200, height=150) for c in cams]  # rays only need the size here
    imgs = [torch.rand(1, 150, 200) for _ in cams]
    tr = Trainer(fast.replace(occupancy=False), RayBatchSource.from_frames(cams, imgs), SCENE.aabb)
    assert (tr.cfg.coarse_samples, tr.model.cfg.coarse_samples) == (128, 128)
    assert tr.model.field.sigma_grid.resolution == 136


def test_nll_reference_variance_is_the_median_noise_variance_in_rendered_units():
    """An explicit loop over the measured samples as the oracle: two frames at gains 1 and 1/4 with
    their own noise models, Bayer masks, negative (black-subtracted) values counted at 0."""
    from rawfield.radiance.losses import nll_reference_variance

    g = torch.Generator().manual_seed(3)
    y = torch.rand((40, 3), generator=g) - 0.1
    mask = (torch.rand((40, 3), generator=g) > 0.6).float()
    gain = torch.tensor([1.0] * 20 + [0.25] * 20)
    nid = torch.tensor([0] * 20 + [1] * 20)
    shot, read = torch.tensor([[1e-3, 2e-3, 3e-3], [4e-3, 1e-3, 2e-3]]), torch.tensor([[1e-5] * 3, [4e-5] * 3])
    ref = [float((shot[nid[i], c] * max(float(y[i, c]), 0.0) + read[nid[i], c]) / gain[i] ** 2)
           for i in range(40) for c in range(3) if mask[i, c] > 0]
    got = nll_reference_variance(y, mask, gain, shot, read, nid)
    assert got == pytest.approx(float(torch.tensor(ref).median()), rel=1e-6)


@pytest.mark.parametrize("read", [1e-6, 1e-2])
def test_scaled_nll_weighs_like_an_l2_at_any_noise_level(read):
    """``nll_scale``: with read noise only, the NLL × its reference variance has exactly the gradient of
    ½·L2 in the render, at σ² = 1e-6 (noise-free frames: the quantisation floor) as at 1e-2; unscaled it is
    1/σ² of it, which at 1e-6 drowned the depth cues on beer (NLL 14.91 dB at ∞ where LDR NeRF has 17.64)."""
    cams, imgs = noisy_frames(2, 8)
    rays = RayBatchSource.from_frames(cams, imgs)
    noise = NoiseModel(shot=[0.0] * 3, read=[read] * 3)
    cfg = get_preset("fast").replace(**{**CFG, "steps": 1}, loss="nll")
    idx = torch.arange(0, len(rays), 3)
    tgt, m = rays.targets[idx], rays.masks[idx]
    pred = (tgt + 0.05 * torch.randn(tgt.shape, generator=torch.Generator().manual_seed(0))).requires_grad_()
    l2 = 0.5 * (((pred - tgt) ** 2) * m).sum() / m.sum()
    want = torch.autograd.grad(l2, pred)[0]
    for scaled, factor in ((True, 1.0), (False, 1.0 / read)):
        tr = Trainer(cfg.replace(nll_scale=scaled), rays, SCENE.aabb, noise=noise)
        assert tr.data_scale == pytest.approx(read if scaled else 1.0, rel=1e-6)
        got = torch.autograd.grad(tr._loss(pred, tgt, m, idx), pred)[0]
        torch.testing.assert_close(got, want * factor, rtol=1e-4, atol=1e-9 * factor)


def test_the_prior_noise_caps_the_nll_scale_so_regularisers_grow_with_the_noise():
    """``nll_prior_noise``: the NLL's scale is the frames' median variance up to the cap, the cap above it
    (so on frames noisier than the cap the regularisers weigh more, in proportion to the noise)."""
    cams, imgs = noisy_frames(2, 8)
    rays = RayBatchSource.from_frames(cams, imgs)
    cfg = get_preset("fast").replace(**{**CFG, "steps": 1}, loss="nll")
    for read, cap, want in ((1e-2, 1e-3, 1e-3), (1e-4, 1e-3, 1e-4), (1e-2, 0.0, 1e-2)):
        noise = NoiseModel(shot=[0.0] * 3, read=[read] * 3)
        tr = Trainer(cfg.replace(nll_prior_noise=cap), rays, SCENE.aabb, noise=noise)
        assert tr.data_scale == pytest.approx(want, rel=1e-6)


@pytest.mark.slow
def test_an_upsample_step_keeps_the_rendered_image():
    """TensoRF's coarse-to-fine step (the factor grids re-gridded at a higher resolution, the Adam moments
    with them) keeps what the field renders: the held-out PSNR drops by at most 0.5 dB across the step."""
    cams = orbit_cameras(10, size=32, cfa=None)
    imgs = [render_truth(SCENE, c)[0] for c in cams]
    cfg = get_preset("fast").replace(**{**CFG, "steps": 150, "grid_start": 16, "grid_resolution": 32,
                                        "upsample_steps": (10**6,)})
    tr = Trainer(cfg, RayBatchSource.from_frames(cams[:-1], imgs[:-1]), SCENE.aabb)
    tr.train(progress=False)
    before = psnr(render_view(tr.model, cams[-1])["rgb"].clamp(0, 1), imgs[-1])
    assert tr.model.field.sigma_grid.resolution == 16
    for f in tr.model.fields():
        f.upsample(32, tr.opt.state)
    assert tr.model.field.sigma_grid.resolution == 32
    after = psnr(render_view(tr.model, cams[-1])["rgb"].clamp(0, 1), imgs[-1])
    assert after >= before - 0.5, (before, after)
    assert before > 15  # it learned something to keep


def test_upsample_at_follows_the_schedule_it_is_given():
    """``upsample_at`` marks are fractions of the schedule (a seconds budget sets it while training): the grid
    grows a level as each mark is passed, geometrically from ``grid_start`` to ``grid_resolution``, and never
    shrinks back."""
    from rawfield.radiance.model import RadianceModel

    cfg = get_preset("fast").replace(grid_start=16, grid_resolution=64, upsample_at=(0.25, 0.5), steps=10**9)
    model = RadianceModel(cfg, SCENE.aabb)
    assert model.field.sigma_grid.resolution == 16
    assert model.upsample_resolution(100, 10**9) is None  # the schedule is not set yet
    assert model.upsample_resolution(100, 1000) is None
    assert model.upsample_resolution(250, 1000) == 32  # 16 · 4^(1/2)
    assert model.upsample_resolution(600, 1000) == 64  # a mark skipped (a budget re-fitted): straight to level 2
    model.field.upsample(64)
    assert model.upsample_resolution(700, 1000) is None  # reached once
    assert model.upsample_resolution(300, 400) is None  # the schedule shortened: no shrink


def test_frame_gains_learn_each_frames_exposure_and_render_new_views_at_their_mean():
    """Per-frame appearance: two copies of the same frames, one 1.5× brighter in red, train the field and one
    gain per frame; the gains' log mean is 0, so the field renders the frames' geometric mean and the red gain
    ratio of the two copies is 1.5 (RadianceConfig.frame_gains)."""
    cams = orbit_cameras(4, size=16, cfa=None)
    imgs = [render_truth(SCENE, c)[0] for c in cams]
    tint = torch.tensor([1.5, 1.0, 1.0])[:, None, None]
    cfg = get_preset("fast").replace(**{**CFG, "steps": 150, "batch_rays": 256, "coarse_samples": 24,
                                        "grid_resolution": 24, "frame_gains": True})
    tr = Trainer(cfg, RayBatchSource.from_frames(cams + cams, imgs + [i * tint for i in imgs]), SCENE.aabb)
    tr.train(progress=False)
    g = tr.model.frame_gains(torch.arange(8))
    torch.testing.assert_close(g.log().mean(0), torch.zeros(3), atol=1e-5, rtol=0)
    ratio = (g[4:] / g[:4]).detach()
    assert ((ratio[:, 0] - 1.5).abs() < 0.1).all(), ratio
    assert ((ratio[:, 1:] - 1.0).abs() < 0.05).all(), ratio
