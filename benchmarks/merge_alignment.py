"""Burst alignment against the motion ``rawfield simulate`` recorded (issue #48): the DNGs a user merges,
aligned as ``rawfield merge`` aligns them, each tile's displacement compared with the true translation +
roll at its centre. Per image × ISO × shake: the median error over the alternates (full-resolution px),
the worst frame's median, and the share of tiles off by more than 1 px (outliers).

    python benchmarks/merge_alignment.py [-o benchmarks/results/merge_alignment]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch
from _common import ROOT, write_results

from rawfield.bench.data import KODAK


def errors(image: Path, work: Path, iso: float, shake: float, frames: int = 8, seed: int = 5) -> np.ndarray:
    """Per alternate frame: (median error px, outlier share)."""
    from rawfield.bench.merge import read_mosaic
    from rawfield.capture import read_raw
    from rawfield.isp.merge import _align_all, to_planes
    from rawfield.sim.sources import motion_displacement
    from rawfield.workflows.merge import _site_noise
    from rawfield.workflows.simulate import simulate

    sim = simulate(image, work, frames=frames, iso=iso, seed=seed, shake=shake)
    mos = torch.from_numpy(np.stack([read_mosaic(f) for f in sim["files"]])).float()
    shot, read, _ = _site_noise(read_raw(sim["files"][0]), None)  # the DNG NoiseProfile, as the merge reads it
    disps, _ = _align_all(to_planes(mos), 0, 16, subpixel="lk", noise=(shot, read))
    h, w = mos.shape[-2:]
    out = []
    for z in range(1, frames):
        d = disps[z].numpy() * 2
        ty, tx = d.shape[:2]
        ys, xs = np.meshgrid((np.arange(ty) + 0.5) * 32 - 0.5, (np.arange(tx) + 0.5) * 32 - 0.5, indexing="ij")
        e = np.linalg.norm(d - motion_displacement(sim["motion"][z], ys, xs, h, w), axis=-1)
        out.append((float(np.median(e)), float((e > 1).mean())))
    return np.asarray(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "benchmarks" / "results" / "merge_alignment")
    args = ap.parse_args()
    images = sorted(KODAK.glob("kodim*.png"))[:6] + sorted(KODAK.glob("kodim19.png"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for im in images:
            for iso in (800, 3200):
                for shake in (1.0, 2.0, 5.0):
                    e = errors(im, Path(tmp) / f"{im.stem}_{iso}_{shake}", iso, shake)
                    rows.append({"image": im.stem, "iso": iso, "shake": shake, "median_px": float(np.median(e[:, 0])),
                                 "worst_frame_median_px": float(e[:, 0].max()), "outliers": float(e[:, 1].mean())})
    lines = ["# Burst alignment against simulate's recorded motion", "",
             "`python benchmarks/merge_alignment.py` — 8-frame bursts (seed 5, `--shutter auto`), the DNGs read "
             "back, aligned as `rawfield merge` aligns them (tiles of 16 plane px, Lucas–Kanade, the field "
             "regularised); error = |found − true| at each tile centre, full-resolution px. Target: median ≤ 0.2 px.",
             "", "| image | ISO | shake σ px | median error px | worst frame's median | tiles off > 1 px |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {r['image']} | {r['iso']} | {r['shake']:g} | {r['median_px']:.3f} | {r['worst_frame_median_px']:.3f} "
              f"| {100 * r['outliers']:.1f}% |" for r in rows]
    worst = max(r["worst_frame_median_px"] for r in rows)
    verdict = "HIT" if worst <= 0.2 else "MISS"
    lines += ["", f"Worst frame's median over all rows: {worst:.3f} px (target ≤ 0.2: {verdict})."]
    write_results(args.out, "merge_alignment", {"rows": rows}, lines)


if __name__ == "__main__":
    main()
