"""Volume rendering, samplers, losses, encodings and cameras — reference values and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rawfield.errors import UnknownMethodError
from rawfield.radiance import rawnerf_loss, volume_render
from rawfield.radiance.cameras import Camera, bayer_mask, concentric_disc, pixel_rays, thin_lens
from rawfield.radiance.config import get_preset
from rawfield.radiance.encodings import FourierFeatures, HashGrid, PlaneLineGrid, PositionalEncoding
from rawfield.radiance.fields import FIELDS, HashField, NeRFMLP, PlanesField, RadianceField, make_field
from rawfield.radiance.model import RadianceModel
from rawfield.radiance.samplers import sample_pdf, stratified


def test_volume_render_against_hand_computation():
    sigma = torch.tensor([[0.0, 1.0, 2.0]])
    t = torch.tensor([[0.0, 1.0, 1.5, 3.5]])
    rgb = torch.tensor([[[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]])
    out = volume_render(sigma, rgb, t)
    a1, a2 = 1 - math.exp(-0.5), 1 - math.exp(-4.0)
    w = [0.0, a1, math.exp(-0.5) * a2]
    np.testing.assert_allclose(out["weights"][0].numpy(), w, rtol=1e-6)
    np.testing.assert_allclose(out["trans"][0].numpy(), [1.0, 1.0, math.exp(-0.5)], rtol=1e-6)
    np.testing.assert_allclose(out["rgb"][0].numpy(), [0.0, w[1], w[2]], rtol=1e-6)
    assert float(out["acc"][0]) == pytest.approx(sum(w))
    depth = w[1] * 1.25 + w[2] * 2.5 + (1 - sum(w)) * 3.5
    assert float(out["depth"][0]) == pytest.approx(depth, rel=1e-6)


def test_weights_sum_at_most_one(rng):
    sigma = torch.from_numpy(rng.exponential(5.0, (64, 40))).float()
    t = torch.sort(torch.from_numpy(rng.random((64, 41))).float() * 4, -1).values
    out = volume_render(sigma, torch.rand(64, 40, 3), t, background=1.0)
    assert float(out["acc"].max()) <= 1.0 + 1e-6 and float(out["weights"].min()) >= 0


def test_inverse_cdf_resampling_properties():
    t = torch.linspace(0, 1, 11).expand(4, 11).contiguous()
    w = torch.zeros(4, 10)
    w[:, 3] = 1.0  # all mass in [0.3, 0.4]
    s = sample_pdf(t, w, 64, randomized=False)
    assert s.shape == (4, 65) and bool((s[:, 1:] >= s[:, :-1]).all())
    inside = ((s >= 0.3) & (s <= 0.4)).float().mean()
    assert float(inside) > 0.9
    flat = sample_pdf(t, torch.zeros(4, 10), 100, randomized=False)  # zero weights: uniform
    np.testing.assert_allclose(flat[0].numpy(), np.linspace(0, 1, 101), atol=2e-3)
    r = sample_pdf(t, torch.rand(4, 10), 32, generator=torch.Generator().manual_seed(0))
    assert float(r.min()) >= 0 and float(r.max()) <= 1


class HalfSpace(RadianceField):
    """Dense (σ = 10) for x < 0, empty elsewhere; records the points each branch sees."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: dict[str, list[int]] = {"density": [], "appearance": []}

    def density(self, p):
        self.seen["density"].append(p.shape[0])
        return (p[:, 0] < 0).float() * 10, p[:, :1]  # the feature: x

    def appearance(self, p, d, h):
        self.seen["appearance"].append(p.shape[0])
        assert h.shape == (p.shape[0], 1) and torch.equal(h[:, 0], p[:, 0])  # h follows its points
        return torch.ones_like(p)


def test_one_query_path_skips_empty_space_and_colours_only_dense_samples():
    near, far = torch.full((5,), 1.0), torch.full((5,), 3.0)
    t = stratified(near, far, 16, generator=torch.Generator().manual_seed(0))
    assert t.shape == (5, 17) and bool((t[:, 1:] >= t[:, :-1]).all()) and float(t.min()) >= 1 and float(t.max()) <= 3
    aabb = torch.tensor([[-3.0] * 3, [3.0] * 3])
    model = RadianceModel(get_preset("fast").replace(occupancy_resolution=16, occupancy_threshold=0.01), aabb)
    field = HalfSpace()
    o = torch.tensor([[-2.0, 0.1, 0.1]]).expand(5, 3)
    d = torch.tensor([[1.0, 0, 0]]).expand(5, 3)
    grid, model.grid = model.grid, None
    sigma, rgb, n_all = model._query(field, o, d, t)
    assert sigma.shape == (5, 16) and rgb.shape == (5, 16, 3) and n_all == 80 and field.seen["density"] == [80]
    dense = int((sigma > 0).sum())
    assert 0 < dense < 80 and field.seen["appearance"] == [dense]  # colour only where there is density
    assert bool((rgb[sigma == 0] == 0).all())
    model.grid = grid
    grid.update(field)
    s2, rgb2, n_skip = model._query(field, o, d, t)
    torch.testing.assert_close(s2, sigma)  # skipping empty cells changes nothing
    torch.testing.assert_close(rgb2, rgb)
    assert n_skip < 80 and field.seen["density"][-1] == n_skip  # and queries fewer points


def test_field_registry_and_unknown_name():
    aabb = torch.tensor([[-1.0] * 3, [1.0] * 3])
    assert set(FIELDS) == {"planes", "hash", "mlp", "sdf"}
    assert isinstance(make_field("planes", aabb, resolution=8), PlanesField)
    assert isinstance(make_field("fast", aabb, resolution=8), PlanesField)  # run folders of 0.1
    with pytest.raises(UnknownMethodError, match="hash, mlp, planes, sdf"):
        make_field("nerfacto", aabb)


def test_rawnerf_loss_reference_and_mask():
    pred = torch.tensor([[0.5, 2.0, 0.1]])
    tgt = torch.tensor([[0.4, 1.0, 0.0]])
    mask = torch.tensor([[1.0, 1.0, 0.0]])
    expect = (((0.5 - 0.4) / (0.5 + 1e-3)) ** 2 + ((1.0 - 1.0) / (1.0 + 1e-3)) ** 2) / 2  # clipped at 1
    assert float(rawnerf_loss(pred, tgt, mask)) == pytest.approx(expect, rel=1e-6)
    p = pred.clone().requires_grad_()
    rawnerf_loss(p, tgt, mask).backward()
    assert float(p.grad[0, 2]) == 0.0 and float(p.grad[0, 1]) == 0.0  # masked, and above white
    from rawfield.radiance import LOSSES, RadianceConfig

    eps = 0.05  # the config's ε reaches the trainer's loss (RadianceConfig.rawnerf_eps)
    expect = ((0.5 - 0.4) / (0.5 + eps)) ** 2 / 2
    got = LOSSES["rawnerf"](pred, tgt, mask, None, RadianceConfig(rawnerf_eps=eps))
    assert float(got) == pytest.approx(expect, rel=1e-6)


def test_srgb_loss_is_the_squared_error_of_the_srgb_values():
    """The ``srgb`` loss: the mean squared difference of the sRGB encodings (IEC 61966-2-1) of the render clipped to
    [0, 1] and the target, over the measured channels — so −10·log10 of it is the PSNR of the sRGB images."""
    from rawfield.radiance.losses import srgb_l2_loss

    def enc(x):
        return 12.92 * x if x <= 0.0031308 else 1.055 * x ** (1 / 2.4) - 0.055

    pred = torch.tensor([[0.5, 2.0, 0.001]])
    tgt = torch.tensor([[0.25, 1.0, 0.3]])
    mask = torch.tensor([[1.0, 1.0, 0.0]])
    expect = ((enc(0.5) - enc(0.25)) ** 2 + 0.0) / 2  # 2.0 clipped to 1 = the target; the third masked
    assert float(srgb_l2_loss(pred, tgt, mask)) == pytest.approx(expect, rel=1e-5)
    p = torch.tensor([[0.001, 0.5, 0.9]], requires_grad=True)
    srgb_l2_loss(p, torch.zeros(1, 3)).backward()
    slope = [2 * 12.92 * 12.92 * 0.001 / 3] + [2 * enc(v) * (1.055 / 2.4) * v ** (1 / 2.4 - 1) / 3 for v in (0.5, 0.9)]
    np.testing.assert_allclose(p.grad[0].numpy(), slope, rtol=1e-4)


def test_encodings_and_fields_shapes(rng):
    x = torch.from_numpy(rng.uniform(-1, 1, (50, 3))).float()
    assert PositionalEncoding(3, 4)(x).shape == (50, 27)
    assert FourierFeatures(3, 16, sigma=5.0)(x).shape == (50, 32)
    assert HashGrid(levels=4, features=2, log2_size=10, base=4, finest=32)(x).shape == (50, 8)
    assert PlaneLineGrid(16, 4)(x).shape == (50, 12)
    aabb = torch.tensor([[-1.0] * 3, [1.0] * 3])
    for f in (PlanesField(aabb, resolution=16), HashField(aabb, resolution=16), NeRFMLP(aabb, depth=4, width=32)):
        dirs = torch.nn.functional.normalize(x, dim=-1)
        with torch.no_grad():
            s, c = f(x, dirs)
            s2, h = f.density(x)
            c2 = f.appearance(x[:7], dirs[:7], None if h is None else h[:7])  # a subset, as renderers ask
        assert s.shape == (50,) and c.shape == (50, 3) and float(s.min()) >= 0 and float(c.min()) > 0
        torch.testing.assert_close(s2, s)
        torch.testing.assert_close(c2, c[:7])


def test_plane_line_resample_keeps_the_function():
    g = PlaneLineGrid(16, 4)
    x = torch.rand(200, 3) * 2 - 1
    before = g(x).detach()
    g.resample(16)  # same grid: exact
    torch.testing.assert_close(g(x).detach(), before, atol=1e-6, rtol=0)
    lo, hi = torch.tensor([-0.5, 0.0, -1.0]), torch.tensor([0.5, 1.0, 0.0])
    inner = g(lo + (x + 1) / 2 * (hi - lo)).detach()
    g.resample(120, lo, hi)  # a sub-box, finer: the same features (up to re-interpolation at old nodes)
    assert g.resolution == 120
    assert float((g(x).detach() - inner).abs().mean()) < 0.01 * float(inner.abs().mean())


def _cam(**kw):
    c2w = np.concatenate([np.eye(3), [[0.0], [0.0], [-2.0]]], 1)
    return Camera(8, 6, 10.0, 10.0, 4.0, 3.0, c2w, **kw)


def test_pixel_rays_thin_lens_and_bayer_masks():
    cam = _cam(cfa="GRBG")
    ys, xs = torch.tensor([3, 0]), torch.tensor([4, 0])
    o, d = pixel_rays(cam, ys, xs)
    np.testing.assert_allclose(d[0].numpy(), [0.05 / math.sqrt(1.005), 0.05 / math.sqrt(1.005), 1 / math.sqrt(1.005)],
                               rtol=1e-5)
    o2, d2 = thin_lens(cam, o, d, 0.0, 2.0, torch.zeros(2, 2))
    assert o2 is o and d2 is d  # aperture 0 is the pinhole path
    o3, d3 = thin_lens(cam, o, d, 0.1, 2.0, torch.tensor([[1.0, 0.0], [0.0, -1.0]]))
    p_pin = o + d * (2.0 / d[:, 2:3])
    p_lens = o3 + d3 * (2.0 / d3[:, 2:3])
    torch.testing.assert_close(p_lens, p_pin, atol=1e-5, rtol=0)  # every lens ray meets the focus plane point
    np.testing.assert_allclose(bayer_mask(cam, ys, xs).numpy(), [[0, 0, 1], [0, 1, 0]])  # GRBG: (3,4) is B
    np.testing.assert_allclose(bayer_mask(cam, torch.tensor([0]), torch.tensor([1])).numpy(), [[1, 0, 0]])
    disc = concentric_disc(64)
    assert float(disc.norm(dim=-1).max()) <= 1.0 + 1e-6 and abs(float(disc.mean(0).norm())) < 0.1


def test_distortion_round_trip():
    cam = _cam(distortion=(0.1, -0.02, 0.001, 0.002))
    _, d = pixel_rays(cam, torch.tensor([0, 5]), torch.tensor([0, 7]))
    x, y = d[:, 0] / d[:, 2], d[:, 1] / d[:, 2]
    r2 = x * x + y * y
    k1, k2, p1, p2 = cam.distortion
    xd = x * (1 + k1 * r2 + k2 * r2 * r2) + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    u = xd * cam.fx + cam.cx - 0.5
    np.testing.assert_allclose(u.numpy(), [0.0, 7.0], atol=1e-3)


def test_hash_grid_takes_points_on_the_far_faces():
    """u = 1 exactly (the box's far faces, e.g. an occupancy cell's jittered point rounding up) used to
    index past a dense level's (r + 1)³ table (an IndexError on the contracted cube's faces when the table
    is full: r = 15, 16³ = 2¹² entries); it must give the last corner's features, continuously."""
    torch.manual_seed(0)
    grid = HashGrid(levels=2, features=2, log2_size=12, base=15, finest=15)
    with torch.no_grad():
        grid.table.normal_()
    edge = torch.tensor([[1.0, 1.0, 1.0], [1.0, -0.3, 0.2], [-1.0, -1.0, -1.0]])
    near = edge - 1e-6 * torch.sign(edge)
    out, out_near = grid(edge), grid(near)
    assert out.shape == (3, 4) and torch.isfinite(out).all()
    assert torch.allclose(out, out_near, atol=1e-3)


def test_distortion_loss_equals_the_pairwise_sum_and_favours_one_interval():
    from rawfield.radiance.losses import distortion_loss

    g = torch.Generator().manual_seed(0)
    s = torch.sort(torch.rand(5, 17, generator=g, dtype=torch.float64), -1).values
    w = torch.rand(5, 16, generator=g, dtype=torch.float64)
    w = w / w.sum(-1, keepdim=True) * 0.9
    mid = 0.5 * (s[:, 1:] + s[:, :-1])
    brute = (w[:, :, None] * w[:, None, :] * (mid[:, :, None] - mid[:, None, :]).abs()).sum((1, 2))
    brute = brute + (w**2 * (s[:, 1:] - s[:, :-1])).sum(-1) / 3
    assert torch.allclose(distortion_loss(w, s), brute.mean())
    even = torch.linspace(0, 1, 17, dtype=torch.float64)[None]
    spread = torch.full((1, 16), 1 / 16, dtype=torch.float64)
    peak = torch.zeros(1, 16, dtype=torch.float64)
    peak[0, 7] = 1.0
    assert distortion_loss(peak, even) < distortion_loss(spread, even) / 4


def test_ray_s_inverts_both_samplers():
    for contract in (False, True):
        cfg = get_preset("unbounded" if contract else "fast")
        model = RadianceModel(cfg, torch.tensor([[-1.0] * 3, [1.0] * 3]))
        o = torch.tensor([[0.0, 0.0, -3.0], [0.2, 0.1, -2.5]])
        d = torch.nn.functional.normalize(torch.tensor([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]]), dim=-1)
        t = model.ray_t(o, d, 32)
        s = model.ray_s(t, o, d)
        assert torch.allclose(s, torch.linspace(0, 1, 33).expand_as(s), atol=1e-4), contract
