"""Metric depth cues on a density field (rawfield.radiance.cues): the termination loss and the inverse-depth
loss, that training with either moves the rendered depth to the cues, and the shutter table's cues from a
scene's SfM points."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rawfield.radiance import RayBatchSource, Trainer, get_preset
from rawfield.radiance.cameras import Camera
from rawfield.radiance.cues import DepthCues


def _cues(depth, weight=None) -> DepthCues:
    n = len(depth)
    dirs = torch.tensor([[0.0, 0.0, 1.0]]).repeat(n, 1)
    return DepthCues(torch.zeros(n, 3), dirs, torch.tensor(depth, dtype=torch.float32),
                     torch.ones(n) if weight is None else torch.tensor(weight, dtype=torch.float32), metric=True)


def test_metric_cue_loss_is_the_weighted_relative_inverse_depth_error_and_stays_bounded_far_away():
    """``(cue / d − 1)²``, weighted: 0 at the cue, 0.25 at twice its depth, 1 at 1/2 of it, and below 1 for a
    render whose weight lies 1000× beyond (where the squared distance error would be ~4e6)."""
    c = _cues([2.0, 2.0], [1.0, 3.0])
    idx = torch.arange(2)
    assert float(c.loss(torch.tensor([2.0, 2.0]), idx)) == pytest.approx(0.0, abs=1e-12)
    assert float(c.loss(torch.tensor([4.0, 4.0]), idx)) == pytest.approx(0.25)
    assert float(c.loss(torch.tensor([1.0, 4.0]), idx)) == pytest.approx((1.0 * 1.0 + 3.0 * 0.25) / 4.0)
    far = float(c.loss(torch.tensor([2000.0, 2000.0]), idx))
    assert 0.99 < far < 1.0
    pred = torch.tensor([3.0, 3.0], requires_grad=True)
    c.loss(pred, idx).backward()
    assert bool((pred.grad > 0).all())  # a render beyond its cue is pulled nearer


def test_termination_loss_is_the_expected_squared_distance_of_where_the_ray_ends():
    """Oracle: the mean of (x − s_cue)² over terminations x drawn from the piecewise-uniform distribution the
    weights give (the mass left over ending at s = 1), by Monte Carlo; weighted over rays."""
    g = torch.Generator().manual_seed(0)
    s = torch.tensor([[0.0, 0.1, 0.3, 0.35, 0.6, 0.9, 1.0]] * 2)
    weights = torch.tensor([[0.05, 0.4, 0.1, 0.2, 0.05, 0.0], [0.0, 0.0, 0.1, 0.1, 0.6, 0.1]])
    s_cue = torch.tensor([0.32, 0.7])
    c = _cues([1.0, 1.0], [1.0, 3.0])
    got = float(c.termination_loss(weights, s, s_cue, torch.arange(2)))
    n = 400_000
    per = []
    for r in range(2):
        p = torch.cat([weights[r], (1 - weights[r].sum()).reshape(1)])
        k = torch.multinomial(p, n, replacement=True, generator=g)
        lo = torch.cat([s[r, :-1], torch.ones(1)])[k]
        hi = torch.cat([s[r, 1:], torch.ones(1)])[k]
        x = lo + (hi - lo) * torch.rand(n, generator=g)
        per.append(float(((x - s_cue[r]) ** 2).mean()))
    assert got == pytest.approx((per[0] + 3 * per[1]) / 4, rel=5e-3)
    one = torch.tensor([[0.0, 1.0, 0.0]])  # all the weight in the cue's interval: only its width remains
    assert float(c.termination_loss(one, torch.tensor([[0.0, 0.4, 0.6, 1.0]]), torch.tensor([0.5]),
                                    torch.arange(1))) == pytest.approx(0.2**2 / 12)


def test_termination_loss_pulls_a_far_weight_where_the_inverse_depth_error_no_longer_does():
    """The failure it replaces: a ray whose weight lies 1000× beyond its cue. The inverse-depth error's
    gradient in the rendered depth is ~cue / d² (< 1e-5 here); under the termination loss, moving weight from
    the far interval to the cue's lowers the loss by its squared distance (> 0.5 per unit of weight)."""
    c = _cues([0.4])
    d = torch.tensor([400.0], requires_grad=True)
    c.loss(d, torch.arange(1)).backward()
    assert 0 < float(d.grad) < 1e-5
    s = torch.linspace(0, 1, 9)[None]
    w = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.9]], requires_grad=True)
    c.termination_loss(w, s, torch.tensor([0.2]), torch.arange(1)).backward()
    assert float(w.grad[0, -1] - w.grad[0, 1]) > 0.5


def _uniform_views(n: int = 4, size: int = 12):
    """Cameras on the −z side looking at the origin, seeing a uniform grey (no depth in the images)."""
    cams = []
    for i in range(n):
        x = 0.2 * (i - (n - 1) / 2)
        c2w = np.concatenate([np.eye(3), [[x], [0.0], [-2.0]]], 1)
        cams.append(Camera(size, size, size, size, size / 2, size / 2, c2w))
    return cams, [torch.full((3, size, size), 0.5) for _ in cams]


@pytest.mark.slow
@pytest.mark.parametrize("form", ["termination", "inverse"])
def test_cues_move_a_contracted_fields_rendered_depth_to_them(form):
    """Uniform grey views (over black) fix no depth; cue rays through the scene centre at depth 2 bring the
    unbounded preset's rendered depth there (measured: within 0.3% with the inverse-depth loss, 0.6% with the
    termination loss), where training without cues leaves it ~5% off."""
    cams, imgs = _uniform_views()
    origins = torch.tensor(np.stack([c.c2w[:, 3] for c in cams]), dtype=torch.float32)
    dirs = torch.nn.functional.normalize(-origins, dim=-1)
    cues = DepthCues(origins, dirs, origins.norm(dim=-1), torch.ones(len(cams)), metric=True)
    aabb = torch.tensor([[-1.0] * 3, [1.0] * 3])
    cfg = get_preset("unbounded").replace(steps=150, batch_rays=128, coarse_samples=32, grid_resolution=16,
                                          depth_weight=1.0, depth_batch=32, seed=0, background=0.0,
                                          depth_loss=form)
    errs = []
    for given in (None, cues):
        tr = Trainer(cfg, RayBatchSource.from_frames(cams, imgs), aabb, cues=given, device="cpu")
        tr.train(progress=False)
        with torch.no_grad():
            depth = tr.model.render_rays(cues.origins, cues.dirs, randomized=False)["depth"]
        errs.append(float((cues.depth / depth - 1).abs().mean()))
    assert errs[1] < 0.01 and errs[1] < 0.25 * errs[0], errs


def test_shutter_scene_cues_are_its_normalised_points_seen_from_the_training_cameras(colmap_points_scene):
    """A COLMAP scene with points: the bench's cues end on the points normalised as its cameras are; the
    built-in tabletop has none."""
    from rawfield.bench.data import posed_views
    from rawfield.bench.shutter import _depth_cues

    g = np.random.default_rng(0)
    root = colmap_points_scene(3, np.concatenate([g.uniform(-0.5, 0.5, (40, 2)), g.uniform(3.0, 4.0, (40, 1))], 1))
    v = posed_views(root, 64, holdout=0)  # the scene as the bench loads it: its cameras and normalised poses
    poses, cams = v["poses"], v["cams"]
    cues = _depth_cues(poses, cams)
    assert cues is not None and len(cues) > 40
    ends = (cues.origins + cues.dirs * cues.depth[:, None]).double().numpy()
    gap = np.linalg.norm(ends[:, None] - poses.points[None], axis=-1).min(1)
    assert gap.max() < 1e-5
    assert _depth_cues(None, cams) is None
