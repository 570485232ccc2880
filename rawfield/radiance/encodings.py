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
            p0 = p.floor().long()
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
    """TensoRF VM: ``f(x) = Σ_m P_m(x_{ij}) ⊙ L_m(x_k)`` over the three axis pairs."""

    _PAIRS = ((0, 1, 2), (0, 2, 1), (1, 2, 0))

    def __init__(self, resolution: int = 128, components: int = 16, out_dim: int | None = None,
                 init_scale: float = 0.1) -> None:
        super().__init__()
        self.planes = nn.Parameter(torch.randn(3, components, resolution, resolution) * init_scale)
        self.lines = nn.Parameter(torch.randn(3, components, resolution, 1) * init_scale)
        self.out_dim = 3 * components

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        feats = []
        for m, (i, j, k) in enumerate(self._PAIRS):
            gp = x[:, [i, j]].reshape(1, -1, 1, 2)
            gl = torch.stack([torch.zeros_like(x[:, k]), x[:, k]], -1).reshape(1, -1, 1, 2)
            p = F.grid_sample(self.planes[m : m + 1], gp, mode="bilinear", align_corners=True)[0, :, :, 0]
            line = F.grid_sample(self.lines[m : m + 1], gl, mode="bilinear", align_corners=True)[0, :, :, 0]
            feats.append((p * line).T)
        return torch.cat(feats, -1)
