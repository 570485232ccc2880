"""SfM depth cues in ``rawfield train`` on a real capture: held-out PSNR against steps and seconds for the
density presets with and without the scene's sparse points as depth cues, and against the cue rays a step.

``python benchmarks/train_cues.py [--scene DIR] [--size 160] [--batches 64 256] [--steps 250 500 1000]
[--seeds 0] [--cues-only]``: the
scene (default ``../shared/data/multiview/beer``: a real phone capture, COLMAP points) at ``--size`` px on the
longer side, 40 training views and 8 held out (:func:`rawfield.bench.data.scene_views`: every k-th frame of the
capture, LLFF practice), the ``fast`` (a box) and ``unbounded`` (scene contraction) presets with the l2 loss on
the linear images; cue rays from the training cameras only (:meth:`rawfield.radiance.cues.DepthCues.from_points`,
as ``rawfield train`` builds them). The points, like the poses, come from COLMAP on every frame of the capture.
Equal step budgets for every row (the lr decays over the last), the same seeds (mean ± std where there
are several), the same held-out views and the same metric (8-bit sRGB PSNR) for every row.
Run it alone (2 cores). Writes ``train_cues.{json,md}`` under ``-o``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from _common import ROOT, SHARED, write_results

from rawfield.bench.data import scene_views, train_curve
from rawfield.bench.shutter import _depth_cues
from rawfield.radiance import get_preset


def _cell(points: list[dict]) -> str:
    """One budget over the seeds: ``psnr (s)`` for one seed, ``mean ± std (s)`` for several."""
    p, t = np.array([q["psnr"] for q in points]), np.mean([q["seconds"] for q in points])
    return f"{p[0]:.2f} ({t:.0f} s)" if len(p) == 1 else f"{p.mean():.2f} ± {p.std():.2f} ({t:.0f} s)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, default=SHARED / "multiview" / "beer")
    ap.add_argument("--size", type=int, default=160)
    ap.add_argument("--steps", type=int, nargs="+", default=[250, 500, 1000])
    ap.add_argument("--batches", type=int, nargs="+", default=[64, 256], help="cue rays a step (depth_batch)")
    ap.add_argument("--presets", nargs="+", default=["unbounded", "fast"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds, one curve each")
    ap.add_argument("--cues-only", action="store_true", help="leave out the rows without cues")
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "benchmarks" / "results")
    a = ap.parse_args()
    cams, imgs, tcams, timgs, aabb, name, bg = scene_views(a.size, 40, 8, a.scene)
    cues = _depth_cues(a.scene, cams)
    if cues is None:
        raise SystemExit(f"{a.scene} has no sparse points to give as depth cues")
    rows, res = [], {"scene": name, "size": a.size, "train_views": len(cams), "held_out": len(tcams),
                     "cue_rays": len(cues), "runs": []}
    for preset in a.presets:
        for batch in ([] if a.cues_only else [None]) + a.batches:
            label = f"{preset}, " + ("no cues" if batch is None else f"cues, {batch} rays a step")
            curves = []
            for seed in a.seeds:
                cfg = get_preset(preset).replace(loss="l2", background=bg, depth_batch=batch or 256, seed=seed)
                curve = train_curve(cfg, cams, imgs, aabb, tcams, timgs, a.steps,
                                    cues=None if batch is None else cues)
                curve[-1].pop("model")
                curves.append(curve)
                res["runs"].append({"label": label, "preset": preset, "depth_batch": batch, "seed": seed,
                                    "curve": curve})
            rows.append(f"| {label} | " + " | ".join(_cell([c[i] for c in curves]) for i in range(len(a.steps))) + " |")
            print(rows[-1], flush=True)
    lines = [f"# SfM depth cues in training: {name} at {a.size} px ({len(cams)} views, {len(tcams)} held out, "
             f"{len(cues)} cue rays)", "",
             "Held-out PSNR (8-bit sRGB, dB) after equal step budgets, training seconds in brackets (2-core CPU, "
             f"seeds {', '.join(map(str, a.seeds))}, l2 loss).", "",
             "| preset, cues | " + " | ".join(f"{s} steps" for s in a.steps) + " |",
             "|---" * (len(a.steps) + 1) + "|", *rows]
    write_results(a.out / "train_cues", "train_cues", res, lines)


if __name__ == "__main__":
    main()
