"""Radiance benchmark: field throughput, and held-out PSNR against training steps and seconds on lego.

1. forward+backward points/s of each field (``planes``, ``hash``, the paper ``mlp``);
2. lego at ``--size`` px (../shared/data/multiview/lego; views 0–89 train, 90–99 held out, white
   background): each model trained to the same cumulative step budgets ``--steps`` (the learning
   rate decays over the last one), PSNR (sRGB, 8-bit) on the same held-out views after each, with
   seconds and steps/s. ``--models fast,mlp`` adds the paper MLP set up to train (256 rays × 64+64
   samples, a transparent start), trained to its own budgets ``--mlp-steps`` (default: ``--steps``);
   the markdown then states, on each model's own curve, the seconds to reach the MLP's best PSNR.
``--target DB`` states, on each curve, the seconds to reach DB. ``--quick`` uses tiny budgets. ``--device``
trains and renders there (auto: CUDA when present; every model on the same device, so the seconds
compare); ``benchmarks/gpu_check.sh --mlp-curve`` runs the curves to convergence on a GPU. Writes
``radiance_bench.json`` and ``radiance_bench.md``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from _common import ROOT, write_results


def throughput(name: str, points: int = 65536, device: torch.device | None = None) -> dict[str, float]:
    from rawfield.radiance.config import get_preset
    from rawfield.radiance.model import field_for

    dev = device or torch.device("cpu")
    cfg = get_preset("paper" if name == "mlp" else "fast").replace(field=name)
    with dev:  # the field and its inputs on the device
        f = field_for(cfg, torch.tensor([[-1.5] * 3, [1.5] * 3]))
        x = torch.rand(points, 3) * 3 - 1.5
        d = torch.nn.functional.normalize(torch.randn(points, 3), dim=-1)
    opt = torch.optim.Adam(f.parameters(), 1e-3)
    times = []
    for _ in range(3):
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        t = time.perf_counter()
        s, c = f(x, d)
        (s.mean() + c.mean()).backward()
        opt.step()
        opt.zero_grad()
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        times.append(time.perf_counter() - t)
    return {"points_per_s": points / min(times)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--size", type=int, default=100)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--views", type=int, default=10, help="held-out views scored, the same for every model")
    ap.add_argument("--steps", default="500,1000,2000,4000,6000", help="cumulative step budgets")
    ap.add_argument("--mlp-steps", default=None, help="the MLP's own cumulative step budgets (default: --steps)")
    ap.add_argument("--models", default="fast", help="fast and/or mlp, comma-separated")
    ap.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda[:N], mps")
    ap.add_argument("--target", type=float, default=None,
                    help="PSNR dB: also state the seconds each curve needs to reach it (linear between points)")
    args = ap.parse_args()
    from rawfield.bench.data import LEGO, scene_views, seconds_to, train_curve
    from rawfield.radiance import get_preset
    from rawfield.radiance.train import resolve_device

    dev = resolve_device(args.device)
    res: dict = {"date": time.strftime("%Y-%m-%d %H:%M"), "threads": torch.get_num_threads(), "size": args.size,
                 "device": str(dev), "device_name": torch.cuda.get_device_name(dev) if dev.type == "cuda" else "cpu"}
    res["throughput"] = {n: throughput(n, 8192 if args.quick else 65536, dev) for n in ("planes", "hash", "mlp")}
    budgets = [20, 40] if args.quick else [int(v) for v in args.steps.split(",")]
    own = {"mlp": [int(v) for v in args.mlp_steps.split(",")]} if args.mlp_steps and not args.quick else {}
    res["budgets_steps"] = {name: own.get(name, budgets) for name in args.models.split(",")}
    models = {"fast": get_preset("fast").replace(loss="l2", background=1.0),
              "mlp": get_preset("paper").replace(loss="l2", background=1.0, batch_rays=256, coarse_samples=64,
                                                 fine_samples=64, density_shift=-5.0)}
    if LEGO.exists():  # views 0–89 train, the last 10 held out
        cams, imgs, tcams, timgs, aabb, _, _ = scene_views(args.size, 90, 10, LEGO)
        n = 2 if args.quick else args.views
        curves = {}
        for name in args.models.split(","):
            curve = train_curve(models[name], cams, imgs, aabb, tcams[:n], timgs[:n], res["budgets_steps"][name],
                                log=lambda p, name=name: print(name, p, flush=True), device=str(dev))
            cfg = curve[-1].pop("model").cfg  # as trained: `fast` sized to the frames (RadianceConfig.size_reference)
            curve[0]["sampling"] = {"coarse_samples": cfg.coarse_samples, "fine_samples": cfg.fine_samples,
                                    "grid_resolution": cfg.grid_resolution if cfg.field != "mlp" else None}
            curves[name] = curve
        res["lego"] = curves
    where = res["device_name"] if dev.type == "cuda" else f"{res['threads']} threads"
    lines = [f"# radiance benchmark ({res['date']}, {where}, lego {args.size}px)", "",
             "| field | fwd+bwd points/s |", "|---|---|"]
    lines += [f"| {k} | {v['points_per_s']:.0f} |" for k, v in res["throughput"].items()]
    if "lego" in res:
        cols = max(len(c) for c in res["lego"].values())
        same = len({tuple(b) for b in res["budgets_steps"].values()}) == 1
        head = [f"{b} steps" for b in budgets] if same else [f"point {i + 1}" for i in range(cols)]
        lines += ["", "| model | " + " | ".join(head) + " |", "|---|" + "---|" * cols]
        for k, c in res["lego"].items():
            lines.append(f"| {k} ({c[0]['views']} views) | "
                         + " | ".join((f"{p['steps']} steps: " if not same else "")
                                      + f"{p['psnr']:.2f} dB ({p['seconds']:.0f} s, {p['steps_per_s']:.1f} steps/s)"
                                      for p in c) + " |" * (1 + cols - len(c)))
        lines.append("")
        for k, c in res["lego"].items():
            s = c[0]["sampling"]
            grid = f", grid {s['grid_resolution']}³" if s["grid_resolution"] else ""
            lines.append(f"{k} as trained: {s['coarse_samples']} + {s['fine_samples']} samples per ray{grid}")
        if args.target is not None:
            for k, c in res["lego"].items():
                t = seconds_to(c, args.target)
                lines.append(f"\n{k} reaches {args.target:.2f} dB at "
                             + (f"{t:.0f} s on its curve" if t is not None else "no point of its curve"))
        if "mlp" in res["lego"] and "fast" in res["lego"]:
            target = max(p["psnr"] for p in res["lego"]["mlp"])
            t_f, t_m = seconds_to(res["lego"]["fast"], target), seconds_to(res["lego"]["mlp"], target)
            lines += ["", f"to the MLP's best PSNR ({target:.2f} dB): mlp {t_m:.0f} s, fast "
                      + (f"{t_f:.1f} s ({t_m / t_f:.0f}× sooner)" if t_f else "never within its budget")]
    write_results(args.out, "radiance_bench", res, lines)


if __name__ == "__main__":
    main()
