"""Surfaces: the SDF field (VolSDF density, eikonal), depth cues (MonoSDF's scale-and-shift-invariant
loss, sparse points), marching-cubes export and PLY files read back by an independent reader."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from spheres import Spheres, orbit_cameras

from rawfield.bench.surface import level_fn
from rawfield.errors import InvalidInputError
from rawfield.radiance import RayBatchSource, Trainer, get_preset, make_field
from rawfield.radiance.cues import DepthCues, ssi_depth_loss
from rawfield.radiance.export import extract_mesh, vertex_colours, write_ply
from rawfield.radiance.fields import laplace_density
from rawfield.sim.scenes import render_truth, sphere_cameras

AABB = torch.tensor([[-1.2, -1.2, -1.2], [1.2, 1.2, 1.2]])


def test_laplace_density_is_volsdf_and_matches_a_numerical_cdf():
    """σ = Ψ_β(−s)/β with Ψ the Laplace CDF: compare with the CDF integrated numerically."""
    beta = torch.tensor(0.1, dtype=torch.float64)
    s = torch.linspace(-1, 1, 41, dtype=torch.float64)
    grid = torch.linspace(-10, 10, 200001, dtype=torch.float64)
    pdf = torch.exp(-grid.abs() / beta) / (2 * beta)
    cdf = torch.cumsum(pdf, 0) * (grid[1] - grid[0])
    psi = torch.from_numpy(np.interp((-s).numpy(), grid.numpy(), cdf.numpy()))
    torch.testing.assert_close(laplace_density(s, beta), psi / beta, atol=1e-3, rtol=1e-3)
    assert float(laplace_density(torch.tensor(-5.0), torch.tensor(0.1))) == pytest.approx(10.0, rel=1e-6)


def test_untrained_sdf_is_its_initial_sphere_and_exports_exactly():
    """Geometric initialisation: the zero level is a sphere of radius 0.6 × the box half-size; the
    exported mesh lies on it (Chamfer to the analytic surface < the lattice spacing / 4) with
    outward unit normals, and the PLY reads back (plyfile) with the stated counts."""
    plyfile = pytest.importorskip("plyfile", reason="plyfile (a dev dependency) reads the PLY back")
    torch.manual_seed(0)
    field = make_field("sdf", AABB)
    verts, faces, normals = extract_mesh(field, AABB, resolution=64)
    r = np.linalg.norm(verts, axis=1)
    spacing = 2.4 / 63
    assert np.abs(r - 0.72).mean() < spacing / 4 and np.abs(r - 0.72).max() < spacing
    assert ((normals * verts).sum(1) / r > 0.99).mean() > 0.99  # outward, radial
    cols = (vertex_colours(field, verts, normals).clamp(0, 1) * 255).to(torch.uint8).numpy()
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = write_ply(Path(tmp) / "m.ply", verts, faces=faces, colours=cols, normals=normals)
        ply = plyfile.PlyData.read(str(path))
        assert ply["vertex"].count == len(verts) and ply["face"].count == len(faces)
        v = ply["vertex"]
        back = np.stack([v["x"], v["y"], v["z"]], 1)
        np.testing.assert_allclose(back, verts, rtol=0, atol=0)
        nrm = np.stack([v["nx"], v["ny"], v["nz"]], 1)
        assert np.isfinite(nrm).all() and np.allclose(np.linalg.norm(nrm, axis=1), 1, atol=1e-4)
        assert v["red"].dtype == np.uint8 and int(v["red"].max()) <= 255
        tri = np.stack(ply["face"]["vertex_indices"])
        assert tri.shape == faces.shape and int(tri.max()) < len(verts)
        assert not list(Path(tmp).glob(".*tmp*"))  # atomic: no temporary left


def test_mesh_of_a_field_that_never_crosses_the_level_is_a_clear_error():
    field = make_field("sdf", AABB)
    with pytest.raises(InvalidInputError, match="level"):
        extract_mesh(field, AABB, resolution=16, level=50.0)


def test_ssi_depth_loss_ignores_scale_and_shift_of_the_cue():
    g = torch.Generator().manual_seed(0)
    pred = torch.rand(100, generator=g) + 1
    assert float(ssi_depth_loss(pred, 3.0 * pred - 0.7)) < 1e-10
    assert float(ssi_depth_loss(pred, torch.rand(100, generator=g))) > 1e-3


def test_metric_cues_on_an_sdf_field_pull_its_distance_at_the_cue_points_to_zero():
    """Geo-NeuS's term: the cue term of an SDF field given metric cues is ``depth_weight · mean |sdf|`` at
    the cue points — 0 for points on the untrained field's 0.72 sphere, 0.22 for points at radius 0.5."""
    cams = orbit_cameras(4, 16, cfa=None)
    rays = RayBatchSource.from_frames(cams, [render_truth(Spheres(), c)[0] for c in cams])
    cfg = get_preset("sdf").replace(eikonal_weight=0.0, depth_batch=64)
    dirs = torch.nn.functional.normalize(torch.randn(32, 3, generator=torch.Generator().manual_seed(1)), dim=-1)
    origins = -3.0 * dirs
    for radius, expected in ((0.72, 0.0), (0.5, 0.22)):
        cues = DepthCues(origins, dirs, torch.full((32,), 3.0 - radius), torch.ones(32), metric=True)
        torch.manual_seed(0)
        tr = Trainer(cfg, rays, AABB, cues=cues)
        assert float(tr._geometry_terms().detach()) == pytest.approx(cfg.depth_weight * expected, abs=1e-5)


def test_point_cues_are_metric_and_drop_occluded_points():
    """Points on the spheres seen from orbit cameras: each kept cue's depth equals its point's
    distance; a point behind the main sphere (its far side) is hidden from a camera in front."""
    scene = Spheres()
    cams = orbit_cameras(1, 48, cfa=None)
    centre = np.asarray(cams[0].c2w[:, 3])
    towards = centre / np.linalg.norm(centre)
    near_pt, far_pt = 0.5 * towards, -0.5 * towards  # the main sphere's near and far poles
    cues = DepthCues.from_points(cams, np.stack([near_pt, far_pt]), cell=8)
    assert len(cues) == 1
    assert float(cues.depth[0]) == pytest.approx(float(np.linalg.norm(centre - near_pt)), rel=1e-5)
    o, d = cues.origins[0].double().numpy(), cues.dirs[0].double().numpy()
    assert np.allclose(o + d * float(cues.depth[0]), near_pt, atol=1e-5)
    img, depth = render_truth(scene, cams[0])
    dense = DepthCues.from_depth_maps(cams, [depth], stride=3)
    assert len(dense) == int(torch.isfinite(depth[::3, ::3]).sum())


def _train(steps: int, cues: DepthCues | None, cams, imgs) -> Trainer:
    cfg = get_preset("sdf").replace(steps=steps, batch_rays=256, background=0.05, seed=0)
    tr = Trainer(cfg, RayBatchSource.from_frames(cams, list(imgs)), AABB, cues=cues)
    tr.train(progress=False)
    return tr


@pytest.fixture(scope="module")
def scan():
    """The spheres scene scanned from all around (46 views at 64 px), trained with the sdf preset for
    2000 steps without and with sparse true-depth cues at 5% of the pixels (metric, as SfM points are)."""
    scene = Spheres()
    cams = sphere_cameras(46, 64)
    imgs, depths = zip(*[render_truth(scene, c) for c in cams])
    g = torch.Generator().manual_seed(0)
    sparse = [torch.where(torch.rand(d.shape, generator=g) < 0.05, d, torch.tensor(math.inf)) for d in depths]
    cues = DepthCues.from_depth_maps(cams, sparse, stride=1, metric=True)
    return scene, cues, _train(2000, None, cams, imgs), _train(2000, cues, cams, imgs)


def test_sdf_zero_level_lies_within_one_percent_of_the_sphere(scan):
    """The main sphere's learned zero level set against its true radius along 4000 radial directions
    (bench: median 0.86%, see ``rawfield bench surface``), the exported mesh's Chamfer distance to the
    analytic surface of all three spheres stated in the bench; the field stays a distance field and
    learned the images."""
    scene, _, plain, _ = scan
    err = scene.level_error(plain.model.field.sdf)
    assert err["median"] < 0.01 and err["p90"] < 0.03 and err["missing"] < 0.06, err
    x = torch.rand(2000, 3, generator=torch.Generator().manual_seed(0)) * 2.4 - 1.2
    assert float(plain.model.field.eikonal(x).detach()) < 0.1
    assert plain.history[-1]["psnr"] > plain.history[0]["psnr"] + 5


def test_sparse_depth_cues_hold_the_surface_to_the_cue_points(scan):
    """Same steps, same seed: with metric cues the learned distance at the cue points (true surface points)
    is closer to zero than without (measured: mean |sdf| 0.0073 → 0.0055), and the cued zero level is still
    within 1% of the sphere.
    (The cues do not robustly improve the whole surface on this scene — see the README's surfaces section:
    the bench's scan and a 12-view scan came out worse with them — so no Chamfer ordering is asserted.)"""
    scene, cues, plain, cued = scan
    pts = cues.origins + cues.dirs * cues.depth[:, None]
    with torch.no_grad():
        off = [float(tr.model.field.sdf(pts).abs().mean()) for tr in (plain, cued)]
    assert off[1] < 0.85 * off[0], off
    assert scene.level_error(cued.model.field.sdf)["median"] < 0.01


def test_the_beta_cap_follows_its_schedule_and_old_runs_load_without_it():
    """β = min(learned, cap); the cap falls geometrically from the field's start to ``beta_end`` over
    ``beta_from``..``beta_until`` of the steps and the trainer sets it every step; a state dict saved before the
    cap existed loads with no cap, a config saved before ``beta_from`` with the 0 it was trained with."""
    from rawfield.radiance.train import beta_cap_at

    cfg = get_preset("sdf").replace(steps=100, beta_end=0.005, beta_from=0.0, beta_until=0.8)
    assert beta_cap_at(0, cfg) == pytest.approx(0.05) and beta_cap_at(80, cfg) == pytest.approx(0.005)
    assert beta_cap_at(40, cfg) == pytest.approx(math.sqrt(0.05 * 0.005))
    assert beta_cap_at(100, cfg) == beta_cap_at(80, cfg)
    held = cfg.replace(beta_from=0.4)  # held at the start, then the same geometric fall over 40..80
    assert beta_cap_at(40, held) == pytest.approx(0.05) and beta_cap_at(80, held) == pytest.approx(0.005)
    assert beta_cap_at(60, held) == pytest.approx(math.sqrt(0.05 * 0.005))
    field = make_field("sdf", Spheres().aabb)
    assert float(field.beta.detach()) == pytest.approx(0.05 + 1e-4)  # no cap until a trainer sets one
    field.beta_cap.fill_(0.01)
    assert float(field.beta.detach()) == pytest.approx(0.01)
    old = {k: v for k, v in field.state_dict().items() if k != "beta_cap"}
    fresh = make_field("sdf", Spheres().aabb)
    fresh.load_state_dict(old)
    assert math.isinf(float(fresh.beta_cap))
    cams = orbit_cameras(4, 16, cfa=None)
    tr = Trainer(cfg.replace(steps=10, batch_rays=64),
                 RayBatchSource.from_frames(cams, [render_truth(Spheres(), c)[0] for c in cams]), Spheres().aabb)
    tr.train(until=6, progress=False)
    assert float(tr.model.field.beta_cap) == pytest.approx(beta_cap_at(5, tr.cfg))
    assert float(tr.model.field.beta.detach()) <= float(tr.model.field.beta_cap) + 1e-9
    tr.model.field.beta_cap.fill_(0.003)  # as a finished run resumed for more steps: the cap never rises again
    tr.train(until=7, progress=False)
    assert float(tr.model.field.beta_cap) == pytest.approx(0.003)
    from rawfield.radiance.model import RadianceConfig

    saved = {k: v for k, v in dataclasses.asdict(cfg).items() if k != "beta_end"}  # a run saved before the cap
    assert RadianceConfig.from_saved(saved).beta_end == 0.0 and RadianceConfig.from_saved(saved).steps == 100
    saved = {k: v for k, v in dataclasses.asdict(get_preset("sdf")).items() if k not in ("beta_until", "beta_from")}
    saved["beta_until"] = 0.5  # a run saved between the two settings
    assert RadianceConfig.from_saved(saved).beta_from == 0.0 and get_preset("sdf").beta_from == 0.4
    assert RadianceConfig.from_saved(saved).beta_until == 0.5


def test_level_error_reads_the_radius_of_a_known_sphere():
    """The untrained SDF is a sphere of radius 0.72 about the origin: the main sphere's (R = 0.5) level
    error is (0.72 − 0.5)/0.5 = 0.44 in every direction, outward; a field with no crossing is all missing."""
    scene = Spheres()
    err = scene.level_error(level_fn(make_field("sdf", scene.aabb)))  # through the bench's device-safe wrapper
    assert err["median"] == pytest.approx(0.44, abs=1e-4) and err["p90"] == pytest.approx(0.44, abs=1e-4)
    assert err["signed"] == pytest.approx(0.44, abs=1e-4) and err["missing"] == 0.0
    assert scene.level_error(lambda p: torch.ones(len(p)))["missing"] == 1.0
