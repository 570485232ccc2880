"""Surface section: the SDF field with and without sparse depth cues against the density field, on
the analytic spheres scene (exact SDF): surface error, Chamfer distance of the exported mesh, and
held-out PSNR against training steps."""

from __future__ import annotations

import math
import time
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
    """The callable :meth:`rawfield.sim.scenes.Spheres.level_error` reads: the field's signed distance, or
    for a density field ``10 − σ`` (its mesh's σ = 10 level set, < 0 inside)."""
    if hasattr(field, "sdf"):
        return field.sdf
    return lambda p: 10.0 - field.density(p)[0]


def surface_section(out: Path, quick: bool) -> Section:
    from rawfield.radiance import RayBatchSource, Trainer, get_preset, render_view
    from rawfield.radiance.cues import DepthCues
    from rawfield.radiance.export import extract_mesh
    from rawfield.sim.scenes import Spheres, render_truth, sphere_cameras

    scene = Spheres()
    size, n_views = (32, 14) if quick else (64, 46)
    budgets = [100] if quick else [500, 1000, 2000]
    cams = sphere_cameras(n_views + 2, size)
    test_cams = [cams[i] for i in (3, 10)]
    train_cams = [c for i, c in enumerate(cams) if i not in (3, 10)]
    imgs, depths = zip(*[render_truth(scene, c) for c in train_cams])
    test_imgs = [render_truth(scene, c)[0] for c in test_cams]
    g = torch.Generator().manual_seed(0)
    sparse = [torch.where(torch.rand(d.shape, generator=g) < 0.05, d, torch.tensor(math.inf)) for d in depths]
    cues = DepthCues.from_depth_maps(train_cams, sparse, stride=1, metric=True)
    base = dict(steps=budgets[-1], batch_rays=256, background=0.05, seed=0)
    runs = {"sdf (photometric + eikonal)": (get_preset("sdf").replace(**base), None),
            "sdf + sparse depth cues (5% of pixels)": (get_preset("sdf").replace(**base), cues),
            "density field (fast preset)": (get_preset("fast").replace(**base, occupancy=False), None)}
    res = 128 if quick else 192
    rows, curves, data = [], {}, {}
    for label, (cfg, cue) in runs.items():
        tr = Trainer(cfg, RayBatchSource.from_frames(train_cams, list(imgs)), scene.aabb, cues=cue)
        t0, pts = time.perf_counter(), []
        for b in budgets:
            tr.train(until=b, progress=False)
            secs = time.perf_counter() - t0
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
                     "at 5% of the training pixels (as SfM points give them: metric, so a plain squared error; a "
                     "monocular network's would take MonoSDF's scale-and-shift-invariant loss); lego is not run here "
                     "(no ground-truth mesh or depth in the data, and hours per curve on this CPU)")
    sec.data = {"curves": data, "size": size, "views": n_views, "resolution": res}
    return sec
