"""Surfaces: the SDF field (VolSDF density, eikonal), depth cues (MonoSDF's scale-and-shift-invariant
loss, sparse points), marching-cubes export and PLY files read back by an independent reader."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from spheres import AABB, Spheres, orbit_cameras, scan_views, train_sdf

from rawfield.bench.surface import level_fn
from rawfield.errors import InvalidInputError
from rawfield.radiance import RayBatchSource, Trainer, get_preset, make_field
from rawfield.radiance.cues import DepthCues, ssi_depth_loss
from rawfield.radiance.export import extract_mesh, vertex_colours, write_ply
from rawfield.radiance.fields import laplace_density, neus_optical_depth
from rawfield.sim.scenes import render_truth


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


def _grazing_opacity(render: str, impact: float, beta: float, radius: float = 0.5, n: int = 20000) -> float:
    """Opacity of a ray along x passing at distance ``impact`` from the centre of an analytic sphere."""
    t = torch.linspace(-2.0, 2.0, n + 1, dtype=torch.float64)
    pts = torch.stack([t, torch.full_like(t, impact), torch.zeros_like(t)], -1)
    if render == "neus":
        tau = neus_optical_depth(pts.norm(dim=-1) - radius, torch.tensor(beta, dtype=torch.float64))
    else:
        mid = 0.5 * (pts[1:] + pts[:-1])
        tau = laplace_density(mid.norm(dim=-1) - radius, torch.tensor(beta, dtype=torch.float64)) * (t[1] - t[0])
    return float(1 - torch.exp(-tau.sum()))


def _half_opacity_impact(render: str, beta: float, radius: float = 0.5) -> float:
    lo, hi = radius - 20 * beta, radius + 40 * beta
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _grazing_opacity(render, mid, beta, radius) > 0.5 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("beta", [0.002, 0.01])
def test_neus_silhouettes_lie_on_the_zero_level_and_volsdf_ones_widen(beta):
    """The analytic sphere's silhouette (where a grazing ray reaches half opacity): NeuS's α puts it on
    the zero level (Wang et al. 2021: Φ(0)/Φ(∞) = ½), within 0.05 β; VolSDF's density puts it more than
    2 β outside (the grazing chord gathers the Laplace tail). A head-on ray's NeuS weights are centred on
    the surface (expected depth within 0.05 β)."""
    assert abs(_half_opacity_impact("neus", beta) - 0.5) < 0.05 * beta
    assert _half_opacity_impact("volsdf", beta) - 0.5 > 2 * beta
    assert _grazing_opacity("neus", 0.5 + 3 * beta, beta) == pytest.approx(1 - 1 / (1 + math.exp(-3)), abs=2e-3)
    t = torch.linspace(0.0, 2.0, 20001, dtype=torch.float64)
    tau = neus_optical_depth(1.5 - t - 0.5, torch.tensor(beta, dtype=torch.float64))  # a sphere's pole at t = 1
    w = torch.exp(-torch.cat([tau.new_zeros(1), torch.cumsum(tau, 0)[:-1]])) * -torch.expm1(-tau)
    depth = float((w * 0.5 * (t[1:] + t[:-1])).sum() / w.sum())
    assert abs(depth - 1.0) < 0.05 * beta


def test_neus_rendering_of_an_untrained_sdf_field_sees_its_start_sphere():
    """``sdf_render="neus"`` through the model: rays through the start sphere (radius 0.72 in this box) are
    opaque with their depth on it, rays missing it are clear; an unknown renderer is a clear error."""
    from rawfield.errors import ConfigError
    from rawfield.radiance.model import RadianceModel

    torch.manual_seed(0)
    cfg = get_preset("sdf").replace(sdf_render="neus")
    model = RadianceModel(cfg, AABB)
    model.field.beta_cap.fill_(0.002)
    origins = torch.tensor([[0.0, 0.0, 3.0], [0.0, 0.9, 3.0]])
    dirs = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    with torch.no_grad():
        out = model.render_rays(origins, dirs)
    assert float(out["acc"][0]) > 0.999 and float(out["acc"][1]) < 1e-3
    assert float(out["depth"][0]) == pytest.approx(3.0 - 0.72, abs=0.01)
    with pytest.raises(ConfigError, match="sdf_render"):
        RadianceModel(cfg.replace(sdf_render="neuss"), AABB)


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
    """Geo-NeuS's term: the cue term of an SDF field given metric cues is ``point_weight · mean |sdf|`` at
    the cue points — 0 for points on the untrained field's 0.72 sphere, 0.22 for points at radius 0.5; with
    ``sdf_render="auto"`` the trainer renders such a field with NeuS, and without cues with VolSDF."""
    cams = orbit_cameras(4, 16, cfa=None)
    rays = RayBatchSource.from_frames(cams, [render_truth(Spheres(), c)[0] for c in cams])
    cfg = get_preset("sdf").replace(eikonal_weight=0.0, depth_batch=64)
    dirs = torch.nn.functional.normalize(torch.randn(32, 3, generator=torch.Generator().manual_seed(1)), dim=-1)
    origins = -3.0 * dirs
    for radius, expected in ((0.72, 0.0), (0.5, 0.22)):
        cues = DepthCues(origins, dirs, torch.full((32,), 3.0 - radius), torch.ones(32), metric=True)
        torch.manual_seed(0)
        tr = Trainer(cfg, rays, AABB, cues=cues)
        assert float(tr._geometry_terms().detach()) == pytest.approx(cfg.point_weight * expected, abs=1e-5)
        assert tr.model.cfg.sdf_render == tr.cfg.sdf_render == "neus"
    assert Trainer(cfg, rays, AABB).model.cfg.sdf_render == "volsdf"
    assert Trainer(cfg.replace(sdf_render="volsdf"), rays, AABB, cues=cues).cfg.sdf_render == "volsdf"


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


@pytest.fixture(scope="module")
def scan():
    """The spheres scene (46 views at 64 px) trained with the sdf preset for 1000 steps (VolSDF, the preset's
    renderer): here a level median of 1.5% (p90 3.0%), from the untrained field's 44%. The preset's 1% floor after
    2000 steps is the bench's to show (``rawfield bench surface``: 0.86%)."""
    scene, cams, imgs, _ = scan_views()
    return scene, train_sdf(1000, None, cams, imgs)


@pytest.mark.slow
def test_sdf_zero_level_converges_onto_the_sphere(scan):
    """The main sphere's learned zero level set against its true radius along 4000 radial directions: from the
    untrained 44% to within 3% (median; 6% p90) after 1000 steps; the field stays a distance field (eikonal) and
    learned the images; it renders with VolSDF (no cues)."""
    scene, plain = scan
    assert plain.cfg.sdf_render == "volsdf"
    err = scene.level_error(plain.model.field.sdf)
    assert err["median"] < 0.03 and err["p90"] < 0.06 and err["missing"] < 0.06, err
    x = torch.rand(2000, 3, generator=torch.Generator().manual_seed(0)) * 2.4 - 1.2
    assert float(plain.model.field.eikonal(x).detach()) < 0.1
    assert plain.history[-1]["psnr"] > plain.history[0]["psnr"] + 5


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
    from rawfield.radiance.config import RadianceConfig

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
