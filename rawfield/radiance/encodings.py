"""Input encodings for coordinate networks. Inputs ``(P, D)``, outputs ``(P, out_dim)``.

- :class:`PositionalEncoding`: NeRF's ``[x, sin(2^k π x), cos(2^k π x)]``, k < L (Mildenhall 2020 eq. 4).
- :class:`FourierFeatures`: random Fourier features ``[sin(2π B x), cos(2π B x)]``, ``B ~ N(0, σ²)``
  (Tancik et al. 2020): σ sets the bandwidth (under- vs over-fitting).
- :class:`HashGrid`: multiresolution hash encoding (Müller et al. 2022), plain torch, trilinear.
- :class:`PlaneLineGrid`: TensoRF's vector-matrix factorisation (Chen et al. 2022): three planes
  and three lines sampled with 2D ``grid_sample`` (fast on CPU), features multiplied and summed.
Grid encodings expect points normalised to ``[-1, 1]³``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class PositionalEncoding(nn.Module):
    def __init__(self, in_dim: int = 3, levels: int = 10, include_input: bool = True) -> None:
        super().__init__()
        self.register_buffer("freqs", (2.0 ** torch.arange(levels)) * math.pi)
        self.include_input = include_input
        self.out_dim = in_dim * (2 * levels + int(include_input))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        xb = x[..., None] * self.freqs  # (P, D, L)
        enc = torch.cat([torch.sin(xb), torch.cos(xb)], -1).flatten(-2)
        return torch.cat([x, enc], -1) if self.include_input else enc


class FourierFeatures(nn.Module):
    def __init__(self, in_dim: int = 2, features: int = 256, sigma: float = 10.0, seed: int = 0) -> None:
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.register_buffer("B", torch.randn(in_dim, features, generator=g) * sigma)
        self.out_dim = 2 * features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        p = 2 * math.pi * x @ self.B
        return torch.cat([torch.sin(p), torch.cos(p)], -1)


class HashGrid(nn.Module):
    _PRIMES = (1, 2654435761, 805459861)

    def __init__(self, levels: int = 16, features: int = 2, log2_size: int = 17, base: int = 16,
                 finest: int = 512) -> None:
        super().__init__()
        self.levels, self.features, self.size = levels, features, 1 << log2_size
        growth = math.exp((math.log(finest) - math.log(base)) / max(levels - 1, 1))
        self.register_buffer("res", torch.tensor([int(base * growth**i) for i in range(levels)]))
        self.table = nn.Parameter(torch.empty(levels, self.size, features).uniform_(-1e-4, 1e-4))
        self.out_dim = levels * features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        u = ((x + 1) * 0.5).clamp(0, 1)  # (P, 3)
        out = []
        corners = torch.tensor([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], device=x.device)
        primes = torch.tensor(self._PRIMES, device=x.device)
        for lvl in range(self.levels):
            r = int(self.res[lvl])
            p = u * r
            p0 = p.floor().long().clamp(max=r - 1)  # u = 1 (the box's far faces): the last cell, f = 1
            f = p - p0
            c = p0[:, None, :] + corners[None]  # (P, 8, 3)
            if (r + 1) ** 3 <= self.size:
                idx = (c[..., 0] * (r + 1) + c[..., 1]) * (r + 1) + c[..., 2]
            else:
                idx = (c * primes).remainder(1 << 62)
                idx = (idx[..., 0] ^ idx[..., 1] ^ idx[..., 2]) % self.size
            feats = self.table[lvl][idx]  # (P, 8, F)
            w = torch.where(corners[None].bool(), f[:, None, :], 1 - f[:, None, :]).prod(-1)  # (P, 8)
            out.append((feats * w[..., None]).sum(1))
        return torch.cat(out, -1)


class PlaneLineGrid(nn.Module):
    """TensoRF VM: ``f(x) = Σ_m P_m(x_{ij}) ⊙ L_m(x_k)`` over the three axis pairs (the three
    planes and the three lines are each sampled in one batched ``grid_sample``). :meth:`resample`
    re-grids the features onto a sub-box at a new resolution (TensoRF's coarse-to-fine upsampling
    and bounding-box shrinking)."""

    _PAIRS = ((0, 1, 2), (0, 2, 1), (1, 2, 0))

    def __init__(self, resolution: int = 128, components: int = 16, out_dim: int | None = None,
                 init_scale: float = 0.1) -> None:
        super().__init__()
        self.planes = nn.Parameter(torch.randn(3, components, resolution, resolution) * init_scale)
        self.lines = nn.Parameter(torch.randn(3, components, resolution, 1) * init_scale)
        self.out_dim = 3 * components

    @property
    def resolution(self) -> int:
        return self.planes.shape[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        ij = torch.stack([x[:, [i, j]] for i, j, _ in self._PAIRS])[:, :, None]  # (3, P, 1, 2)
        k = torch.stack([x[:, k] for *_, k in self._PAIRS])
        kk = torch.stack([torch.zeros_like(k), k], -1)[:, :, None]
        p = F.grid_sample(self.planes, ij.to(self.planes.dtype), mode="bilinear", align_corners=True)[..., 0]
        line = F.grid_sample(self.lines, kk.to(self.lines.dtype), mode="bilinear", align_corners=True)[..., 0]
        return (p * line).permute(2, 0, 1).reshape(x.shape[0], -1)  # (P, 3C), pair-major

    @torch.no_grad()
    def resample(self, resolution: int, lo: torch.Tensor | None = None, hi: torch.Tensor | None = None,
                 opt_state: dict | None = None) -> None:
        """Bilinearly re-grid onto the box ``[lo, hi]`` (in the current ``[-1, 1]³`` coordinates;
        default the whole box) at ``resolution``. The tensors are replaced in place
        (``param.data``); Adam moments in ``opt_state`` (an optimiser's ``state``) are re-gridded
        the same way (resetting them instead makes every feature jump by the learning rate)."""
        dev = self.planes.device
        lo = torch.full((3,), -1.0, device=dev) if lo is None else lo.float().to(dev)
        hi = torch.full((3,), 1.0, device=dev) if hi is None else hi.float().to(dev)
        t = torch.linspace(0.0, 1.0, resolution, device=dev)
        axes = [lo[a] + (hi[a] - lo[a]) * t for a in range(3)]
        gp, gl = [], []
        for i, j, k in self._PAIRS:
            yy, xx = torch.meshgrid(axes[j], axes[i], indexing="ij")
            gp.append(torch.stack([xx, yy], -1))
            gl.append(torch.stack([torch.zeros_like(axes[k]), axes[k]], -1)[:, None])
        for p, grid in ((self.planes, torch.stack(gp)), (self.lines, torch.stack(gl))):
            grid = grid.to(p.device, p.dtype)
            for key, v in (opt_state or {}).get(p, {}).items():
                if torch.is_tensor(v) and v.shape == p.shape:
                    opt_state[p][key] = F.grid_sample(v, grid, mode="bilinear", align_corners=True).contiguous()
            p.data = F.grid_sample(p, grid, mode="bilinear", align_corners=True).contiguous()
