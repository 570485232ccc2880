"""The shutter experiment's pieces that can be checked exactly: the scoring's alignment, and the dark
captures (rawfield.bench.shutter)."""

from __future__ import annotations

import math

import pytest
import torch

from rawfield.bench.shutter import T_REF, DarkSensor, align_affine
from rawfield.metrics import psnr


def _scene(h: int = 64, w: int = 96) -> torch.Tensor:
    y, x = torch.meshgrid(torch.linspace(0, 1, h), torch.linspace(0, 1, w), indexing="ij")
    return torch.stack([0.2 + 0.6 * x, 0.3 + 0.4 * y, 0.5 + 0.3 * torch.sin(6 * x * y)])


def test_alignment_does_not_raise_the_psnr_of_pure_noise():
    """multinerf's direction (fit the truth to the estimate, then invert) cannot turn noise into a
    score; the opposite regression (the truth on the estimate) would: 11 dB → 18 dB here."""
    gt = _scene()
    noise = 0.5 + 0.3 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(0))
    before, after = psnr(noise, gt), psnr(align_affine(noise, gt), gt)
    assert after <= before
    e, g = noise.reshape(3, -1), gt.reshape(3, -1)  # the oracle shrinkage the old bench used
    cov = ((e - e.mean(1, keepdim=True)) * (g - g.mean(1, keepdim=True))).mean(1) / e.var(1, unbiased=False)
    shrunk = (g.mean(1, keepdim=True) + cov[:, None] * (e - e.mean(1, keepdim=True))).reshape(gt.shape)
    assert psnr(shrunk, gt) > before + 5


def test_alignment_removes_gain_and_offset_exactly():
    gt = _scene()
    est = torch.stack([1.7 * gt[0] + 0.05, 0.4 * gt[1] - 0.01, 2.5 * gt[2]])
    assert torch.allclose(align_affine(est, gt), gt, atol=1e-5)


def test_dark_captures_are_unbiased_and_keep_negative_values():
    """At 1/240 s the brightest value (0.9 of white at 1/7 s) is 34x darker: its mean is unbiased
    within 1% (exact Poisson, no clipping at white or 0), and a black field keeps its negative
    samples after black subtraction (the loss sees them)."""
    sensor = DarkSensor(electrons=100.0)
    g = torch.Generator().manual_seed(0)
    level = 0.9 * (1 / 240) / T_REF
    x = sensor.capture(torch.full((400, 500), level), g)
    assert abs(float(x.double().mean()) / level - 1) < 0.01
    black = sensor.capture(torch.zeros(400, 500), g)
    assert float(black.min()) < 0 and abs(float(black.double().mean())) < 1e-4
    sigma = 3.0 / 100.0  # read noise in normalised units
    assert math.isclose(float(black.double().std()), sigma, rel_tol=0.02)
    assert sensor.black >= 6 * sigma * (sensor.white - sensor.black)  # 0 counts are never reached


def test_validation_split_spreads_distinct_frames_over_the_capture():
    from rawfield.bench.shutter import validation_split

    assert validation_split(40, 5) == [4, 12, 20, 28, 36]
    v = validation_split(10, 1)
    assert v == [5]
    for n, k in [(40, 5), (7, 3), (9, 8)]:
        v = validation_split(n, k)
        assert len(set(v)) == k and all(0 <= i < n for i in v) and v == sorted(v)
    with pytest.raises(ValueError):
        validation_split(4, 4)


@pytest.mark.slow
def test_validation_mse_is_the_clean_error_plus_the_noise_variance():
    """Against noisy frames a field's validation error is its error against the clean frames plus the
    noise variance (Noise2Noise), in the frames' own units: the render brightened by the rays' gain,
    measured Bayer channels only."""
    from dataclasses import replace as dc_replace

    from rawfield.bench.data import scene_views
    from rawfield.bench.shutter import validation_mse
    from rawfield.radiance import RayBatchSource, build_training, get_preset

    cams, imgs, tcams, _, aabb, _, _ = scene_views(64, 4, 1, builtin=True)
    tr = build_training(get_preset("fast").replace(steps=5, seed=0), (cams, imgs), aabb)
    tr.train(progress=False)
    cam = dc_replace(tcams[0], cfa="RGGB", gain=0.25)
    rays = RayBatchSource.from_frames([cam], [torch.zeros(1, cam.height, cam.width)])
    with torch.no_grad():
        clean = tr.model.render_rays(rays.origins, rays.dirs)["rgb"] * 0.25 * rays.masks
    g = torch.Generator().manual_seed(0)
    noise = 0.02 * torch.randn(clean.shape, generator=g) * rays.masks
    garbage = 5.0 * (1 - rays.masks)  # unmeasured channels say nothing
    assert validation_mse(tr.model, dc_replace(rays, targets=clean + garbage), "rawnerf") < 1e-12
    mse = validation_mse(tr.model, dc_replace(rays, targets=clean + noise + garbage), "nll")
    assert mse == pytest.approx(0.02**2, rel=0.1)
    off = validation_mse(tr.model, dc_replace(rays, targets=clean + 0.03 * rays.masks + noise + garbage), "rawnerf")
    assert off == pytest.approx(0.03**2 + 0.02**2, rel=0.1)
    # clipped as the losses clip: at white for raw data, to [0, 1] for 8-bit images
    with torch.no_grad():
        render = tr.model.render_rays(rays.origins, rays.dirs)["rgb"]
    bright = dc_replace(rays, gain=torch.full_like(rays.gain, 1e3), targets=rays.masks + garbage)
    m = rays.masks > 0
    want = float(((render * 1e3).clamp(max=1.0) - 1.0)[m].square().mean())
    assert want < 0.5 * float((render * 1e3 - 1.0)[m].square().mean())  # the clip matters here
    assert validation_mse(tr.model, bright, "rawnerf") == pytest.approx(want, rel=1e-4, abs=1e-9)
    rgb = dc_replace(bright, masks=torch.ones_like(rays.masks), targets=-torch.ones_like(rays.targets))
    want = float(((render * 1e3).clamp(0, 1) + 1.0).square().mean())
    assert validation_mse(tr.model, rgb, "l2") == pytest.approx(want, rel=1e-4)


def test_time_target_names_what_the_run_measured():
    """The ≤ 90-minute line is hit or missed on the full run's own seconds; a run of some columns gives no
    verdict (a 16-minute column is not the 90-minute table)."""
    from rawfield.bench.shutter import SHUTTERS, time_target

    every = [lbl for lbl, _ in SHUTTERS]
    full = [{"name": "beer", "columns": every}, {"name": "lego", "columns": ["∞", "1/7", "1/240"]}]
    assert time_target(89.5 * 60, full).endswith("the full run (every column and the control) took 90 min — hit")
    assert time_target(91 * 60, full).endswith("took 91 min — missed")
    part = time_target(78 * 60, [{"name": "beer", "columns": ["∞", "1/7", "1/60", "1/240"]}])
    assert "not measured — this run (beer ∞, 1/7, 1/60, 1/240) is a part of the table and took 78 min" in part
    assert "hit" not in part and "missed" not in part
    alone = time_target(10, full[:1])  # every column but no control scene: not the full run
    assert "full run (every" not in alone and "not measured" in alone


def test_display_weight_is_the_scorings_display_jacobian():
    """Against finite differences of the scoring's display transform (``srgb(clip(gain · to_srgb · x))``, the
    bench's colour matrix), on both branches of the sRGB curve: each raw channel's weight is its Jacobian column's
    squared norm; past display white the slope at white is kept (no error is weightless)."""
    from rawfield.bench.shutter import RawSpace, display_weight
    from rawfield.isp.encode import ENCODINGS

    srgb, t, gain = ENCODINGS["srgb"][0], RawSpace().to_srgb.double(), 4.0
    x = torch.tensor([[2e-4, 3e-4, 2e-4], [0.01, 0.02, 0.008], [0.05, 0.08, 0.06]], dtype=torch.float64)

    def display(v: torch.Tensor) -> torch.Tensor:
        return srgb((gain * v @ t.T).clamp(0, 1))

    h, w = 1e-7, torch.zeros_like(x)
    for c in range(3):
        e = torch.zeros(3, dtype=torch.float64)
        e[c] = h
        w[:, c] = ((display(x + e) - display(x - e)) / (2 * h)).square().sum(1)
    assert torch.allclose(display_weight(x, t, gain), w, rtol=1e-4)
    eye = torch.eye(3, dtype=torch.float64)
    over = display_weight(torch.full((1, 3), 5.0, dtype=torch.float64), eye, gain)
    assert torch.allclose(over, torch.full((1, 3), (gain * 1.055 / 2.4) ** 2, dtype=torch.float64), rtol=1e-9)


def _dark_rays(n: int = 60_000):
    """Validation 'rays' of a dark column: clean levels half in the shadows, half lit, and one capture of them
    through the bench's sensor (exact Poisson + read noise, 14-bit), with its noise model ``shot·y + read``."""
    from types import SimpleNamespace

    from rawfield.isp.noise import NoiseModel

    g = torch.Generator().manual_seed(3)
    x = torch.cat([torch.full((n // 2, 3), 0.004), torch.full((n // 2, 3), 0.03)]) * torch.tensor([1.0, 1.3, 0.8])
    sensor = DarkSensor(electrons=2000.0)
    y = sensor.capture(x, g)
    noise = NoiseModel(shot=[1 / sensor.electrons] * 3, read=[(sensor.read_e / sensor.electrons) ** 2] * 3)
    return x, SimpleNamespace(targets=y, masks=torch.ones_like(y), noise_id=None), noise


def test_display_error_estimates_the_clean_weighted_error_without_bias():
    """With the noise variance subtracted, the validation error of a render equal to the clean frame is ≈ 0 and
    that of a 20% gain error ≈ its weighted error against the clean frame; without the subtraction both carry
    the weighted noise variance, which here is larger than the error itself."""
    from rawfield.bench.shutter import display_weight, validation_error

    x, rays, noise = _dark_rays()
    preds = {"clean": x.clone(), "gain 1.2": 1.2 * x}
    est = validation_error(preds, rays, "rawnerf", "display", noise)
    ref = (x + 1.2 * x).double() / 2
    eye = torch.eye(3, dtype=torch.float64)
    true = float((display_weight(ref, eye, 0.9 / float(ref.quantile(0.97))) * (0.2 * x.double()) ** 2).mean())
    assert abs(est["clean"]) < 0.1 * true
    assert est["gain 1.2"] == pytest.approx(true, rel=0.1)
    raw = validation_error(preds, rays, "rawnerf", "display", None)
    assert raw["clean"] > true  # the noise term alone outweighs the error: it must go


def test_display_error_ranks_as_the_scores_do_where_the_linear_error_ties():
    """Two renders with the same linear error, one wrong in the shadows and one in the lights: the linear
    validation error cannot tell them apart; the display error (the bench's colour matrix) prefers the one whose
    8-bit image the bench's scorer (plain PSNR, no fit) prefers."""
    from rawfield.bench.shutter import RawSpace, Scorer, validation_error

    x, rays, noise = _dark_rays()
    dark = x[:, 1] < 0.01
    shadows, lights = torch.zeros_like(x), torch.zeros_like(x)
    shadows[dark] = 0.002
    lights[~dark] = 0.002
    preds = {"wrong in the shadows": x + shadows, "wrong in the lights": x + lights}
    lin = validation_error(preds, rays, "rawnerf", "linear")
    assert lin["wrong in the shadows"] == pytest.approx(lin["wrong in the lights"], rel=0.05)
    space = RawSpace()
    disp = validation_error(preds, rays, "rawnerf", "display", noise, space.to_srgb)
    assert disp["wrong in the lights"] < 0.5 * disp["wrong in the shadows"]

    def image(v: torch.Tensor) -> torch.Tensor:  # the rays as a (3, H, W) raw image
        return v.T.reshape(3, 200, -1)

    scorer = Scorer(space, image(x), 0)
    plain = {k: scorer.score(image(p))[2] for k, p in preds.items()}
    assert plain["wrong in the lights"] > plain["wrong in the shadows"] + 3
    assert validation_error(preds, rays, "l2", "display") == validation_error(preds, rays, "l2", "linear")
    with pytest.raises(ValueError, match="linear or display"):
        validation_error(preds, rays, "rawnerf", "srgb")
