"""Sparse depth cues on an SDF field: the cue ablation on the spheres' all-around scan (its own file, so that
under ``--dist loadfile`` its trainings run on the other worker from ``test_surfaces.py``'s scan)."""

from __future__ import annotations

import math

import pytest
import torch
from spheres import AABB, scan_views, train_sdf

from rawfield.bench.surface import chamfer
from rawfield.radiance.cues import DepthCues
from rawfield.radiance.export import extract_mesh


@pytest.fixture(scope="module")
def ablation():
    """500 steps each of the sdf preset rendered with NeuS, without cues and with sparse true-depth cues at 5% of
    the pixels (metric, as SfM points are; NeuS by ``sdf_render="auto"``): here level medians of 1.52% and 0.84%."""
    scene, cams, imgs, depths = scan_views()
    g = torch.Generator().manual_seed(0)
    sparse = [torch.where(torch.rand(d.shape, generator=g) < 0.05, d, torch.tensor(math.inf)) for d in depths]
    cues = DepthCues.from_depth_maps(cams, sparse, stride=1, metric=True)
    return scene, cues, train_sdf(500, None, cams, imgs, sdf_render="neus"), train_sdf(500, cues, cams, imgs)


@pytest.mark.slow
def test_sparse_depth_cues_improve_the_surface(ablation):
    """Same steps, seed and renderer (NeuS) with and without metric cues: with them the learned distance at the cue
    points (true surface points) is nearer zero, the main sphere's zero level at most ¾ as far from its radius
    (and within 1.5%), the mesh's Chamfer distance to the three analytic spheres smaller."""
    scene, cues, neus, cued = ablation
    assert cued.cfg.sdf_render == neus.cfg.sdf_render == "neus"
    pts = cues.origins + cues.dirs * cues.depth[:, None]
    with torch.no_grad():
        off = [float(tr.model.field.sdf(pts).abs().mean()) for tr in (neus, cued)]
    assert off[1] < 0.5 * off[0], off
    level = [scene.level_error(tr.model.field.sdf)["median"] for tr in (neus, cued)]
    assert level[1] < 0.75 * level[0] and level[1] < 0.015, level
    ch = [chamfer(extract_mesh(tr.model.field, AABB, resolution=128)[0], scene)[2] for tr in (neus, cued)]
    assert ch[1] < ch[0], ch
