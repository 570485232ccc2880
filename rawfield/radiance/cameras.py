"""Cameras and rays (OpenCV convention: x right, y down, z forward; camera-to-world ``c2w (3, 4)``).

Pinhole intrinsics ``fx, fy, cx, cy`` (pixels; pixel centres at integer + 0.5), optional
radial-tangential distortion ``(k1, k2, p1, p2)`` (Brown–Conrady, as OpenCV), and the thin lens
for refocus: rays start on a disc of ``aperture_radius`` (scene units) on the lens plane and pass
through the point the pinhole ray reaches at ``focus_distance`` along the optical axis
(Pharr et al., *PBRT* §6.2.3). Each ray carries its pixel's Bayer channel mask ``(3,)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rawfield.isp.cfa import cfa_masks


@dataclass
class Camera:
    """One view. ``c2w (3, 4)`` OpenCV camera-to-world; ``cfa`` None for LinearRaw (all channels)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    c2w: np.ndarray
    distortion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    cfa: str | None = None
    gain: float = 1.0
    """Linear exposure of this view relative to the reference frame (1 for the reference)."""
    binning: int = 1
    """1, or 2 for a mosaic binned by :func:`rawfield.capture.burst.bin2x2` (intrinsics already halved)."""

    @classmethod
    def from_dict(cls, c: dict, *, cfa: str | None = None, gain: float = 1.0, binning: int = 1) -> Camera:
        """From a camera dict (``width height fx fy cx cy c2w distortion``, as
        :meth:`rawfield.capture.poses.Poses.camera` returns)."""
        return cls(int(c["width"]), int(c["height"]), float(c["fx"]), float(c["fy"]), float(c["cx"]), float(c["cy"]),
                   np.asarray(c["c2w"], dtype=np.float64), tuple(c.get("distortion", (0.0,) * 4)), cfa, gain,
                   int(binning))

    def scaled(self, s: float) -> Camera:
        """The same view at ``s`` times the resolution (intrinsics scaled; ``binning`` 1: a rescaled
        render camera is not a binned mosaic)."""
        return Camera(max(1, round(self.width * s)), max(1, round(self.height * s)), self.fx * s, self.fy * s,
                      self.cx * s, self.cy * s, self.c2w, self.distortion, self.cfa, self.gain, 1)


def _undistort(xd: torch.Tensor, yd: torch.Tensor, dist, iterations: int = 10) -> tuple[torch.Tensor, torch.Tensor]:
    k1, k2, p1, p2 = dist
    x, y = xd.clone(), yd.clone()
    for _ in range(iterations):  # fixed-point inverse of the Brown–Conrady model
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x, y = (xd - dx) / radial, (yd - dy) / radial
    return x, y


def pixel_rays(cam: Camera, ys: torch.Tensor, xs: torch.Tensor, *,
               cfa_sites: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """World-space origins and unit directions ``(R, 3)`` float32 through pixels ``(ys, xs)``
    (integer ``(R,)``) of ``cam``, on the device of ``ys`` (computed in float64 on the CPU: MPS has
    no float64). Rays pass through pixel centres (``+ 0.5`` px), except with ``cfa_sites`` on a
    binned mosaic (``cam.binning == 2``, ``cam.cfa`` set): there each ray passes through the centroid
    of its four source pixels, ``x + 0.5 + (0.25 - 0.5 (x % 2))`` binned px, likewise ``y``
    (:func:`~rawfield.capture.burst.bin2x2` averages full-res centres ``4k + p + 0.5`` and
    ``4k + p + 2.5`` for phase ``p``: mean ``4k + p + 1.5`` full = ``2k + p/2 + 0.75`` binned)."""
    device = ys.device
    xs, ys = xs.cpu().to(torch.float64), ys.cpu().to(torch.float64)
    px, py = xs + 0.5, ys + 0.5
    if cfa_sites and cam.cfa is not None and cam.binning == 2:
        px = px + (0.25 - 0.5 * torch.remainder(torch.floor(xs), 2))
        py = py + (0.25 - 0.5 * torch.remainder(torch.floor(ys), 2))
    u = (px - cam.cx) / cam.fx
    v = (py - cam.cy) / cam.fy
    if any(cam.distortion):
        u, v = _undistort(u, v, cam.distortion)
    d_cam = torch.stack([u, v, torch.ones_like(u)], -1)
    rot = torch.as_tensor(cam.c2w[:, :3], dtype=torch.float64, device=d_cam.device)
    d = d_cam @ rot.T
    o = torch.as_tensor(cam.c2w[:, 3], dtype=torch.float64, device=d_cam.device).expand_as(d)
    return o.float().to(device), (d / d.norm(dim=-1, keepdim=True)).float().to(device)


def thin_lens(cam: Camera, origins: torch.Tensor, dirs: torch.Tensor, aperture_radius: float,
              focus_distance: float, lens_uv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Thin-lens rays for points ``lens_uv (R, 2)`` on the unit disc; aperture 0 returns the input."""
    if aperture_radius == 0.0:
        return origins, dirs
    rot = torch.as_tensor(cam.c2w[:, :3], dtype=dirs.dtype, device=dirs.device)
    forward = rot[:, 2]
    t_focus = focus_distance / (dirs @ forward).clamp_min(1e-6)
    focus_pts = origins + dirs * t_focus[:, None]
    offset = aperture_radius * (lens_uv[:, :1] * rot[:, 0] + lens_uv[:, 1:2] * rot[:, 1])
    o = origins + offset
    d = focus_pts - o
    return o, d / d.norm(dim=-1, keepdim=True)


def concentric_disc(n: int, generator: torch.Generator | None = None, randomized: bool = True,
                    device: torch.device | str | None = None) -> torch.Tensor:
    """``n`` points on the unit disc ``(n, 2)`` (Shirley–Chiu concentric mapping of stratified samples),
    on ``device`` (default: the generator's, else CPU)."""
    device = device or (generator.device if generator is not None else "cpu")
    side = int(np.ceil(np.sqrt(n)))
    ar = torch.arange(side, device=device)
    g = torch.stack(torch.meshgrid(ar, ar, indexing="ij"), -1).reshape(-1, 2).float()
    if randomized:
        j = torch.rand(g.shape, generator=generator, device=device)
    else:
        j = torch.full(g.shape, 0.5, device=device)
    s = ((g + j) / side * 2 - 1)[:n]
    a, b = s[:, 0], s[:, 1]
    use_a = a.abs() > b.abs()
    r = torch.where(use_a, a, b)
    phi = torch.where(use_a, (np.pi / 4) * b / torch.where(a == 0, 1.0, a),
                      np.pi / 2 - (np.pi / 4) * a / torch.where(b == 0, 1.0, b))
    return torch.stack([r * torch.cos(phi), r * torch.sin(phi)], -1)


def bayer_mask(cam: Camera, ys: torch.Tensor, xs: torch.Tensor) -> torch.Tensor:
    """``(R, 3)`` 0/1 mask of the measured channel at each pixel (all ones without a CFA)."""
    if cam.cfa is None:
        return torch.ones(ys.shape[0], 3, device=ys.device)
    m = cfa_masks(cam.cfa, 2, 2, device=ys.device)
    return m[:, ys % 2, xs % 2].T
