"""The analytic spheres scene of the radiance tests (in :mod:`rawfield.sim.scenes`, where the surface benchmark
uses it too) and the sdf trainings on its all-around scan that the surface tests share."""

from __future__ import annotations

import torch

from rawfield.radiance import RayBatchSource, Trainer, get_preset
from rawfield.radiance.cues import DepthCues
from rawfield.sim.scenes import Spheres, orbit_cameras, render_truth, sphere_cameras

AABB = torch.tensor([[-1.2, -1.2, -1.2], [1.2, 1.2, 1.2]])


def scan_views(n: int = 46, size: int = 64):
    """The spheres scene scanned from all around (``n`` views at ``size`` px over a sphere of directions):
    ``(scene, cameras, images, depths)``."""
    scene = Spheres()
    cams = sphere_cameras(n, size)
    imgs, depths = zip(*[render_truth(scene, c) for c in cams])
    return scene, cams, imgs, depths


def train_sdf(steps: int, cues: DepthCues | None, cams, imgs, **settings) -> Trainer:
    """The sdf preset on ``cams``' images in :data:`AABB` (256 rays a step, background 0.05, seed 0)."""
    cfg = get_preset("sdf").replace(steps=steps, batch_rays=256, background=0.05, seed=0, **settings)
    tr = Trainer(cfg, RayBatchSource.from_frames(cams, list(imgs)), AABB, cues=cues)
    tr.train(progress=False)
    return tr


__all__ = ["AABB", "Spheres", "orbit_cameras", "scan_views", "train_sdf"]
