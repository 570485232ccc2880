"""Hard cases for the radiance backend: huge densities, zero-length intervals, black and saturated
pixels, exp overflow, zero targets, half-precision autocast — no NaN or inf in values or gradients."""

from __future__ import annotations

import math

import pytest
import torch

from rawfield.radiance import noise_nll_loss, rawnerf_loss, volume_render
from rawfield.radiance.fields import PlanesField, hdr_activation
from rawfield.radiance.losses import srgb_l2_loss
from rawfield.radiance.samplers import sample_pdf


@pytest.mark.parametrize("sigma_value", [0.0, 1e-8, 1.0, 1e4, 1e10])
def test_volume_render_extreme_densities(sigma_value):
    sigma = torch.full((4, 16), sigma_value, requires_grad=True)
    t = torch.linspace(0, 2, 17).expand(4, 17).contiguous()
    rgb = torch.rand(4, 16, 3, requires_grad=True)
    out = volume_render(sigma, rgb, t, background=1.0)
    assert all(bool(torch.isfinite(v).all()) for v in out.values())
    (out["rgb"].sum() + out["depth"].sum()).backward()
    assert bool(torch.isfinite(sigma.grad).all()) and bool(torch.isfinite(rgb.grad).all())
    assert float(out["acc"].detach().max()) <= 1.0 + 1e-6


def test_zero_length_and_degenerate_intervals():
    t = torch.tensor([[1.0, 1.0, 1.0, 2.0], [0.5, 0.5, 0.5, 0.5]])
    sigma = torch.full((2, 3), 1e6, requires_grad=True)
    out = volume_render(sigma, torch.ones(2, 3, 3), t)
    out["rgb"].sum().backward()
    assert bool(torch.isfinite(out["depth"]).all()) and bool(torch.isfinite(sigma.grad).all())
    s = sample_pdf(t, torch.zeros(2, 3), 8)
    assert bool(torch.isfinite(s).all())


def test_hdr_activation_does_not_overflow():
    x = torch.tensor([-1e4, 0.0, 50.0, 1e4], requires_grad=True)
    y = hdr_activation(x)
    y.sum().backward()
    assert bool(torch.isfinite(y).all()) and bool(torch.isfinite(x.grad).all())


@pytest.mark.parametrize("target", [torch.zeros(8, 3), torch.ones(8, 3), torch.full((8, 3), 50.0)])
def test_losses_on_black_saturated_and_zero_targets(target):
    from rawfield.isp.noise import NoiseModel

    pred = torch.cat([torch.zeros(4, 3), torch.full((4, 3), 1e3)]).requires_grad_()
    for loss in (rawnerf_loss(pred, target), noise_nll_loss(pred, target, NoiseModel(shot=[1e-3] * 3)),
                 srgb_l2_loss(pred, target)):
        g, = torch.autograd.grad(loss, pred)
        assert bool(torch.isfinite(loss)) and bool(torch.isfinite(g).all())


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_field_under_autocast(dtype):
    f = PlanesField(torch.tensor([[-1.0] * 3, [1.0] * 3]), resolution=16)
    x = torch.rand(64, 3) * 2 - 1
    with torch.autocast("cpu", dtype=dtype):
        sigma, rgb = f(x, torch.nn.functional.normalize(x, dim=-1))
        t = torch.linspace(0, 1, 9).expand(8, 9)
        out = volume_render(sigma.reshape(8, 8).float(), rgb.reshape(8, 8, 3).float(), t)
        loss = rawnerf_loss(out["rgb"], torch.rand(8, 3))
    loss.backward()
    assert bool(torch.isfinite(loss)) and all(bool(torch.isfinite(p.grad).all()) for p in f.parameters()
                                              if p.grad is not None)


def _train_tabletop(precision: str):
    from rawfield.radiance import build_training, get_preset
    from rawfield.sim.scenes import Tabletop, arc_cameras, render_truth

    scene = Tabletop()
    cams = arc_cameras(4, 24, 18)
    imgs = [render_truth(scene, c)[0] for c in cams]
    cfg = get_preset("fast").replace(steps=80, precision=precision, batch_rays=256, target_samples=0)
    tr = build_training(cfg, (cams, imgs), scene.aabb, device="cpu")
    return tr, tr.train(progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["bf16", "fp16"])
def test_training_under_mixed_precision_stays_finite_and_tracks_full_precision(precision):
    """The Trainer's autocast path (``precision``; fp16 with its gradient scaler) on CPU: every loss
    and PSNR finite, the run's PSNR within 0.2 dB of the same run in float32 (the field queries
    differ, compositing and the optimiser stay float32), parameters still float32."""
    from rawfield.radiance.train import amp_dtype

    ref_tr, ref = _train_tabletop("fp32")
    tr, hist = _train_tabletop(precision)
    assert tr.amp == amp_dtype(precision, torch.device("cpu")) and ref_tr.amp is None
    assert tr.scaler.is_enabled() == (precision == "fp16")
    assert all(math.isfinite(h["loss"]) and math.isfinite(h["psnr"]) for h in hist)
    diff = [abs(a["psnr"] - b["psnr"]) for a, b in zip(hist, ref, strict=True)]
    assert 0 < max(diff) and sum(diff) / len(diff) < 0.2  # it ran in lower precision, and tracks float32
    assert all(p.dtype == torch.float32 for p in tr.model.parameters())


def test_auto_precision_is_full_precision_on_cpu():
    from rawfield.errors import UnknownMethodError
    from rawfield.radiance.train import amp_dtype

    assert amp_dtype("auto", torch.device("cpu")) is None and amp_dtype("fp32", torch.device("cpu")) is None
    with pytest.raises(UnknownMethodError):
        amp_dtype("int8", torch.device("cpu"))


@pytest.mark.parametrize("beta", [1e-8, 1e-4, 0.1, 10.0])
def test_sdf_density_finite_for_tiny_beta_and_huge_distances(beta):
    """VolSDF's density at β → 0 and |sdf| up to 1e6: finite values (bounded by 1/β) and gradients."""
    from rawfield.radiance.fields import laplace_density

    s = torch.tensor([-1e6, -10.0, -1e-9, 0.0, 1e-9, 10.0, 1e6], dtype=torch.float64, requires_grad=True)
    b = torch.tensor(beta, dtype=torch.float64, requires_grad=True)
    sigma = laplace_density(s, b)
    assert bool(torch.isfinite(sigma).all()) and float(sigma.detach().max()) <= 1 / beta * (1 + 1e-12)
    sigma.sum().backward()
    assert bool(torch.isfinite(s.grad).all()) and bool(torch.isfinite(b.grad))


@pytest.mark.parametrize("beta", [1e-8, 1e-4, 0.1, 10.0])
def test_neus_opacity_finite_for_tiny_beta_and_huge_distances(beta):
    """NeuS's optical depth per interval at β → 0 and endpoint distances up to ±1e6 (entering, leaving, deep
    inside): non-negative, finite values and gradients; zero on intervals that leave the surface."""
    from rawfield.radiance.fields import neus_optical_depth

    s = torch.tensor([1e6, 10.0, 1e-9, 0.0, -1e-9, -10.0, -1e6, -10.0, 0.0, 1e6], dtype=torch.float64,
                     requires_grad=True)
    b = torch.tensor(beta, dtype=torch.float64, requires_grad=True)
    tau = neus_optical_depth(s, b)
    assert bool(torch.isfinite(tau).all()) and float(tau.detach().min()) >= 0.0
    assert float(tau.detach()[-3:].abs().max()) == 0.0  # leaving: no opacity
    tau.sum().backward()
    assert bool(torch.isfinite(s.grad).all()) and bool(torch.isfinite(b.grad))


def test_sdf_field_finite_far_outside_and_at_the_centre():
    """The SDF field at its box centre (where ‖x‖ has no gradient), far outside the box, and its
    eikonal term there: finite values and parameter gradients."""
    from rawfield.radiance import make_field

    field = make_field("sdf", torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]))
    pts = torch.tensor([[0.0, 0.0, 0.0], [1e4, -1e4, 3e3], [0.999, 0.0, 0.0]])
    sigma, h = field.density(pts)
    rgb = field.appearance(pts, torch.nn.functional.normalize(torch.ones(3, 3), dim=-1), h)
    loss = sigma.sum() + rgb.sum() + field.eikonal(pts)
    loss.backward()
    assert bool(torch.isfinite(sigma).all()) and bool(torch.isfinite(rgb).all())
    assert all(bool(torch.isfinite(p.grad).all()) for p in field.parameters() if p.grad is not None)
