"""Depth cues over seeds: the SDF field on the surface bench's spheres scan, plain and with sparse true-depth
cues, one pair of trainings per seed (``python benchmarks/surface_cue_seeds.py --seeds 0 1 2 --steps 2000``).

Seed ``s`` draws the training (``RadianceConfig.seed``) and the 5% of pixels that carry a cue. Per run: the main
sphere's zero level against its radius (``Spheres.level_error``: median and signed, % of the radius), the mesh's
Chamfer distance to the three analytic spheres (% of the main radius, marching cubes at 192³), and what the
cues act on — the learned distance at the cue points (true surface points) and ‖∇sdf‖ there. Each pair takes
~8 minutes at 2000 steps on a 2-core CPU; run it alone. By default the preset's renderer (``sdf_render="auto"``:
VolSDF for the plain runs, NeuS's unbiased opacity for the cued ones); ``--render neus`` renders both with NeuS
(the ablation of the cues alone); ``--beta-end`` / ``--coarse-loss`` override the preset. Writes
``surface_cue_seeds.{json,md}`` under ``-o``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from _common import ROOT, write_results

from rawfield.bench.surface import chamfer, level_fn, spheres_scan
from rawfield.radiance import build_training, get_preset
from rawfield.radiance.export import extract_mesh


def run(seed: int, steps: int, views: int, weight: float | None, fraction: float, render: str = "auto",
        beta_end: float | None = None, coarse_loss: bool | None = None) -> dict:
    """One training (``weight`` None: no cues; else the cue term's ``point_weight``) and its surface figures."""
    scene, train, imgs, _, _, all_cues = spheres_scan(views, 64, seed, fraction)
    cfg = get_preset("sdf").replace(steps=steps, batch_rays=256, background=0.05, seed=seed,
                                         sdf_render=render)
    if beta_end is not None:
        cfg = cfg.replace(beta_end=beta_end)
    if coarse_loss is not None:
        cfg = cfg.replace(coarse_loss=coarse_loss)
    if weight is not None:
        cfg = cfg.replace(point_weight=weight)
    tr = build_training(cfg, (train, imgs), scene.aabb,
                 cues=all_cues if weight is not None else None)
    t0 = time.perf_counter()
    tr.train(progress=False)
    secs = time.perf_counter() - t0
    lvl = scene.level_error(level_fn(tr.model.field))
    acc, comp, ch = chamfer(extract_mesh(tr.model.field, scene.aabb, resolution=192)[0], scene)
    pts = (all_cues.origins + all_cues.dirs * all_cues.depth[:, None]).to(tr.device).requires_grad_()
    s = tr.model.field.sdf(pts)
    (grad,) = torch.autograd.grad(s.sum(), pts)
    return {"seed": seed, "steps": steps, "views": views, "cues": weight, "render": tr.cfg.sdf_render, "seconds": secs,
            "level_median": 100 * lvl["median"], "level_signed": 100 * lvl["signed"],
            "chamfer": 100 * ch / 0.5, "sdf_at_cues": float(s.detach().mean()),
            "grad_norm_at_cues": float(grad.norm(dim=-1).mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--views", type=int, default=46, help="training views (the bench's scan: 46)")
    ap.add_argument("--weight", type=float, default=1.0, help="point_weight of the cued runs (the preset's: 1.0)")
    ap.add_argument("--fraction", type=float, default=0.05, help="fraction of pixels with a cue")
    ap.add_argument("--render", default="auto", choices=["auto", "volsdf", "neus"],
                    help="RadianceConfig.sdf_render (auto: NeuS for the cued runs, VolSDF for the plain ones)")
    ap.add_argument("--beta-end", type=float, default=None, help="RadianceConfig.beta_end (default: the preset's)")
    ap.add_argument("--coarse-loss", type=int, choices=[0, 1], default=None,
                    help="RadianceConfig.coarse_loss (default: the preset's)")
    ap.add_argument("--cued-only", action="store_true", help="skip the plain runs (already measured)")
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "benchmarks" / "results")
    a = ap.parse_args()
    rows = []
    for seed in a.seeds:
        for weight in (a.weight,) if a.cued_only else (None, a.weight):
            r = run(seed, a.steps, a.views, weight, a.fraction, a.render, a.beta_end,
                    None if a.coarse_loss is None else bool(a.coarse_loss))
            rows.append(r)
            print(f"seed {seed}, {'cues ' + str(weight) if weight is not None else 'plain'}: level median "
                  f"{r['level_median']:.2f}% (signed {r['level_signed']:+.2f}), Chamfer {r['chamfer']:.2f}%, "
                  f"sdf at the cue points {r['sdf_at_cues']:+.4f}, ‖∇sdf‖ {r['grad_norm_at_cues']:.2f}, "
                  f"{r['seconds']:.0f} s", flush=True)
    extra = "".join(f", {k} {v}" for k, v in (("beta_end", a.beta_end), ("coarse_loss", a.coarse_loss))
                    if v is not None)
    lines = [f"# Depth cues over seeds ({a.views} views at 64 px, {a.steps} steps, cues at {100 * a.fraction:g}% "
             f"of pixels, weight {a.weight:g}; sdf_render {a.render}{extra})", "",
             "| seed | run | renderer | level median % | signed % | Chamfer %r | sdf at cue points | ‖∇sdf‖ there "
             "| s |",
             "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['seed']} | {'plain' if r['cues'] is None else 'cues'} | {r['render']} | {r['level_median']:.2f} | "
              f"{r['level_signed']:+.2f} | {r['chamfer']:.2f} | {r['sdf_at_cues']:+.4f} | "
              f"{r['grad_norm_at_cues']:.2f} | {r['seconds']:.0f} |" for r in rows]
    write_results(a.out, "surface_cue_seeds", {"args": {k: str(v) for k, v in vars(a).items()}, "rows": rows}, lines)


if __name__ == "__main__":
    main()
