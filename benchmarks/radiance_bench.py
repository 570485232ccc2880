"""Radiance benchmark: field throughput, and PSNR against training seconds on lego.

1. forward+backward points/s and seconds per step of each field (``fast`` planes, ``hash``, the
   paper ``mlp``);
2. lego at ``--size`` px (../shared/data/multiview/lego; views 0–89 train, 90–99 held out, white
   background): each field trained for equal wall-clock budgets, PSNR (sRGB, 8-bit truth) on the
   held-out views after each budget; each preset trains with its own sampling settings. The
   markdown states the first budget by which ``fast`` reaches the paper MLP's final PSNR.
``--quick`` uses tiny budgets. Writes ``radiance_bench.json`` and ``radiance_bench.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from _common import ROOT, SHARED

LEGO = SHARED / "multiview" / "lego"


def throughput(name: str, points: int = 65536) -> dict[str, float]:
    from rawfield.radiance.model import get_preset, make_field

    cfg = get_preset("paper" if name == "mlp" else "fast").replace(field=name)
    f = make_field(cfg, torch.tensor([[-1.5] * 3, [1.5] * 3]))
    x = torch.rand(points, 3) * 3 - 1.5
    d = torch.nn.functional.normalize(torch.randn(points, 3), dim=-1)
    opt = torch.optim.Adam(f.parameters(), 1e-3)
    times = []
    for _ in range(3):
        t = time.perf_counter()
        s, c = f(x, d)
        (s.mean() + c.mean()).backward()
        opt.step()
        opt.zero_grad()
        times.append(time.perf_counter() - t)
    return {"points_per_s": points / min(times)}


def load_lego(size: int):
    from rawfield.capture.scenes import load_scene
    from rawfield.radiance.cameras import Camera

    views = load_scene(LEGO, background=1.0, max_size=size)
    cams = [Camera.from_blender(v.camera_to_world, v.radiance.shape[2], v.radiance.shape[1], v.fov_x) for v in views]
    return cams, [v.radiance.permute(1, 2, 0).contiguous() for v in views]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--size", type=int, default=100)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--eval-views", type=int, default=10, help="held-out views scored (the MLP renders slowly)")
    ap.add_argument("--mlp-eval-views", type=int, default=2)
    args = ap.parse_args()
    from rawfield.isp import encode
    from rawfield.radiance import RayBatchSource, Trainer, get_preset, render_view
    from rawfield.radiance.losses import psnr

    res: dict = {"date": time.strftime("%Y-%m-%d %H:%M"), "threads": torch.get_num_threads(), "size": args.size}
    res["throughput"] = {n: throughput(n, 8192 if args.quick else 65536) for n in ("fast", "hash", "mlp")}
    budgets = [5, 10] if args.quick else [24, 30, 60, 120, 240]
    res["budgets_s"] = budgets
    if LEGO.exists():
        cams, imgs = load_lego(args.size)
        train_ids = list(range(min(90, len(cams) - 1)))
        test_all = list(range(len(train_ids), len(cams)))
        rays = RayBatchSource.from_frames([cams[i] for i in train_ids], [imgs[i] for i in train_ids])
        aabb = torch.tensor([[-1.5] * 3, [1.5] * 3])
        curves = {}
        for name, preset in (("fast", "fast"), ("mlp", "paper")):
            cfg = get_preset(preset).replace(loss="l2", background=1.0, steps=10**6)  # constant learning rates
            tr = Trainer(cfg, rays, aabb)
            test_ids = test_all[: 2 if args.quick else (args.eval_views if name == "fast" else args.mlp_eval_views)]
            curve, spent = [], 0.0
            for b in budgets:
                t = time.perf_counter()
                while spent + (time.perf_counter() - t) < b:
                    tr.train_step()
                spent += time.perf_counter() - t
                scores = []
                for i in test_ids:
                    out = render_view(tr.model, cams[i], chunk=4096)
                    enc = encode(out["rgb"].clamp(0, 1).permute(2, 0, 1), "srgb").clamp(0, 1)
                    truth = encode(imgs[i].permute(2, 0, 1), "srgb").clamp(0, 1)
                    scores.append(psnr(torch.round(enc * 255) / 255, torch.round(truth * 255) / 255))
                curve.append({"seconds": round(spent, 1), "steps": tr.step, "psnr": float(np.mean(scores)),
                              "views": len(test_ids)})
                print(name, curve[-1], flush=True)
            curves[name] = curve
        res["lego"] = curves
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "radiance_bench.json").write_text(json.dumps(res, indent=2))
    lines = [f"# radiance benchmark ({res['date']}, {res['threads']} threads, lego {args.size}px)", "",
             "| field | fwd+bwd points/s |", "|---|---|"]
    lines += [f"| {k} | {v['points_per_s']:.0f} |" for k, v in res["throughput"].items()]
    if "lego" in res:
        lines += ["", "| field | " + " | ".join(f"{b} s" for b in budgets) + " |", "|---|" + "---|" * len(budgets)]
        for k, c in res["lego"].items():
            lines.append(f"| {k} ({c[0]['views']} views) | "
                         + " | ".join(f"{p['psnr']:.2f} dB ({p['steps']} steps)" for p in c) + " |")
        target = res["lego"]["mlp"][-1]["psnr"]
        hit = next((p for p in res["lego"]["fast"] if p["psnr"] >= target), None)
        lines += ["", f"fast reaches the mlp's {budgets[-1]} s PSNR ({target:.2f} dB) "
                  + (f"at {hit['seconds']} s ({hit['psnr']:.2f} dB, {hit['steps']} steps; first budget point)"
                     if hit else "within none of the budgets")]
    (args.out / "radiance_bench.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
