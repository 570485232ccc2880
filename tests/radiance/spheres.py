"""Test-only analytic scene: emissive coloured spheres in front of a backdrop (exact by ray–sphere
intersection), and cameras on an orbit around them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from rawfield.radiance.cameras import Camera


@dataclass
class Spheres:
    centres: list[tuple[float, float, float]] = field(default_factory=lambda: [(0.0, 0.0, 0.0), (0.7, 0.2, -0.3),
                                                                              (-0.6, -0.2, 0.4)])
    radii: list[float] = field(default_factory=lambda: [0.5, 0.3, 0.3])
    colours: list[tuple[float, float, float]] = field(default_factory=lambda: [(0.8, 0.3, 0.1), (0.1, 0.6, 0.2),
                                                                              (0.15, 0.25, 0.9)])
    background: tuple[float, float, float] = (0.05, 0.05, 0.05)

    @property
    def aabb(self) -> torch.Tensor:
        return torch.tensor([[-1.2, -1.2, -1.2], [1.2, 1.2, 1.2]])

    def trace(self, origins: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Colour ``(R, 3)`` and depth ``(R,)`` (inf for the backdrop) along unit rays. Sphere
        shading: colour × (0.6 + 0.4·cos(normal, −dir)) so that shapes read in the images."""
        best = torch.full(origins.shape[:1], float("inf"))
        colour = torch.tensor(self.background).expand(origins.shape[0], 3).clone()
        for c, r, col in zip(self.centres, self.radii, self.colours, strict=True):
            oc = origins - torch.tensor(c)
            b = (oc * dirs).sum(-1)
            disc = b * b - ((oc * oc).sum(-1) - r * r)
            t = -b - torch.sqrt(disc.clamp_min(0))
            hit = (disc > 0) & (t > 0) & (t < best)
            n = (oc + dirs * t[:, None]) / r
            shade = 0.6 + 0.4 * (-(n * dirs).sum(-1)).clamp(0, 1)
            colour = torch.where(hit[:, None], torch.tensor(col) * shade[:, None], colour)
            best = torch.where(hit, t, best)
        return colour, best


def orbit_cameras(n: int, size: int = 32, radius: float = 3.0, fov_deg: float = 45.0, elevation: float = 0.3,
                  cfa: str | None = "RGGB", seed: int = 0) -> list[Camera]:
    """``n`` cameras on a circle around the origin, looking at it (OpenCV convention)."""
    cams = []
    f = 0.5 * size / np.tan(np.radians(fov_deg) / 2)
    for i in range(n):
        a = 2 * np.pi * i / n + 0.1 * seed
        pos = np.array([radius * np.cos(a), elevation * radius * np.sin(2 * a) * 0.3 + elevation, radius * np.sin(a)])
        fwd = -pos / np.linalg.norm(pos)
        right = np.cross(fwd, [0.0, -1.0, 0.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        c2w = np.stack([right, down, fwd, pos], 1)
        cams.append(Camera(size, size, f, f, size / 2, size / 2, c2w, cfa=cfa))
    return cams
