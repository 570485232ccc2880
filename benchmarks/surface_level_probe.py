"""Where the photometric loss wants a trained SDF's surface: train the ``sdf`` preset on the surface bench's spheres
scan (no cues), then shift the learned distance by a constant δ (the zero level moves by −δ/‖∇sdf‖) and read the
RawNeRF loss of 40 000 training rays at each shift, split into rays whose truth hits a sphere and rays that miss.
A loss still falling as the level moves out means the training stopped short of the photometric optimum (a frozen
silhouette: at a small β a ray passing a few β outside the surface gets no gradient).

``python benchmarks/surface_level_probe.py --render neus --coarse-loss 0`` (~5 minutes on a 2-core CPU, alone).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from _common import ROOT, write_results

from rawfield.bench.surface import level_fn, spheres_scan
from rawfield.radiance import build_training, get_preset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--render", default="volsdf", choices=["volsdf", "neus"])
    ap.add_argument("--beta-end", type=float, default=None, help="RadianceConfig.beta_end (0: β learned alone)")
    ap.add_argument("--coarse-loss", type=int, choices=[0, 1], default=None)
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "benchmarks" / "results")
    a = ap.parse_args()
    scene, train, imgs, _, _, _ = spheres_scan(46, 64, a.seed)
    cfg = get_preset("sdf").replace(steps=a.steps, batch_rays=256, background=0.05, seed=a.seed, sdf_render=a.render)
    if a.beta_end is not None:
        cfg = cfg.replace(beta_end=a.beta_end)
    if a.coarse_loss is not None:
        cfg = cfg.replace(coarse_loss=bool(a.coarse_loss))
    tr = build_training(cfg, (train, imgs), scene.aabb)
    tr.train(progress=False)
    field, model, r = tr.model.field, tr.model, tr.rays
    lvl = scene.level_error(level_fn(field))
    idx = torch.randint(0, len(r), (40000,), generator=torch.Generator().manual_seed(5))
    o, d, tgt, m = r.origins[idx], r.dirs[idx], r.targets[idx], r.masks[idx]
    hit = torch.isfinite(scene.trace(o, d)[1])
    geometry = field._geometry
    rows = []
    for delta in (-0.006, -0.004, -0.002, 0.0, 0.002, 0.004, 0.006):
        field._geometry = lambda p, delta=delta: (lambda s, h: (s + delta, h))(*geometry(p))
        per = []
        with torch.no_grad():
            for i in range(0, len(idx), 4000):
                sl = slice(i, i + 4000)
                pred = model.render_rays(o[sl], d[sl])["rgb"] * r.gain[idx[sl]][:, None] * model.gains(r.group[idx[sl]])
                pred = pred.clamp(max=1.0)
                per.append(((((pred - tgt[sl]) / (pred.clamp_min(0) + 1e-3)) ** 2) * m[sl]).sum(-1))
        field._geometry = geometry
        per = torch.cat(per)
        rows.append({"delta": delta, "hit": float(per[hit].sum()), "miss": float(per[~hit].sum())})
        print(f"δ {delta:+.3f}: loss of hitting rays {rows[-1]['hit']:.1f}, missing rays {rows[-1]['miss']:.1f}, "
              f"total {rows[-1]['hit'] + rows[-1]['miss']:.1f}", flush=True)
    lines = [f"# Photometric loss against a shift of the learned distance ({a.render}, coarse loss "
             f"{cfg.coarse_loss}, β end {cfg.beta_end:g}, {a.steps} steps, seed {a.seed})", "",
             f"Trained level: median {100 * lvl['median']:.2f}%, signed {100 * lvl['signed']:+.2f}% of the radius; "
             f"final β {float(field.beta.detach()):.4g}.", "",
             "| δ (sdf + δ; > 0 moves the level in) | hitting rays | missing rays | total |", "|---|---|---|---|"]
    lines += [f"| {x['delta']:+.3f} | {x['hit']:.1f} | {x['miss']:.1f} | {x['hit'] + x['miss']:.1f} |" for x in rows]
    args = {k: str(v) for k, v in vars(a).items()}
    write_results(a.out, "surface_level_probe", {"args": args, "level": lvl, "rows": rows}, lines)


if __name__ == "__main__":
    main()
