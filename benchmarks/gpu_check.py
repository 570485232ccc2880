"""The device check of ``benchmarks/gpu_check.sh``: one fast-preset training on lego (the built-in
tabletop without ../shared/data) on ``--device``, its held-out PSNR, steps/s and one render's time.

Writes ``benchmarks/results/gpu_check_<device>.{json,md}``. ``--device cpu --steps 60`` is the dry run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from _common import ROOT, write_results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--size", type=int, default=100)
    ap.add_argument("--precision", default="fp32", help="fp32, bf16, fp16 or auto (RadianceConfig.precision)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    from rawfield.bench.data import scene_views
    from rawfield.metrics import srgb8_psnr
    from rawfield.radiance import build_training, get_preset, render_view
    from rawfield.radiance.train import resolve_device

    dev = resolve_device(args.device)
    cams, imgs, tcams, timgs, aabb, name, bg = scene_views(args.size, 90, 10)
    cfg = get_preset("fast").replace(loss="l2", background=bg, steps=args.steps, precision=args.precision)
    tr = build_training(cfg, (cams, imgs), aabb, device=dev)
    if dev.type == "cuda":
        torch.cuda.synchronize()
    t = time.perf_counter()
    tr.train(progress=False)
    if dev.type == "cuda":
        torch.cuda.synchronize()
    train_s = time.perf_counter() - t
    t = time.perf_counter()
    renders = [render_view(tr.model, c)["rgb"] for c in tcams]
    render_s = (time.perf_counter() - t) / len(tcams)
    psnr = float(np.mean([srgb8_psnr(r, im) for r, im in zip(renders, timgs, strict=True)]))
    res = {"date": time.strftime("%Y-%m-%d %H:%M"), "device": str(dev),
           "device_name": torch.cuda.get_device_name(dev) if dev.type == "cuda" else "cpu", "scene": name,
           "size": args.size, "precision": args.precision, "amp_dtype": str(tr.amp),
           "steps": tr.step, "train_s": train_s, "steps_per_s": tr.step / train_s,
           "heldout_psnr_db": psnr, "heldout_views": len(tcams), "render_s_per_view": render_s,
           "torch": torch.__version__}
    lines = [f"# device check ({res['date']}, {res['device_name']}, torch {torch.__version__})", "",
             "| what | value |", "|---|---|"] + [f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |"
                                                for k, v in res.items()]
    suffix = "" if args.precision == "fp32" else f"_{args.precision}"
    write_results(args.out, f"gpu_check_{dev.type}{suffix}", res, lines)


if __name__ == "__main__":
    main()
