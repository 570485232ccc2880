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
import time
from pathlib import Path

import torch
from _common import ROOT, write_results


def throughput(name: str, points: int = 65536) -> dict[str, float]:
    from rawfield.radiance.model import field_for, get_preset

    cfg = get_preset("paper" if name == "mlp" else "fast").replace(field=name)
    f = field_for(cfg, torch.tensor([[-1.5] * 3, [1.5] * 3]))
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--size", type=int, default=100)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--eval-views", type=int, default=10, help="held-out views scored (the MLP renders slowly)")
    ap.add_argument("--mlp-eval-views", type=int, default=2)
    args = ap.parse_args()
    from rawfield.bench.data import LEGO, scene_views, train_curve
    from rawfield.radiance import get_preset

    res: dict = {"date": time.strftime("%Y-%m-%d %H:%M"), "threads": torch.get_num_threads(), "size": args.size}
    res["throughput"] = {n: throughput(n, 8192 if args.quick else 65536) for n in ("planes", "hash", "mlp")}
    budgets = [5, 10] if args.quick else [24, 30, 60, 120, 240]
    res["budgets_s"] = budgets
    if LEGO.exists():  # views 0–89 train, the last 10 held out
        cams, imgs, tcams, timgs, aabb, _, _ = scene_views(args.size, 90, 10, LEGO)
        curves = {}
        for name, preset in (("fast", "fast"), ("mlp", "paper")):
            cfg = get_preset(preset).replace(loss="l2", background=1.0, steps=10**6)  # constant learning rates
            n = 2 if args.quick else (args.eval_views if name == "fast" else args.mlp_eval_views)
            curve = train_curve(cfg, cams, imgs, aabb, tcams[:n], timgs[:n], budgets,
                                log=lambda p, name=name: print(name, p, flush=True))
            curve[-1].pop("model")
            curves[name] = curve
        res["lego"] = curves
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
    write_results(args.out, "radiance_bench", res, lines)


if __name__ == "__main__":
    main()
