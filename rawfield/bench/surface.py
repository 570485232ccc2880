"""Surface section: the SDF field with and without sparse depth cues against the density field, on
the analytic spheres scene scanned from all around (exact SDF: the zero level's radial error, the
exported mesh's Chamfer distance) and on lego (meshes against the visual hull of its alpha masks), with
held-out PSNR against training steps."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from rawfield.bench.report import Section, Table, plot_lines


def chamfer(verts: np.ndarray, scene, n_surface: int = 20000, seed: int = 0) -> tuple[float, float, float]:
    """``(accuracy, completeness, chamfer)`` in world units: mean |analytic sdf| at the mesh vertices
    (how far the mesh is from the true surface), mean distance from points sampled on the visible true
    surface to the nearest vertex (how much of it the mesh covers), and their mean."""
    from scipy.spatial import cKDTree

    acc = float(scene.sdf(torch.as_tensor(verts, dtype=torch.float64)).abs().mean())
    g = torch.Generator().manual_seed(seed)
    pts = []
    for c, r in zip(scene.centres, scene.radii, strict=True):
        u = torch.randn(n_surface, 3, generator=g, dtype=torch.float64)
        p = torch.tensor(c, dtype=torch.float64) + r * u / u.norm(dim=1, keepdim=True)
        pts.append(p[scene.sdf(p) > -1e-9])  # keep the parts of each sphere on the union's surface
    surf = torch.cat(pts).numpy()
    comp = float(cKDTree(verts).query(surf)[0].mean())
    return acc, comp, (acc + comp) / 2


def level_fn(field):
    """The callable :meth:`rawfield.sim.scenes.Spheres.level_error` reads (CPU points in, CPU values out,
    on any device the field lives on): the field's signed distance, or for a density field ``10 − σ`` (its
    mesh's σ = 10 level set, < 0 inside)."""
    dev = next(field.parameters()).device  # the points come from the CPU; the field may live on a GPU
    if hasattr(field, "sdf"):
        return lambda p: field.sdf(p.to(dev)).cpu()
    return lambda p: (10.0 - field.density(p.to(dev))[0]).cpu()


def visual_hull(cams, alphas, aabb: torch.Tensor, resolution: int = 128) -> np.ndarray:
    """Vertices ``(V, 3)`` of the visual hull of silhouettes (space carving, Laurentini 1994): the voxels
    of ``aabb`` whose centre projects inside ``alpha > 0.5`` in every view it lands in (``alphas[i]``
    ``(H, W)`` in [0, 1] for ``cams[i]``, pinhole), triangulated by marching cubes. An upper bound of the
    shape (concavities no silhouette sees are filled): the reference lego's data allows."""
    from skimage.measure import marching_cubes

    lo, hi = aabb[0].double(), aabb[1].double()
    axes = [lo[i] + (torch.arange(resolution, dtype=torch.float64) + 0.5) * (hi[i] - lo[i]) / resolution
            for i in range(3)]
    pts = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = torch.ones(len(pts), dtype=torch.bool)
    for cam, a in zip(cams, alphas, strict=True):
        c2w = torch.as_tensor(cam.c2w, dtype=torch.float64)
        pc = (pts - c2w[:, 3]) @ c2w[:, :3]
        z = pc[:, 2].clamp_min(1e-9)
        u, v = cam.fx * pc[:, 0] / z + cam.cx, cam.fy * pc[:, 1] / z + cam.cy
        seen = (pc[:, 2] > 0) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        iu, iv = u.clamp(0, cam.width - 1).long(), v.clamp(0, cam.height - 1).long()
        inside &= ~seen | (a[iv, iu] > 0.5)
    vol = inside.reshape(resolution, resolution, resolution).double().numpy()
    spacing = tuple(float(x) for x in ((hi - lo) / resolution).numpy())
    verts = marching_cubes(vol, 0.5, spacing=spacing)[0]
    return verts + (lo + (hi - lo) / resolution / 2).numpy()[None]


def mesh_chamfer(verts: np.ndarray, ref: np.ndarray) -> tuple[float, float, float]:
    """``(accuracy, completeness, chamfer)`` between two vertex sets: mean distance of ``verts`` to the
    nearest ``ref`` vertex, of ``ref`` to ``verts``, and their mean (world units)."""
    from scipy.spatial import cKDTree

    acc = float(cKDTree(ref).query(verts)[0].mean())
    comp = float(cKDTree(verts).query(ref)[0].mean())
    return acc, comp, (acc + comp) / 2


def _lego_table(budgets: list[int], res: int, log: Callable[[str], None] | None = None) -> tuple[Table, dict] | None:
    """The SDF field against the density field on lego (100 px, views 0–89 train, 90–99 held out, white
    background): held-out PSNR and the Chamfer distance of each mesh to the visual hull of lego's own
    alpha masks (all 100 views) — lego ships no ground-truth mesh or depth. None without the data."""
    from rawfield.bench.data import LEGO, scene_views
    from rawfield.metrics import srgb8_psnr
    from rawfield.radiance import build_training, get_preset, render_view
    from rawfield.radiance.export import extract_mesh
    from rawfield.sim.sources import load_scene

    if not LEGO.exists():
        return None
    size = 100
    tr_c, tr_i, te_c, te_i, aabb, _, bg = scene_views(size, 90, 10)
    black = [v.radiance for v in load_scene(LEGO, background=0.0, max_size=size, frames=100)]  # same views, order
    alphas = [1.0 - (w - b).mean(0) for w, b in zip(tr_i + te_i, black, strict=True)]  # c = αf + (1 − α)bg
    hull = visual_hull(tr_c + te_c, alphas, aabb)
    half = float((aabb[1] - aabb[0]).mean()) / 2
    base = dict(steps=budgets[-1], batch_rays=256, background=bg, seed=0)
    runs = {"sdf": get_preset("sdf").replace(**base), "density field (fast preset)": get_preset("fast").replace(**base)}
    rows, data = [], {}
    for label, cfg in runs.items():
        trainer = build_training(cfg, (tr_c, tr_i), aabb)
        secs, pts = 0.0, []
        for b in budgets:
            t0 = time.perf_counter()
            trainer.train(until=b, progress=False)
            secs += time.perf_counter() - t0  # training only, not the evaluation
            psnr = float(np.mean([srgb8_psnr(render_view(trainer.model, c)["rgb"], im) for c, im in zip(te_c, te_i,
                                                                                                      strict=True)]))
            try:
                acc, comp, ch = mesh_chamfer(extract_mesh(trainer.model.field, aabb, resolution=res)[0], hull)
            except Exception:  # noqa: BLE001 - a field with no surface yet: reported as such
                acc = comp = ch = float("nan")
            pts.append({"steps": b, "seconds": secs, "psnr": psnr, "accuracy": acc, "completeness": comp,
                        "chamfer": ch})
            rows.append([label, b, f"{secs:.0f}", psnr] + [f"{100 * v / half:.2f}" for v in (acc, comp, ch)])
            if log:
                log(f"lego, {label}, {b} steps: {secs:.0f} s, {psnr:.2f} dB, Chamfer {100 * ch / half:.2f}%")
        data[label] = pts
    return Table(f"lego, {size} px, 90 views train / 10 held out (held-out 8-bit sRGB PSNR), the same batch of 256 "
                 f"rays and equal steps; the exported mesh (marching cubes at {res}³) against the visual hull of "
                 "lego's alpha masks (space carving at 128³, all 100 views: an upper bound of the shape, its "
                 "concavities filled — lego ships no ground-truth mesh or depth), in % of the box half-size "
                 f"{half:.2f}; no depth cues (lego has no SfM points)",
                 ["configuration", "steps", "seconds", "PSNR dB", "accuracy %", "completeness %", "Chamfer %"],
                 rows), data


def spheres_scan(n_views: int, size: int, seed: int = 0, fraction: float = 0.05):
    """The bench's spheres scan: ``n_views + 2`` cameras over a sphere of directions (views 3 and 10 held
    out) at ``size`` px; returns ``(scene, train_cams, train_imgs, test_cams, test_imgs, cues)`` — the cues
    the scene's true depth at a random ``fraction`` of the training pixels (drawn with ``seed``; metric)."""
    from rawfield.radiance.cues import DepthCues
    from rawfield.sim.scenes import Spheres, render_truth, sphere_cameras

    scene = Spheres()
    cams = sphere_cameras(n_views + 2, size)
    test_cams = [cams[i] for i in (3, 10)]
    train_cams = [c for i, c in enumerate(cams) if i not in (3, 10)]
    imgs, depths = zip(*[render_truth(scene, c) for c in train_cams], strict=True)
    test_imgs = [render_truth(scene, c)[0] for c in test_cams]
    g = torch.Generator().manual_seed(seed)
    sparse = [torch.where(torch.rand(d.shape, generator=g) < fraction, d, torch.tensor(math.inf)) for d in depths]
    cues = DepthCues.from_depth_maps(train_cams, sparse, stride=1, metric=True)
    return scene, train_cams, list(imgs), test_cams, test_imgs, cues


def surface_section(out: Path, quick: bool, log: Callable[[str], None] | None = None) -> Section:
    """The spheres scan (and lego in full mode): one line to ``log`` per finished row."""
    from rawfield.radiance import build_training, get_preset, render_view
    from rawfield.radiance.export import extract_mesh

    size, n_views = (32, 14) if quick else (64, 46)
    budgets = [100] if quick else [500, 1000, 2000]
    scene, train_cams, imgs, test_cams, test_imgs, cues = spheres_scan(n_views, size)
    base = dict(steps=budgets[-1], batch_rays=256, background=0.05, seed=0)
    runs = {"sdf (photometric + eikonal; VolSDF)": (get_preset("sdf").replace(**base), None),
            "sdf, NeuS rendering, no cues": (get_preset("sdf").replace(**base, sdf_render="neus"), None),
            "sdf + sparse depth cues (5% of pixels; NeuS)": (get_preset("sdf").replace(**base), cues),
            "density field (fast preset)": (get_preset("fast").replace(**base, occupancy=False), None)}
    res = 128 if quick else 192
    rows, curves, data = [], {}, {}
    for label, (cfg, cue) in runs.items():
        tr = build_training(cfg, (train_cams, list(imgs)), scene.aabb, cues=cue)
        secs, pts = 0.0, []
        for b in budgets:
            t0 = time.perf_counter()
            tr.train(until=b, progress=False)
            secs += time.perf_counter() - t0  # training only, not the evaluation
            psnr = float(np.mean([10 * math.log10(1 / float(((render_view(tr.model, c)["rgb"].clamp(0, 1) - t) ** 2)
                                                                .mean())) for c, t in zip(test_cams, test_imgs,
                                                                                         strict=True)]))
            lvl = scene.level_error(level_fn(tr.model.field))
            try:
                verts, _, _ = extract_mesh(tr.model.field, scene.aabb, resolution=res)
                acc, comp, ch = chamfer(verts, scene)
            except Exception:  # noqa: BLE001 - a field with no surface yet: reported as such
                acc = comp = ch = float("nan")
            pts.append({"steps": b, "seconds": secs, "psnr": psnr, "accuracy": acc, "completeness": comp,
                        "chamfer": ch, "level": lvl})
            rows.append([label, b, f"{secs:.0f}", psnr, f"{100 * lvl['median']:.2f}", f"{100 * lvl['mean']:.2f}",
                         f"{100 * lvl['signed']:+.2f}", f"{100 * lvl['missing']:.1f}"]
                        + [f"{100 * v / 0.5:.1f}" for v in (acc, comp, ch)])
            if log:
                log(f"spheres, {label}, {b} steps: {secs:.0f} s, {psnr:.2f} dB, level median "
                    f"{100 * lvl['median']:.2f}%, Chamfer {100 * ch / 0.5:.1f}%")
        curves[label], data[label] = pts, pts
    sec = Section("surface", f"Surfaces: SDF field with and without depth cues, on the analytic spheres scene "
                             f"({n_views} views at {size} px spread over a sphere of directions, 2 held out)")
    sec.tables.append(Table(f"Held-out PSNR (2 views); the main sphere's zero level set against its true radius "
                            "(along 4000 radial directions on the visible union: median, mean and signed mean of "
                            "(r − R)/R in %, and the % of directions with no crossing within 0.5–1.5 R); the "
                            f"exported mesh (marching cubes at {res}³) against the analytic surface of all three "
                            "spheres — accuracy: mean |true sdf| at the vertices; completeness: mean distance from "
                            "the true surface to the mesh; Chamfer: their mean (in % of the main radius 0.5) — after "
                            "equal step budgets (one run per row, the learning rate decaying over the last budget)",
                            ["configuration", "steps", "seconds", "PSNR dB", "level median %", "level mean %",
                             "level signed %", "no crossing %", "accuracy %r", "completeness %r", "Chamfer %r"], rows))
    sec.plots.append(plot_lines(out / "surface_chamfer.png",
                                {k: ([p["steps"] for p in c], [p["chamfer"] for p in c]) for k, c in curves.items()},
                                title="Chamfer distance against steps", xlabel="training steps", ylabel="Chamfer"))
    sec.notes.append("the density field's mesh and level are its σ = 10 level set; the cues are the scene's true depth "
                     "at 5% of the training pixels (as SfM points give them: metric points on the surface, so "
                     "Geo-NeuS's |sdf| at the points, weight point_weight 1.0; a monocular network's relative depth "
                     "would take MonoSDF's scale-and-shift-invariant loss on the rendered depth); the sdf preset "
                     "renders with NeuS's unbiased opacity when given metric cues and with VolSDF's density "
                     "otherwise (sdf_render auto); the NeuS row without cues is the ablation of the cues alone")
    sec.data = {"curves": data, "size": size, "views": n_views, "resolution": res}
    lego = None if quick else _lego_table(budgets, res, log)
    if lego is not None:
        sec.tables.append(lego[0])
        sec.data["lego"] = lego[1]
    return sec
