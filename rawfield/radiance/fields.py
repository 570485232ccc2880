"""Radiance fields: callables ``field(points (P, 3), dirs (P, 3)) -> (sigma (P,), rgb (P, 3))``.

- :class:`NeRFMLP`: the paper's MLP (Mildenhall 2020 Fig. 7): 8×256 ReLU layers with a skip
  connection at layer 5, density head, and a 128-wide view-direction branch.
- :class:`FastField`: a CPU-friendly field — TensoRF plane/line features (or a hash grid) and a
  tiny MLP; on 2-core CPUs 2D ``grid_sample`` features run tens of times faster than the MLP.

Colour uses RawNeRF's exp(x − 5) activation (linear HDR output, Mildenhall 2022 §3.3) with the
exponent clamped (no overflow); density is softplus. Points are normalised to ``[-1, 1]³`` by the
scene box ``aabb``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from rawfield.radiance.encodings import HashGrid, PlaneLineGrid, PositionalEncoding

_EXP_CLAMP = 15.0


def hdr_activation(x: torch.Tensor) -> torch.Tensor:
    """RawNeRF colour activation ``exp(x − 5)``, exponent clamped at 15 (≈ 3e6)."""
    return torch.exp((x - 5.0).clamp(max=_EXP_CLAMP))


class _Normalise(nn.Module):
    def __init__(self, aabb: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("lo", aabb[0].float())
        self.register_buffer("hi", aabb[1].float())

    def forward(self, p: torch.Tensor) -> torch.Tensor:
        return ((p - self.lo) / (self.hi - self.lo) * 2 - 1).clamp(-1, 1)


class NeRFMLP(nn.Module):
    def __init__(self, aabb: torch.Tensor, depth: int = 8, width: int = 256, skip: int = 4, pos_levels: int = 10,
                 dir_levels: int = 4) -> None:
        super().__init__()
        self.norm = _Normalise(aabb)
        self.pe, self.de = PositionalEncoding(3, pos_levels), PositionalEncoding(3, dir_levels)
        layers, d = [], self.pe.out_dim
        for i in range(depth):
            layers.append(nn.Linear(d + (self.pe.out_dim if i == skip + 1 else 0), width))
            d = width
        self.layers = nn.ModuleList(layers)
        self.skip = skip + 1
        self.sigma = nn.Linear(width, 1)
        self.feature = nn.Linear(width, width)
        self.view = nn.Linear(width + self.de.out_dim, width // 2)
        self.rgb = nn.Linear(width // 2, 3)

    def forward(self, pts: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        e = self.pe(self.norm(pts))
        h = e
        for i, layer in enumerate(self.layers):
            if i == self.skip:
                h = torch.cat([h, e], -1)
            h = F.relu(layer(h))
        sigma = F.softplus(self.sigma(h)[..., 0] - 1.0)
        v = F.relu(self.view(torch.cat([self.feature(h), self.de(dirs)], -1)))
        return sigma, hdr_activation(self.rgb(v))


class FastField(nn.Module):
    def __init__(self, aabb: torch.Tensor, encoding: str = "planes", resolution: int = 96, components: int = 12,
                 hidden: int = 64, dir_levels: int = 2) -> None:
        super().__init__()
        self.norm = _Normalise(aabb)
        self.enc = (PlaneLineGrid(resolution, components) if encoding == "planes"
                    else HashGrid(levels=8, features=2, log2_size=15, base=8, finest=resolution * 2))
        self.de = PositionalEncoding(3, dir_levels)
        self.density = nn.Sequential(nn.Linear(self.enc.out_dim, hidden), nn.ReLU(), nn.Linear(hidden, 1 + hidden))
        self.colour = nn.Sequential(nn.Linear(hidden + self.de.out_dim, hidden), nn.ReLU(), nn.Linear(hidden, 3))
        with torch.no_grad():  # start mid-grey and nearly transparent: no opaque fog to dig out of
            self.colour[-1].bias.fill_(5.0 + math.log(0.3))

    def forward(self, pts: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.density(self.enc(self.norm(pts)))
        sigma = F.softplus(h[..., 0] - 5.0) * 10.0
        rgb = hdr_activation(self.colour(torch.cat([F.relu(h[..., 1:]), self.de(dirs)], -1)))
        return sigma, rgb
