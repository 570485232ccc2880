"""Does the merge's spatial step (HDR+ §5) ever lower PSNR against the temporal merge alone (issue 48)?
Through the user's path: ``rawfield simulate IMAGE --frames 8 --iso ISO --shake S
--seed 5 --clean`` once per burst, then ``rawfield merge --reference 0`` with the default spatial step and with
``--spatial 0``, both read back and scored on the mosaic against the clean capture of frame 0
(:func:`rawfield.bench.merge.cli_row`'s scoring). Run alone.

    python benchmarks/merge_spatial.py [--images kodim01,...] [--isos 100,800,3200] [--shakes 0,2,5]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import ROOT, write_results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", default="kodim01,kodim02,kodim03,kodim04,kodim05,kodim06")
    ap.add_argument("--isos", default="100,800,3200")
    ap.add_argument("--shakes", default="0,2,5")
    ap.add_argument("--name", default="merge_spatial")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    from rawfield.bench.data import KODAK
    from rawfield.bench.merge import _mosaic_psnr, read_mosaic
    from rawfield.workflows.merge import merge
    from rawfield.workflows.simulate import simulate

    rows, t0 = [], time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.images.split(","):
            for iso in (float(v) for v in args.isos.split(",")):
                for shake in (float(v) for v in args.shakes.split(",")):
                    work = Path(tmp) / f"{name}_{iso:g}_{shake:g}"
                    sim = simulate(KODAK / f"{name}.png", work / "burst", frames=8, iso=iso, seed=5, shake=shake,
                                   clean=True)
                    clean = read_mosaic(sim["clean"][0])
                    single = _mosaic_psnr(read_mosaic(sim["files"][0]), clean)
                    got = {}
                    for label, kw in (("spatial", {}), ("temporal", {"spatial": 0.0})):
                        merge(work / "burst", work / f"{label}.dng", reference="0", **kw)
                        got[label] = _mosaic_psnr(read_mosaic(work / f"{label}.dng"), clean)
                    rows.append({"image": name, "iso": iso, "shake": shake, "reference": single, **got,
                                 "diff": got["spatial"] - got["temporal"]})
                    print(f"{name} ISO {iso:g} shake {shake:g}: {got['spatial'] - got['temporal']:+.3f} dB", flush=True)
    diffs = [r["diff"] for r in rows]
    lower = [r for r in rows if r["diff"] < 0]
    lines = [f"# The spatial step against the temporal merge alone ({time.strftime('%Y-%m-%d %H:%M')})", "",
             f"`python benchmarks/merge_spatial.py --images {args.images} --isos {args.isos} --shakes {args.shakes}"
             + "` (the spatial step at its default strength); 8 frames, seed 5, `--reference 0`; PSNR dB on the "
             "mosaic (16 px crop) against frame 0's "
             f"clean capture; {time.perf_counter() - t0:.0f} s.", "",
             "| image | ISO | shake px | reference | temporal only | with the spatial step | difference dB |",
             "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['image']} | {r['iso']:g} | {r['shake']:g} | {r['reference']:.2f} | {r['temporal']:.2f} | "
              f"{r['spatial']:.2f} | {r['diff']:+.3f} |" for r in rows]
    lines += ["", f"Target (never lower at ISO ≤ 3200): {len(lower)} of {len(rows)} rows lower"
              + (f", worst {min(diffs):+.3f} dB" if lower else "") + f"; mean {np.mean(diffs):+.3f} dB, "
              f"best {max(diffs):+.3f} dB — {'hit' if not lower else 'missed'}."]
    write_results(args.out / args.name, args.name, {"rows": rows}, lines)


if __name__ == "__main__":
    main()
