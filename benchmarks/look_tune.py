"""Choose the default look's settings (issue 49) on Kodak images the look benchmark does not report.

The same measurement as ``look_bench.py`` (DNGs written with ``write_dng`` at BaselineExposure 0, +1.5, +3; the
standard deviation of 8-bit luma over the top 10% of scene-linear luminance, ours against rawpy's default; the
fraction of clipped pixels) on the tuning images ``kodim08, 09, 10, 12``, for a grid of the ``local`` operator's
settings (:func:`rawfield.isp.kernels.local.local_display`: the target of the brightest base, the knee below it in
stops, the detail boost, the roll-off's knee), with the shoulder's floor at 0 (``--stage shoulder``, the second
grid, kept to reproduce its report). ``--stage floor`` (the default, the third) keeps those settings and varies the
shoulder's floor (:data:`~rawfield.isp.kernels.local.LOCAL_FLOOR`) on every Kodak image with sky the look benchmark
does not report (``kodim06, 08, 09, 10, 11, 12, 19, 24``: four tuning images had let a setting meet the margin there
and miss on unseen ones), by the rule below. Each DNG is developed once to scene-linear (``develop(raw,
tonemap="none", encoding="linear", bits=32)``, what the default develop feeds its second pass: the script checks
that the default settings give ``rawfield develop``'s output within one code value), then each setting is applied to
it. The shoulder stage's rule: among the settings with ≤ 1.5% clipped whose minimum ratio over images and baselines
is at least :data:`MARGIN` (the target 0.8 with room for unseen images), the one with the smallest mean ratio (the
least extra contrast on average: the ratio grows without bound with the detail boost, so its largest value is no
rule), whose shared raws' median luma is within ±5% of the look before (``look_bench.json``'s
``baseline_median_luma``). The floor stage's rule: the largest minimum ratio over images and baselines (the floor
trades the mid-tones' brightening at a high BaselineExposure for the sky's contrast; a larger minimum ratio always
costs mid-tone brightening, so the largest one is the rule, not a margin), with the same clipping and median checks;
the mid-tones' brightening is reported beside (the median of the images' display-linear median luma at +1.5 and +3
over that at 0, in stops). Run alone.

    python benchmarks/look_tune.py [--stage floor|shoulder]
"""

from __future__ import annotations

import argparse
import itertools
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import ROOT, SHARED, write_results
from look_bench import BASELINES, SHARED_RAWS, luma8, make_dngs, rawpy_default

TUNE = ("kodim08", "kodim09", "kodim10", "kodim12")
TUNE_FLOOR = ("kodim06", "kodim08", "kodim09", "kodim10", "kodim11", "kodim12", "kodim19", "kodim24")
GRID_FLOOR = {"floor": (0.0, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)}
GRID = {"target": (0.4, 0.5, 0.6), "knee_stops": (1.5, 2.0, 2.5), "detail": (1.0, 1.5, 2.0, 2.5, 3.0),
        "rolloff_knee": (0.9, 0.95)}
"""The second grid: the first (target 0.5–0.7, knee 1–2 stops, detail 1–1.5, roll-off knee 0.8–0.9; git history)
chose target 0.5, knee 2 stops, detail 1.5 and roll-off knee 0.9 by the largest minimum ratio, at two of its edges.
"""
MARGIN = 1.0
"""The smallest minimum ratio on the tuning images a chosen setting needs (the target is 0.8 on the look bench's)."""


def _linear(path: Path) -> np.ndarray:
    from rawfield.capture import read_raw
    from rawfield.isp.process import develop

    return develop(read_raw(path), tonemap="none", encoding="linear", bits=32)


def _encode(lin: np.ndarray, **kw) -> np.ndarray:
    from rawfield.isp.kernels.local import encode_lut, local_display

    return encode_lut(local_display(lin, **kw), "srgb", 8)


def _display_median(img: np.ndarray) -> float:
    """Median display-linear luma of an 8-bit sRGB image (the mid-tones' brightness)."""
    v = img[..., :3].astype(np.float64) / 255.0
    v = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
    return float(np.median(np.einsum("c,hwc->hw", np.array([0.2126, 0.7152, 0.0722]), v)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--top", type=int, default=5, help="settings whose shared-raw medians are checked")
    ap.add_argument("--stage", choices=("floor", "shoulder"), default="floor")
    args = ap.parse_args()
    floor_stage = args.stage == "floor"
    images, grid = (TUNE_FLOOR, GRID_FLOOR) if floor_stage else (TUNE, GRID)
    fixed = {} if floor_stage else {"floor": 0.0}
    from rawfield.capture import read_raw
    from rawfield.isp.process import develop

    tmp = Path(tempfile.mkdtemp(prefix="look_tune_"))
    masks = make_dngs(tmp, images)
    cases = []
    for name in images:
        for b in BASELINES:
            path = tmp / f"{name}_b{b:g}.dng"
            lin = _linear(path)
            default = develop(read_raw(path))
            assert np.abs(_encode(lin).astype(int) - default.astype(int)).max() <= 1, "not the default develop's path"
            cases.append((name, b, lin, float(luma8(rawpy_default(path))[masks[name]].std())))
    rows = []
    t0 = time.perf_counter()
    for values in itertools.product(*grid.values()):
        kw = dict(zip(grid, values))
        ratios, clips, mids = [], [], {}
        for name, b, lin, ref in cases:
            img = _encode(lin, **kw, **fixed)
            ratios.append(float(luma8(img)[masks[name]].std()) / ref)
            clips.append(float((img >= 255).any(-1).mean()))
            mids[name, b] = _display_median(img)
        lift = {f"{b:+g}": float(np.median([np.log2(mids[n, b] / mids[n, 0.0]) for n in images]))
                for b in BASELINES if b}
        rows.append({**kw, "min_ratio": min(ratios), "mean_ratio": float(np.mean(ratios)),
                     "max_clipped": max(clips), "ratios": ratios, "midtone_lift_stops": lift})
    grid_s = time.perf_counter() - t0
    ok = sorted((r for r in rows if r["max_clipped"] <= 0.015), key=lambda r: -r["min_ratio"])
    prev = json.loads((args.out / "look_bench" / "look_bench.json").read_text())["baseline_median_luma"]["values"]
    lins = {rel: _linear(SHARED / "raw" / rel) for rel in SHARED_RAWS if (SHARED / "raw" / rel).is_file()}

    def medians(r: dict) -> dict:
        if "median_change" not in r:
            kw = {k: r[k] for k in grid}
            r["median_change"] = {rel: float(np.median(luma8(_encode(lin, **kw, **fixed)))) / prev[rel] - 1
                                  for rel, lin in lins.items()}
        return r["median_change"]

    for r in ok[: args.top]:
        medians(r)
    if floor_stage:  # the largest minimum ratio whose shared medians hold
        candidates, rule = ok, "the largest minimum ratio"
    else:
        candidates = sorted((r for r in ok if r["min_ratio"] >= MARGIN), key=lambda r: r["mean_ratio"])
        rule = f"of the settings with a minimum ratio ≥ {MARGIN:g}, the smallest mean ratio"
    chosen = next((r for r in candidates if all(abs(v) <= 0.05 for v in medians(r).values())), None)
    results = {"stage": args.stage, "images": list(images), "baselines": list(BASELINES), "grid": grid,
               "fixed": fixed, "margin": MARGIN, "rows": rows, "grid_s": grid_s, "chosen": chosen}
    cols = list(grid)
    lines = [f"# The default look's settings ({args.stage} stage), chosen on {', '.join(images)} "
             f"({time.strftime('%Y-%m-%d %H:%M')})", "",
             f"Highlight luma std against rawpy's default (min and mean over {len(images)} images × BaselineExposure "
             "0, +1.5, +3) for each setting with ≤ 1.5% clipped, by minimum ratio; the mid-tones' brightening at +1.5 "
             "and +3 over 0 (stops); the shared raws' median luma against the look before for the first few and the "
             f"chosen (target ±5%). Rule: {rule}." + (" Fixed: " + ", ".join(f"{k} {v:g}" for k, v in fixed.items())
                                                       if fixed else ""), "",
             "| " + " | ".join(cols) + " | min ratio | mean ratio | clipped max % | mid-tone lift | shared medians |",
             "|" + "---|" * (len(cols) + 5)]
    for r in ok:
        med = ", ".join(f"{v * 100:+.1f}%" for v in r.get("median_change", {}).values()) or "—"
        lift = ", ".join(f"{k}: {v:+.2f}" for k, v in r["midtone_lift_stops"].items())
        lines.append("| " + " | ".join(f"{r[c]:g}" for c in cols) + f" | {r['min_ratio']:.3f} | {r['mean_ratio']:.3f}"
                     f" | {r['max_clipped'] * 100:.2f} | {lift} | {med} |")
    lines += ["", "Chosen: " + (", ".join(f"{c} {chosen[c]:g}" for c in cols)
                                + f" (minimum ratio {chosen['min_ratio']:.3f}, mean {chosen['mean_ratio']:.3f})"
                                if chosen else "no setting keeps the medians")]
    name = "look_tune_floor" if floor_stage else "look_tune"
    write_results(args.out / "look_tune", name, results, lines)


if __name__ == "__main__":
    main()
