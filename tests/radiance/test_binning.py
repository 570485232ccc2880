"""Bayer 2×2 binning keeps R, G and B registered: rays of a binned mosaic pass through each channel's
true site (the centroid of its four source pixels), checked against an analytic point-light scene."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from rawfield.capture.burst import bin2x2
from rawfield.radiance.cameras import Camera, bayer_mask, pixel_rays
from rawfield.radiance.dataset import camera_from_pose

SIZE, F = 32, 40.0  # full-res mosaic side and focal length (px)
COLOUR = (0.8, 1.0, 0.5)  # the light's R, G, B (a coloured light: centroids must not depend on it)


def _full_cam(cfa: str | None) -> Camera:
    return Camera(SIZE, SIZE, F, F, 15.8, 16.3, np.concatenate([np.eye(3), np.zeros((3, 1))], 1), cfa=cfa)


def _grid(cam: Camera) -> tuple[torch.Tensor, torch.Tensor]:
    ys, xs = torch.meshgrid(torch.arange(cam.height), torch.arange(cam.width), indexing="ij")
    return ys.reshape(-1), xs.reshape(-1)


def _image_plane(full: Camera, d: torch.Tensor) -> torch.Tensor:
    """Full-res pixel coordinates ``(R, 2)`` (x, y) where unit directions ``d (R, 3)`` meet the image plane."""
    d = d.double()
    return torch.stack([full.fx * d[:, 0] / d[:, 2] + full.cx, full.fy * d[:, 1] / d[:, 2] + full.cy], -1)


def _spot_mosaic(full: Camera, point: np.ndarray, sigma: float) -> tuple[torch.Tensor, np.ndarray]:
    """``(1, H, W)`` full-res mosaic of a Gaussian point light (radius ``sigma`` full-res px) at
    ``point`` (camera frame), sampled at pixel centres through :func:`pixel_rays`, and the light's
    projection ``(2,)`` (full-res px)."""
    spot = np.array([full.fx * point[0] / point[2] + full.cx, full.fy * point[1] / point[2] + full.cy])
    ys, xs = _grid(full)
    _, d = pixel_rays(full, ys, xs)
    r2 = ((_image_plane(full, d) - torch.from_numpy(spot)) ** 2).sum(-1)
    value = torch.exp(-r2 / (2 * sigma**2)) * (bayer_mask(full, ys, xs).double() @ torch.tensor(COLOUR).double())
    return value.reshape(1, full.height, full.width), spot


def _centroid_errors(cfa: str, point: np.ndarray, cfa_sites: bool, sigma: float) -> dict[str, np.ndarray]:
    """Per channel, the binned mosaic's intensity-weighted centroid over its rays' image-plane hits
    minus the true spot, ``(2,)`` (x, y) in binned px."""
    full = _full_cam(cfa)
    mosaic, spot = _spot_mosaic(full, point, sigma)
    binned_img = bin2x2(mosaic, cfa)[0].reshape(-1)
    binned = Camera(SIZE // 2, SIZE // 2, F / 2, F / 2, full.cx / 2, full.cy / 2, full.c2w, cfa=cfa, binning=2)
    assert tuple(bin2x2(mosaic, cfa).shape[1:]) == (binned.height, binned.width)
    ys, xs = _grid(binned)
    _, d = pixel_rays(binned, ys, xs, cfa_sites=cfa_sites)
    hits = _image_plane(full, d)
    mask = bayer_mask(binned, ys, xs).double()
    out = {}
    for c, name in enumerate("RGB"):
        w = binned_img * mask[:, c]
        centroid = (w[:, None] * hits).sum(0) / w.sum()
        out[name] = (centroid.numpy() - spot) / 2  # full-res px → binned px
    return out


POINTS = [np.array([0.0123, -0.0271, 1.0]), np.array([0.31, 0.17, 5.0]), np.array([-0.0509, 0.0388, 1.2])]


@pytest.mark.parametrize("cfa", ["RGGB", "GBRG"])
@pytest.mark.parametrize("point", POINTS, ids=["p0", "p1", "p2"])
def test_binned_channels_register_on_the_spot(cfa: str, point: np.ndarray):
    # sigma 2 full-res px: at 1.5 each channel's 4-px lattice aliases the spot and the centroid alone
    # wanders by up to 0.09 binned px with the spot's phase (zero on average: next test)
    good = _centroid_errors(cfa, point, True, sigma=2.0)
    old = _centroid_errors(cfa, point, False, sigma=2.0)
    print(cfa, point, {k: np.round(v, 4).tolist() for k, v in good.items()},
          "centre rays:", {k: np.round(v, 4).tolist() for k, v in old.items()})
    for name in "RGB":
        assert np.linalg.norm(good[name]) < 0.05, (name, good[name])
    for name in "RB":  # pixel-centre rays: R and B off by ¼ binned px on both axes
        assert np.abs(old[name]).min() >= 0.2, (name, old[name])


@pytest.mark.parametrize("cfa", ["RGGB", "GBRG"])
def test_binned_channels_unbiased_over_spot_phases(cfa: str):
    """A sharper spot (sigma 1.5 full-res px) on a 4×4 grid of positions spanning one CFA period."""
    full = _full_cam(cfa)
    offsets = [i + 0.5 - 2 for i in range(4)]  # full-res px around the image centre
    points = [np.array([(16 + du - full.cx) / F, (16 + dv - full.cy) / F, 1.0]) for du in offsets for dv in offsets]
    for cfa_sites in (True, False):
        errs = [_centroid_errors(cfa, p, cfa_sites, sigma=1.5) for p in points]
        mean = {k: np.mean([e[k] for e in errs], 0) for k in "RGB"}
        print(cfa, "cfa_sites" if cfa_sites else "centre rays", {k: np.round(v, 4).tolist() for k, v in mean.items()})
        if cfa_sites:
            for name in "RGB":
                assert np.linalg.norm(mean[name]) < 0.01, (name, mean[name])
        else:
            for name in "RB":
                assert np.abs(np.abs(mean[name]) - 0.25).max() < 0.01, (name, mean[name])


def test_cfa_sites_offsets_and_no_ops():
    c2w = np.concatenate([np.eye(3), np.zeros((3, 1))], 1)
    ys, xs = torch.tensor([0, 0, 1, 1, 6]), torch.tensor([0, 1, 0, 1, 3])
    binned = Camera(8, 8, 5.0, 5.0, 4.0, 4.0, c2w, cfa="RGGB", binning=2)
    _, d = pixel_rays(binned, ys, xs, cfa_sites=True)
    site = torch.stack([d[:, 0] / d[:, 2] * 5.0 + 4.0, d[:, 1] / d[:, 2] * 5.0 + 4.0], -1)
    expect = torch.tensor([[0.75, 0.75], [1.25, 0.75], [0.75, 1.25], [1.25, 1.25], [3.25, 6.75]])
    torch.testing.assert_close(site.double(), expect.double(), atol=1e-5, rtol=0)
    for cam in (Camera(8, 8, 5.0, 5.0, 4.0, 4.0, c2w, cfa="RGGB"),  # binning 1
                Camera(8, 8, 5.0, 5.0, 4.0, 4.0, c2w, cfa=None, binning=2)):  # LinearRaw
        torch.testing.assert_close(pixel_rays(cam, ys, xs, cfa_sites=True), pixel_rays(cam, ys, xs))
    render = binned.scaled(2.0)
    assert render.binning == 1 and render.cfa == "RGGB" and render.fx == 10.0
    assert binned.scaled(1.0).binning == 1


def test_binning_reaches_the_camera_from_poses():
    c = {"width": 8, "height": 6, "fx": 5.0, "fy": 5.0, "cx": 4.0, "cy": 3.0, "c2w": np.eye(4)[:3].tolist()}
    assert Camera.from_dict(c).binning == 1
    assert Camera.from_dict(c, cfa="RGGB", binning=2).binning == 2
    poses = SimpleNamespace(camera=lambda i, w, h: dict(c, width=w, height=h))
    frame = SimpleNamespace(width=8, height=6, cfa="GBRG", gain=0.5)
    cam = camera_from_pose(poses, 0, frame, binning=2)
    assert (cam.binning, cam.cfa, cam.gain) == (2, "GBRG", 0.5)
    assert camera_from_pose(poses, 0, frame).binning == 1


def test_binned_intrinsics_are_halved_exactly_when_the_crop_is_not_a_rescale():
    """A 30×22 mosaic bins to 14×10 (cropped to 28×20 first): the intrinsics halve (fx 20 → 10,
    cx 15.3 → 7.65), they are not rescaled to the cropped size (14/30 would give fx 9.33)."""
    from rawfield.capture.burst import Frame
    from rawfield.capture.metadata import CameraMetadata
    from rawfield.capture.poses import Poses

    poses = Poses(["a"], np.eye(4)[None, :3], np.array([[30, 22]]), np.array([[20.0, 21.0, 15.3, 11.1]]),
                  np.zeros((1, 4)))
    frame = Frame(Path("a.dng"), 14, 10, "RGGB", CameraMetadata(), 1.0, (30, 22))
    cam = camera_from_pose(poses, 0, frame, binning=2)
    assert (cam.width, cam.height) == (14, 10)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == pytest.approx((10.0, 10.5, 7.65, 5.55))
