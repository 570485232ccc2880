"""Samplers along rays, taking the field as a callable (inversion of control, as in nerfacc).

``t`` are interval endpoints ``(..., N+1)``; ``w`` weights ``(..., N)`` (see :mod:`.volrend`).
Fields follow the protocol of :mod:`.fields` (``density(pts) -> (sigma, h)``); the one query path
that evaluates them at samples is the model's renderer (:mod:`rawfield.radiance.renderers`).
"""

from __future__ import annotations

import torch
from torch import nn


def stratified(near: torch.Tensor, far: torch.Tensor, n: int, *, randomized: bool = True,
               generator: torch.Generator | None = None, u: torch.Tensor | None = None) -> torch.Tensor:
    """``n`` intervals between ``near`` and ``far`` (shape ``(...)``) → endpoints ``(..., n+1)``,
    jittered within each stratum when ``randomized`` (Mildenhall 2020 eq. 2); ``u (..., n+1)``:
    the uniform randoms to use (default drawn from ``generator``)."""
    u = torch.linspace(0.0, 1.0, n + 1, device=near.device, dtype=near.dtype)
    t = near[..., None] + (far - near)[..., None] * u
    if randomized:
        mid = 0.5 * (t[..., 1:] + t[..., :-1])
        lo = torch.cat([t[..., :1], mid], -1)
        hi = torch.cat([mid, t[..., -1:]], -1)
        r = torch.rand(t.shape, generator=generator, device=t.device, dtype=t.dtype) if u is None else u.to(t)
        t = lo + (hi - lo) * r
        t = torch.sort(t, dim=-1).values
    return t


def sample_pdf(t: torch.Tensor, w: torch.Tensor, n: int, *, randomized: bool = True,
               generator: torch.Generator | None = None, eps: float = 1e-5) -> torch.Tensor:
    """Inverse-CDF resampling: ``n + 1`` new endpoints distributed like the piecewise-constant
    density ``w`` on the intervals ``t`` (Mildenhall 2020 §5.2, treating coarse weights as a
    distribution). Returns sorted endpoints ``(..., n+1)`` inside ``[t_0, t_N]``."""
    w = w.detach().clamp_min(0) + eps  # a ray with all-zero weights resamples uniformly
    pdf = w / w.sum(-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[..., :1]), torch.cumsum(pdf, -1)], -1).clamp(max=1.0)
    cdf[..., -1] = 1.0
    if randomized:
        u = (torch.arange(n + 1, device=t.device, dtype=t.dtype) + torch.rand(
            (*t.shape[:-1], n + 1), generator=generator, device=t.device, dtype=t.dtype)) / (n + 1)
    else:
        u = torch.linspace(0.0, 1.0, n + 1, device=t.device, dtype=t.dtype).expand(*t.shape[:-1], n + 1)
    u = u.contiguous().clamp(0.0, 1.0)
    idx = torch.searchsorted(cdf.contiguous(), u, right=True).clamp(1, t.shape[-1] - 1)
    c0, c1 = cdf.gather(-1, idx - 1), cdf.gather(-1, idx)
    t0, t1 = t.gather(-1, idx - 1), t.gather(-1, idx)
    frac = ((u - c0) / (c1 - c0).clamp_min(1e-12)).clamp(0, 1)
    return torch.sort(t0 + frac * (t1 - t0), dim=-1).values.detach()


class OccupancyGrid(nn.Module):
    """A coarse boolean grid over the scene box marking where the density exceeds ``threshold``
    (updated every few steps from the field); samples in empty cells get zero density without
    querying the field (empty-space skipping, as in instant-ngp / nerfacc). Its state (``aabb``,
    ``density``, ``occupied``) is buffers: it moves with ``.to(device)`` and lives in checkpoints."""

    def __init__(self, aabb: torch.Tensor, resolution: int = 64, threshold: float = 0.01) -> None:
        super().__init__()
        self.resolution = resolution
        self.threshold = threshold
        self.register_buffer("aabb", aabb.float().clone())
        self.register_buffer("occupied", torch.ones((resolution,) * 3, dtype=torch.bool, device=aabb.device))
        self.register_buffer("density", torch.zeros((resolution,) * 3, device=aabb.device))

    def _cells(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        lo, hi = self.aabb[0].to(pts), self.aabb[1].to(pts)
        u = (pts - lo) / (hi - lo)
        inside = ((u >= 0) & (u < 1)).all(-1)
        idx = (u.clamp(0, 1 - 1e-6) * self.resolution).long()
        return idx, inside

    @torch.no_grad()
    def update(self, field, decay: float = 0.95, generator: torch.Generator | None = None) -> None:
        r, dev = self.resolution, self.density.device
        ar = torch.arange(r, device=dev)
        g = torch.stack(torch.meshgrid(ar, ar, ar, indexing="ij"), -1).reshape(-1, 3).float()
        jitter = torch.rand(g.shape, generator=generator, device=dev)
        lo, hi = self.aabb
        pts = lo + (g + jitter) / r * (hi - lo)
        sigma = field.density(pts)[0]
        self.density.copy_(torch.maximum(self.density * decay, sigma.reshape((r,) * 3).float()))
        self.occupied.copy_(self.density > torch.clamp(self.density.mean(), max=self.threshold))  # no host sync

    def mask(self, pts: torch.Tensor) -> torch.Tensor:
        idx, inside = self._cells(pts)
        occ = self.occupied[idx[..., 0], idx[..., 1], idx[..., 2]]
        return occ & inside
