"""Scene contraction for unbounded captures (mip-NeRF 360, L∞ form): the map, the sampler, the
optical depth over contracted lengths, and a contracted model's training, rendering and export."""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest
import torch

from rawfield.errors import ConfigError
from rawfield.radiance.config import RadianceConfig, get_preset
from rawfield.radiance.model import FAR_RATIO, RadianceModel, contract, contracted_t

sys.path.insert(0, os.path.dirname(__file__))
from spheres import Spheres, orbit_cameras  # noqa: E402

BOX = torch.tensor([[-1.0, -2.0, 0.0], [3.0, 2.0, 1.0]])


def test_contraction_is_the_box_map_inside_and_a_continuous_squash_outside(rng):
    lo, hi = BOX
    inside = lo + torch.from_numpy(rng.random((500, 3))).float() * (hi - lo)
    torch.testing.assert_close(contract(inside, lo, hi), (inside - (hi + lo) / 2) / ((hi - lo) / 2))
    far = torch.from_numpy(rng.normal(size=(500, 3)) * 10.0 ** rng.uniform(0, 12, (500, 1))).float()
    c = contract(far, lo, hi)
    assert bool(torch.isfinite(c).all()) and float(c.abs().amax()) <= 2.0
    # continuous across the box face, and the L∞ radius grows monotonically along a ray leaving the box
    d = torch.nn.functional.normalize(torch.from_numpy(rng.normal(size=(64, 3))).float(), dim=-1)
    t = torch.logspace(-2, 6, 400)
    pts = ((hi + lo) / 2) + d[:, None, :] * t[None, :, None]
    rho = contract(pts, lo, hi).abs().amax(-1)
    assert bool((rho[:, 1:] >= rho[:, :-1] - 1e-6).all()) and float(rho[:, -1].min()) > 1.99
    face = torch.tensor([[3.0, 0.5, 0.5]])
    eps = torch.tensor([[1e-4, 0.0, 0.0]])
    torch.testing.assert_close(contract(face + eps, lo, hi), contract(face - eps, lo, hi), atol=1e-4, rtol=0)


def test_contracted_sampler_half_in_the_box_half_in_disparity():
    near, exit = torch.tensor([0.1, 0.5]), torch.tensor([2.0, 4.0])
    s = torch.linspace(0, 1, 65).expand(2, 65)
    t = contracted_t(s, near, exit)
    assert bool((t[:, 1:] > t[:, :-1]).all())
    torch.testing.assert_close(t[:, 0], near)
    torch.testing.assert_close(t[:, 32], exit)
    torch.testing.assert_close(t[:, -1], FAR_RATIO * exit)
    torch.testing.assert_close(t[:, 16], (near + exit) / 2)  # uniform in distance inside
    disp = 1 / t[:, 32:]
    torch.testing.assert_close(disp[:, 1:] - disp[:, :-1], (disp[:, 1:2] - disp[:, :1]).expand(2, 32))  # in disparity


class Constant(torch.nn.Module):
    """A field of constant density ``sigma`` (per contracted unit) and colour 0.5."""

    def __init__(self, sigma: float) -> None:
        super().__init__()
        self.sigma, self.w = sigma, torch.nn.Parameter(torch.zeros(()))

    def density(self, pts):
        return torch.full(pts.shape[:1], self.sigma) + 0 * self.w, None

    def appearance(self, pts, dirs, h):
        return torch.full((pts.shape[0], 3), 0.5)


@pytest.mark.parametrize("sigma", [0.3, 1.0])
def test_optical_depth_is_over_contracted_length(sigma):
    aabb = torch.tensor([[-1.0] * 3, [1.0] * 3])
    model = RadianceModel(get_preset("unbounded").replace(occupancy=False, coarse_samples=256), aabb)
    model.field = Constant(sigma)
    o, d = torch.zeros(1, 3), torch.tensor([[1.0, 0.0, 0.0]])
    with torch.no_grad():
        out = model.render_rays(o, d)
    # from t = 0.05 (near) to 1000 × the box exit (t = 1): contracted x runs 0.05 → 2 − 1/1000
    length = (2 - 1 / FAR_RATIO) - 0.05
    assert float(out["acc"][0]) == pytest.approx(1 - math.exp(-sigma * length), rel=1e-4)
    assert 0.05 < float(out["depth"][0]) < FAR_RATIO  # world units


def test_contracted_training_renders_and_exports(tmp_path):
    from rawfield.radiance import RayBatchSource, Trainer, render_view
    from rawfield.radiance.export import extract_mesh
    from rawfield.sim.scenes import render_truth

    scene = Spheres()
    cams = orbit_cameras(4, size=12, cfa=None)
    rays = RayBatchSource.from_frames(cams, [render_truth(scene, c)[0] for c in cams])
    cfg = get_preset("unbounded").replace(steps=60, batch_rays=128, coarse_samples=16, grid_resolution=16,
                                          occupancy_warmup=4, occupancy_every=4, occupancy_resolution=16)
    aabb = scene.aabb
    with torch.device("meta"):  # no tensor made off the model's device
        tr = Trainer(cfg, rays, aabb, device="cpu")
        hist = tr.train(progress=False, checkpoint=tmp_path / "ck.pt")
        out = render_view(tr.model, cams[0], aperture_radius=0.05, focus_distance=3.0, lens_samples=2)
        again = Trainer(cfg, rays, aabb, device="cpu")
        again.load(tmp_path / "ck.pt")
    torch.testing.assert_close(render_view(again.model, cams[1])["rgb"], render_view(tr.model, cams[1])["rgb"])
    assert tr.model.field.norm.lo.tolist() == [-2.0] * 3 and tr.model.grid.aabb[1].tolist() == [2.0] * 3
    first, last = np.mean([h["psnr"] for h in hist[:10]]), np.mean([h["psnr"] for h in hist[-10:]])
    assert last > first + 1 and bool(torch.isfinite(out["rgb"]).all())
    world = tr.model.world_field()
    lo, hi = aabb
    p = lo + torch.rand(2000, 3, generator=torch.Generator().manual_seed(0)) * (hi - lo)
    with torch.no_grad():
        torch.testing.assert_close(world.density(p)[0], tr.model.field.density(contract(p, lo, hi))[0])
        level = float(world.density(p)[0].median())
    verts, faces, normals = extract_mesh(world, tr.model.box, resolution=16, level=level)
    assert len(faces) and np.isfinite(verts).all() and (verts >= lo.numpy() - 1e-4).all()


def test_contract_refused_for_sdf_and_off_for_runs_saved_before():
    with pytest.raises(ConfigError, match="sdf"):
        RadianceModel(get_preset("sdf").replace(contract=True), torch.tensor([[-1.0] * 3, [1.0] * 3]))
    assert RadianceConfig.from_saved({"field": "planes"}).contract is False
    assert get_preset("unbounded").contract and not get_preset("fast").contract
