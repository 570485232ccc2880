"""Scene spaces (box, contraction, NDC), the capture classifier, and TV's and the distortion loss's gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rawfield.radiance.config import get_preset
from rawfield.radiance.losses import distortion_loss, grid_tv
from rawfield.radiance.model import RadianceModel
from rawfield.radiance.space import BoxSpace, ContractedSpace, NDCSpace, classify_capture, make_space


def _look(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    """OpenCV camera-to-world at ``centre`` looking at ``target`` (y down, world up −y)."""
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(np.array([0.0, -1.0, 0.0]), z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.concatenate([np.stack([x, y, z], 1), centre[:, None]], 1)


def _rig(kind: str, n: int = 24) -> np.ndarray:
    g = np.random.default_rng(0)
    if kind == "forward":  # a hand-held grid of photos of a scene 4 units ahead
        cs = [np.array([x, y, 0.0]) for x, y in g.uniform(-0.3, 0.3, (n, 2))]
        return np.stack([_look(c, np.array([0.0, 0.0, 4.0]) + g.normal(0, 0.2, 3)) for c in cs])
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([3 * np.cos(a), -0.5 + 0 * a, 3 * np.sin(a)], 1)
    if kind == "inward":  # an orbit around an object at the origin
        return np.stack([_look(c, np.zeros(3)) for c in ring])
    return np.stack([_look(c, 2 * c) for c in ring])  # 360: looking outward from a ring


@pytest.mark.parametrize("kind", ["forward", "inward", "360"])
def test_the_classifier_names_synthetic_rigs(kind):
    assert classify_capture(_rig(kind))[0] == kind


def test_an_arc_of_84_degrees_is_inward_not_forward():
    a = np.radians(np.linspace(-42, 42, 30))
    cams = np.stack([_look(np.array([2 * np.sin(t), -0.3, -2 * np.cos(t)]), np.zeros(3)) for t in a])
    kind, m = classify_capture(cams)
    assert kind == "inward" and m["axis_spread_deg"] > 40


def test_ndc_of_a_point_is_its_projection_and_rays_stay_straight():
    """NDC (Mildenhall 2019): x_ndc = ax·x/z, y_ndc = ay·y/z, z_ndc = 1 − 2n/z in the reference camera's frame,
    i.e. the pixel of the point's projection; a world ray maps to a straight segment whose NDC depth runs
    linear in disparity from −1 on the near plane."""
    r = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]
    r *= np.sign(np.linalg.det(r))
    c = np.array([0.3, -0.2, 0.5])
    fx, fy, w, h, near = 400.0, 420.0, 640, 480, 2.0
    sp = NDCSpace.for_cameras(np.concatenate([r, c[:, None]], 1)[None], np.array([[fx, fy, w / 2, h / 2]]),
                              np.array([[w, h]]), near / 0.75)
    assert sp.near == pytest.approx(near)
    local = np.array([[0.4, -0.3, 3.0], [-1.0, 0.5, 7.5], [0.0, 0.0, near]])
    world = torch.tensor(local @ r.T + c, dtype=torch.float32)
    ndc = sp.to_field(world, torch.zeros(2, 3)).double().numpy()
    u = fx * local[:, 0] / local[:, 2] + w / 2  # the pixel it projects to
    np.testing.assert_allclose((ndc[:, 0] + 1) * w / 2, u, rtol=1e-5)
    np.testing.assert_allclose(ndc[:, 1], 2 * fy / h * local[:, 1] / local[:, 2], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ndc[:, 2], 1 - 2 * near / local[:, 2], atol=1e-6)
    o = torch.tensor(np.array([c + r @ [0.1, 0.05, 0.0]]), dtype=torch.float32)
    d = torch.nn.functional.normalize(torch.tensor(np.array([r @ [0.2, -0.1, 1.0]]), dtype=torch.float32), dim=-1)
    t = sp.ray_t(o, d, 16, torch.zeros(2, 3))
    p = sp.to_field(o[:, None] + d[:, None] * t[..., None], torch.zeros(2, 3))[0].double()
    assert p[0, 2] == pytest.approx(-1.0, abs=1e-4)  # on the near plane
    seg = p[1:] - p[:1]
    cross = torch.linalg.cross(seg[1:], seg[-1:].expand_as(seg[1:]))
    assert float(cross.norm(dim=-1).max()) < 1e-4  # collinear
    dz = (p[1:, 2] - p[:-1, 2]).numpy()
    np.testing.assert_allclose(dz, dz.mean(), rtol=1e-3)  # uniform NDC depth = linear in disparity
    s = sp.t_to_s(t, o, d, torch.zeros(2, 3))
    np.testing.assert_allclose(s[0].numpy(), np.linspace(0, 1, 17), atol=1e-4)


def test_spaces_are_objects_the_model_takes():
    box = torch.tensor([[-1.0] * 3, [1.0] * 3])
    assert isinstance(make_space("box"), BoxSpace) and isinstance(make_space("contract"), ContractedSpace)
    cfg = get_preset("forward").replace(ndc_frame=(1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1.5, 2.0, 0.5))
    m = RadianceModel(cfg, box)
    assert m.space.kind == "ndc" and m.grid is not None
    o = torch.zeros(4, 3)
    d = torch.nn.functional.normalize(torch.tensor([[0.1, 0.0, 1.0]] * 4), dim=-1)
    out = m.render_rays(o, d)
    assert torch.isfinite(out["rgb"]).all() and out["t"].shape == (4, cfg.coarse_samples + 1)
    old = get_preset("unbounded").replace(space="")  # a run saved before spaces: the contract flag decides
    assert RadianceModel(old, box).space.kind == "contract"
    assert RadianceModel(get_preset("fast").replace(space=""), box).space.kind == "box"


def test_total_variation_and_distortion_gradients_match_finite_differences():
    g = torch.Generator().manual_seed(0)
    planes = torch.randn(3, 2, 5, 5, generator=g, dtype=torch.float64, requires_grad=True)
    lines = torch.randn(3, 2, 5, 1, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p, ln: grid_tv(p, ln), (planes, lines))
    assert float(grid_tv(torch.ones(3, 2, 5, 5), torch.ones(3, 2, 5, 1))) == 0.0  # constant grids: no variation
    w = torch.rand(4, 8, generator=g, dtype=torch.float64, requires_grad=True)
    s = torch.sort(torch.rand(4, 9, generator=g, dtype=torch.float64), -1).values.requires_grad_(True)
    assert torch.autograd.gradcheck(distortion_loss, (w, s))


def test_every_setting_is_in_one_component_and_renderers_are_objects():
    """COMPONENTS partitions RadianceConfig's fields in the class's order (the sections of a settings file); the
    model takes its renderer as an object: NeuS for an SDF field with ``sdf_render="neus"``, density otherwise."""
    import dataclasses

    from rawfield.radiance.config import COMPONENTS, RadianceConfig
    from rawfield.radiance.renderers import DensityRenderer, NeuSRenderer

    names = [f.name for f in dataclasses.fields(RadianceConfig)]
    assert [n for comp in COMPONENTS.values() for n in comp] == names
    cfg = get_preset("fast")
    assert cfg.sections()["optimiser"]["lr"] == cfg.lr and set(cfg.sections()) == set(COMPONENTS)
    box = torch.tensor([[-1.0] * 3, [1.0] * 3])
    assert isinstance(RadianceModel(cfg, box).renderer, DensityRenderer)
    assert isinstance(RadianceModel(get_preset("sdf").replace(sdf_render="neus"), box).renderer, NeuSRenderer)
    assert isinstance(RadianceModel(get_preset("sdf").replace(sdf_render="volsdf"), box).renderer, DensityRenderer)
    o, d = torch.zeros(2, 3), torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    for kind in ("box", "contract"):  # RadianceConfig.near: where samples start (0: 0.05)
        assert RadianceModel(cfg.replace(space=kind), box).near_far(o, d)[0].tolist() == pytest.approx([0.05] * 2)
        near = RadianceModel(cfg.replace(space=kind, near=0.3), box).near_far(o, d)[0]
        assert near.tolist() == pytest.approx([0.3] * 2)
