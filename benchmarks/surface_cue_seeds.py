"""Depth cues over seeds: the SDF field on the surface bench's spheres scan, plain and with sparse true-depth
cues, one pair of trainings per seed (``python benchmarks/surface_cue_seeds.py --seeds 0 1 2 --steps 2000``).

Seed ``s`` draws the training (``RadianceConfig.seed``) and the 5% of pixels that carry a cue. Per run: the main
sphere's zero level against its radius (``Spheres.level_error``: median and signed, % of the radius), the mesh's
Chamfer distance to the three analytic spheres (% of the main radius, marching cubes at 192³), and what the
cues act on — the learned distance at the cue points (true surface points) and ‖∇sdf‖ there. Each pair takes
~8 minutes at 2000 steps on a 2-core CPU; run it alone. Writes ``surface_cue_seeds.{json,md}`` under ``-o``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from _common import ROOT, write_results

from rawfield.bench.surface import chamfer, level_fn, spheres_scan
from rawfield.radiance import RayBatchSource, Trainer, get_preset
from rawfield.radiance.export import extract_mesh


def run(seed: int, steps: int, views: int, weight: float | None, fraction: float) -> dict:
    """One training (``weight`` None: no cues) and its surface figures."""
    scene, train, imgs, _, _, all_cues = spheres_scan(views, 64, seed, fraction)
    cfg = get_preset("sdf").replace(steps=steps, batch_rays=256, background=0.05, seed=seed)
    if weight is not None:
        cfg = cfg.replace(depth_weight=weight)
    tr = Trainer(cfg, RayBatchSource.from_frames(train, imgs), scene.aabb,
                 cues=all_cues if weight is not None else None)
    t0 = time.perf_counter()
    tr.train(progress=False)
    secs = time.perf_counter() - t0
    lvl = scene.level_error(level_fn(tr.model.field))
    acc, comp, ch = chamfer(extract_mesh(tr.model.field, scene.aabb, resolution=192)[0], scene)
    pts = (all_cues.origins + all_cues.dirs * all_cues.depth[:, None]).to(tr.device).requires_grad_()
    s = tr.model.field.sdf(pts)
    (grad,) = torch.autograd.grad(s.sum(), pts)
    return {"seed": seed, "steps": steps, "views": views, "cues": weight, "seconds": secs,
            "level_median": 100 * lvl["median"], "level_signed": 100 * lvl["signed"],
            "chamfer": 100 * ch / 0.5, "sdf_at_cues": float(s.detach().mean()),
            "grad_norm_at_cues": float(grad.norm(dim=-1).mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--views", type=int, default=46, help="training views (the bench's scan: 46)")
    ap.add_argument("--weight", type=float, default=0.1, help="depth_weight of the cued runs")
    ap.add_argument("--fraction", type=float, default=0.05, help="fraction of pixels with a cue")
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "benchmarks" / "results")
    a = ap.parse_args()
    rows = []
    for seed in a.seeds:
        for weight in (None, a.weight):
            r = run(seed, a.steps, a.views, weight, a.fraction)
            rows.append(r)
            print(f"seed {seed}, {'cues ' + str(weight) if weight is not None else 'plain'}: level median "
                  f"{r['level_median']:.2f}% (signed {r['level_signed']:+.2f}), Chamfer {r['chamfer']:.2f}%, "
                  f"sdf at the cue points {r['sdf_at_cues']:+.4f}, ‖∇sdf‖ {r['grad_norm_at_cues']:.2f}, "
                  f"{r['seconds']:.0f} s", flush=True)
    lines = [f"# Depth cues over seeds ({a.views} views at 64 px, {a.steps} steps, cues at {100 * a.fraction:g}% "
             f"of pixels, weight {a.weight:g})", "",
             "| seed | run | level median % | signed % | Chamfer %r | sdf at cue points | ‖∇sdf‖ there | s |",
             "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['seed']} | {'plain' if r['cues'] is None else 'cues'} | {r['level_median']:.2f} | "
              f"{r['level_signed']:+.2f} | {r['chamfer']:.2f} | {r['sdf_at_cues']:+.4f} | "
              f"{r['grad_norm_at_cues']:.2f} | {r['seconds']:.0f} |" for r in rows]
    write_results(a.out, "surface_cue_seeds", {"args": {k: str(v) for k, v in vars(a).items()}, "rows": rows}, lines)


if __name__ == "__main__":
    main()
