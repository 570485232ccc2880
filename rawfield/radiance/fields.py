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
    """Grid features and tiny MLPs, split as in TensoRF so that rendering can query the density
    alone (occupancy updates, every sample) and the colour only where a sample's weight matters.

    ``planes``: two TensoRF VM grids (Chen et al. 2022) — density ``σ = softplus(Σ f_σ + shift)·scale``
    straight from the summed density features, colour from appearance features through a linear
    basis and a small MLP with the view direction. ``hash``: one multiresolution hash grid
    (Müller et al. 2022) and an MLP for both. ``set_box`` re-grids the features onto a sub-box
    (bounding-box shrinking); ``upsample`` raises the resolution (coarse-to-fine).
    """

    def __init__(self, aabb: torch.Tensor, encoding: str = "planes", resolution: int = 96, components: int = 12,
                 hidden: int = 64, dir_levels: int = 2, density_components: int | None = None,
                 app_dim: int = 27, density_shift: float = -5.0, density_scale: float = 10.0) -> None:
        super().__init__()
        self.norm = _Normalise(aabb)
        self.encoding = encoding
        self.shift, self.scale = density_shift, density_scale
        self.de = PositionalEncoding(3, dir_levels)
        if encoding == "planes":
            self.sigma_grid = PlaneLineGrid(resolution, density_components or components)
            self.app_grid = PlaneLineGrid(resolution, components)
            self.basis = nn.Linear(self.app_grid.out_dim, app_dim, bias=False)
            width = app_dim
        else:
            self.enc = HashGrid(levels=8, features=2, log2_size=15, base=8, finest=resolution * 2)
            self.density_mlp = nn.Sequential(nn.Linear(self.enc.out_dim, hidden), nn.ReLU(),
                                             nn.Linear(hidden, 1 + hidden))
            width = hidden
        self.colour = nn.Sequential(nn.Linear(width + self.de.out_dim, hidden), nn.ReLU(), nn.Linear(hidden, 3))
        with torch.no_grad():  # start mid-grey and nearly transparent: no opaque fog to dig out of
            self.colour[-1].bias.fill_(5.0 + math.log(0.3))

    def grids(self) -> list[nn.Module]:
        return [self.sigma_grid, self.app_grid] if self.encoding == "planes" else [self.enc]

    def _sigma(self, raw: torch.Tensor) -> torch.Tensor:
        return F.softplus(raw + self.shift) * self.scale

    def density(self, pts: torch.Tensor) -> torch.Tensor:
        x = self.norm(pts)
        if self.encoding == "planes":
            return self._sigma(self.sigma_grid(x).sum(-1))
        return self._sigma(self.density_mlp(self.enc(x))[..., 0])

    def appearance(self, pts: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
        x = self.norm(pts)
        if self.encoding == "planes":
            h = self.basis(self.app_grid(x))
        else:
            h = F.relu(self.density_mlp(self.enc(x))[..., 1:])
        return hdr_activation(self.colour(torch.cat([h, self.de(dirs)], -1)))

    def forward(self, pts: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.encoding == "planes":
            return self.density(pts), self.appearance(pts, dirs)
        h = self.density_mlp(self.enc(self.norm(pts)))
        rgb = hdr_activation(self.colour(torch.cat([F.relu(h[..., 1:]), self.de(dirs)], -1)))
        return self._sigma(h[..., 0]), rgb

    @torch.no_grad()
    def set_box(self, lo: torch.Tensor, hi: torch.Tensor, resolution: int | None = None,
                opt_state: dict | None = None) -> None:
        """Re-grid the plane/line features (and their Adam moments) onto the world box ``[lo, hi]``."""
        if self.encoding != "planes":
            return
        a, b = self.norm.lo, self.norm.hi
        nlo, nhi = (lo.to(a) - a) / (b - a) * 2 - 1, (hi.to(a) - a) / (b - a) * 2 - 1
        for g in self.grids():
            g.resample(resolution or g.resolution, nlo, nhi, opt_state)
        self.norm.lo.copy_(lo)
        self.norm.hi.copy_(hi)

    def upsample(self, resolution: int, opt_state: dict | None = None) -> None:
        if self.encoding == "planes":
            for g in self.grids():
                g.resample(resolution, opt_state=opt_state)
