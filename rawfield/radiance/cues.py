"""Geometric cues for surface fields: depth along rays, and MonoSDF's scale-and-shift-invariant loss.

MonoSDF (Yu et al. 2022, "Exploring monocular geometric cues for neural implicit surface
reconstruction", eq. 8–9) supervises the rendered depth with a monocular depth estimate known only
up to scale and shift: per batch, the cue is aligned to the render by least squares,
``(w, q) = argmin Σ (w·c + q − d)²``, then ``L = mean((w·c + q − d)²)``. No pretrained network can
be fetched here, so the built-in cue is the capture's own sparse structure (SfM points seen from
the training cameras, :meth:`DepthCues.from_points`), which is metric: on an SDF field its points
supervise the distance itself, ``|sdf(o + d·depth)|`` (Geo-NeuS, Fu et al. 2022, "Geometry-consistent
neural implicit surfaces learning": unbiased at any β, where a soft surface's rendered depth is not), on
other fields the rendered depth by a squared error in inverse depth relative to the cue, ``(cue / d − 1)²``
(sparse SfM depth as supervision: DS-NeRF, Deng et al. 2022, "Depth-supervised NeRF: fewer views and faster
training for free"; in inverse depth because a contracted field's depth runs to 1000× the scene box, where a
squared error in distance starts at ~1e5 and swamps the colour loss: on beer it made the held-out views worse,
8.60 against 15.54 dB, where this form raised them to 16.65 — README), and (``RadianceConfig.depth_loss``
``termination``, the default) the ray-termination distribution, as DS-NeRF supervises it: the expected squared
distance of each ray's termination from its cue in normalised ray distance (:meth:`DepthCues.termination_loss`),
which still pulls a weight that lies far behind the cue, where the inverse form's gradient has vanished;
:meth:`DepthCues.from_depth_maps` takes a user's monocular depth maps, which get the invariant loss.

A cue set is just rays and depths — origins and unit directions ``(C, 3)``, depth ``(C,)`` (distance
along the ray, world units), weight ``(C,)`` — handed to :class:`~rawfield.radiance.train.Trainer`
as ``cues=``; its ``point_weight`` (metric cues on an SDF field, which the trainer then renders with NeuS's
unbiased opacity), ``depth_weight`` (rendered-depth terms) and ``depth_batch`` settings weigh and size the term.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rawfield.errors import InvalidInputError
from rawfield.radiance.cameras import Camera, pixel_rays


@dataclass
class DepthCues:
    """Depth along rays: ``origins``, ``dirs`` (unit) ``(C, 3)``, ``depth`` and ``weight`` ``(C,)``;
    ``metric`` True when the depths are in the scene's units (SfM points: a plain squared error),
    False when known only up to scale and shift (monocular networks: MonoSDF's invariant loss)."""

    origins: torch.Tensor
    dirs: torch.Tensor
    depth: torch.Tensor
    weight: torch.Tensor
    metric: bool = False

    def __post_init__(self) -> None:
        n = self.depth.shape[0]
        if n == 0:
            raise InvalidInputError("no depth cues", hint="give at least one ray with a finite depth")
        for name in ("origins", "dirs", "weight"):
            if getattr(self, name).shape[0] != n:
                raise InvalidInputError(f"depth cues: {name} has {getattr(self, name).shape[0]} rows, depth {n}")
        if not bool(torch.isfinite(self.depth).all()) or bool((self.depth <= 0).any()):
            raise InvalidInputError("depth cues must be finite and positive")

    def __len__(self) -> int:
        return int(self.depth.shape[0])

    def to(self, device: torch.device | str) -> DepthCues:
        return DepthCues(*(t.to(device) for t in (self.origins, self.dirs, self.depth, self.weight)), self.metric)

    def loss(self, pred: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """The cue loss of rendered depths ``pred (B,)`` (> 0: a render's depth is at least its near
        bound) for the cue rays ``idx``: metric cues, the weighted mean of ``(cue / pred − 1)²`` (the
        inverse-depth error relative to the cue: scale-free, at most 1 where the render's weight lies
        far beyond the cue); relative cues, :func:`ssi_depth_loss`."""
        cue, w = self.depth[idx], self.weight[idx]
        if self.metric:
            return (w * (cue / pred.clamp_min(1e-6) - 1.0) ** 2).sum() / w.sum().clamp_min(1e-12)
        return ssi_depth_loss(pred, cue, w)

    def termination_loss(self, weights: torch.Tensor, s: torch.Tensor, s_cue: torch.Tensor,
                         idx: torch.Tensor) -> torch.Tensor:
        """Metric cues on the ray-termination distribution (DS-NeRF's idea: supervise where each ray ends,
        not only its mean) for the cue rays ``idx``: ``weights (B, N)`` of the intervals with endpoints
        ``s (B, N+1)`` in normalised ray distance ([0, 1]: mip-NeRF 360's s-space, so the contracted far
        region is bounded), the cue at ``s_cue (B,)``. Per ray, the expected squared distance of the
        termination from the cue, each interval's weight spread uniformly over it, the mass left over
        ending at the far end (``s = 1``, the background):
        ``Σ_i w_i ((m_i − s_cue)² + Δ_i² / 12) + (1 − Σ_i w_i)(1 − s_cue)²``, in [0, 1], 0 only for all the
        weight at the cue; the weighted mean over the rays. Every weight gets a gradient of its own
        squared distance, however far it lies (the inverse-depth form's vanishes there)."""
        w = self.weight[idx]
        mid, width = 0.5 * (s[..., 1:] + s[..., :-1]), s[..., 1:] - s[..., :-1]
        sc = s_cue[:, None]
        per = (weights * ((mid - sc) ** 2 + width**2 / 12)).sum(-1)
        per = per + (1.0 - weights.sum(-1)).clamp_min(0.0) * (1.0 - s_cue) ** 2
        return (w * per).sum() / w.sum().clamp_min(1e-12)

    @classmethod
    def from_depth_maps(cls, cameras: list[Camera], depths: list[torch.Tensor], *, stride: int = 4,
                        kind: str = "distance", weight: float = 1.0, metric: bool = False) -> DepthCues:
        """Cues from per-view depth maps ``(H, W)`` (inf/NaN/≤0: no cue), every ``stride``-th pixel:
        ``kind`` ``distance`` (along the ray) or ``z`` (along the optical axis, as most monocular
        networks and COLMAP's depth maps give it); ``metric`` False (default) for a monocular
        network's relative depth, True for depths in scene units."""
        if kind not in ("distance", "z"):
            raise InvalidInputError(f"depth kind {kind!r}", hint="distance or z")
        parts = []
        for cam, d in zip(cameras, depths, strict=True):
            d = torch.as_tensor(d, dtype=torch.float32)
            if tuple(d.shape) != (cam.height, cam.width):
                raise InvalidInputError(f"a depth map of {tuple(d.shape)} for a {cam.height}×{cam.width} camera")
            ys, xs = torch.meshgrid(torch.arange(0, cam.height, stride), torch.arange(0, cam.width, stride),
                                    indexing="ij")
            ys, xs = ys.reshape(-1), xs.reshape(-1)
            v = d[ys, xs]
            ok = torch.isfinite(v) & (v > 0)
            o, r = pixel_rays(cam, ys[ok], xs[ok])
            v = v[ok]
            if kind == "z":  # distance = z / cos(angle to the optical axis)
                axis = torch.as_tensor(cam.c2w[:, 2], dtype=r.dtype)
                v = v / (r @ axis).clamp_min(1e-6)
            parts.append((o, r, v))
        o, r, v = (torch.cat(t) for t in zip(*parts, strict=True))
        return cls(o, r, v, torch.full_like(v, weight), metric)

    @classmethod
    def from_points(cls, cameras: list[Camera], points: np.ndarray, *, cell: int = 4, tolerance: float = 0.03,
                    weight: float = 1.0) -> DepthCues:
        """Sparse metric cues from scene points ``(M, 3)`` (e.g. the SfM points of the poses): each
        point, projected into each camera where it lies in front and inside the image, becomes a ray
        from the camera centre through it. Occluded points are dropped by a z-buffer on ``cell``-px
        cells: a point farther than ``(1 + tolerance)`` × the nearest one in its cell is hidden."""
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        parts = []
        for cam in cameras:
            rot, centre = np.asarray(cam.c2w[:, :3]), np.asarray(cam.c2w[:, 3])
            pc = (pts - centre) @ rot  # camera coordinates (OpenCV: z forward)
            z = pc[:, 2]
            front = z > 1e-6
            u = cam.fx * pc[:, 0] / np.where(front, z, 1) + cam.cx
            v = cam.fy * pc[:, 1] / np.where(front, z, 1) + cam.cy
            ok = front & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
            if not ok.any():
                continue
            dist = np.linalg.norm(pts - centre, axis=1)
            key = (v[ok] // cell).astype(np.int64) * (cam.width // cell + 1) + (u[ok] // cell).astype(np.int64)
            nearest = np.full(key.max() + 1, np.inf)
            np.minimum.at(nearest, key, dist[ok])
            vis = dist[ok] <= nearest[key] * (1 + tolerance)
            p, dd = pts[ok][vis], dist[ok][vis]
            dirs = (p - centre) / dd[:, None]
            parts.append((np.repeat(centre[None], len(p), 0), dirs, dd))
        if not parts:
            raise InvalidInputError("no scene point projects into any camera", hint="check the poses and points")
        o, r, d = (torch.as_tensor(np.concatenate(t), dtype=torch.float32) for t in zip(*parts, strict=True))
        return cls(o, r, d, torch.full_like(d, weight), metric=True)


def ssi_depth_loss(pred: torch.Tensor, cue: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
    """MonoSDF's scale-and-shift-invariant depth loss (module doc): ``pred`` rendered depth and
    ``cue`` ``(C,)``; the alignment ``(w, q)`` is solved in closed form and not differentiated."""
    w_ = torch.ones_like(cue) if weight is None else weight
    with torch.no_grad():
        a = torch.stack([cue, torch.ones_like(cue)], -1) * w_.sqrt()[:, None]
        b = pred.detach() * w_.sqrt()
        sol = torch.linalg.lstsq(a.double(), b[:, None].double()).solution[:, 0].to(cue.dtype)
    aligned = sol[0] * cue + sol[1]
    return (w_ * (aligned - pred) ** 2).sum() / w_.sum().clamp_min(1e-12)
