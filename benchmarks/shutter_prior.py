"""A training setting (default the NLL's prior noise, ``RadianceConfig.nll_prior_noise``) chosen on a
validation split of the shutter bench's training frames: each candidate trained on the rest of a column's
noisy training captures and scored by its error on the validation frames' own noisy data
(:func:`rawfield.bench.shutter.select_cue_weights`: no clean image, no held-out view used).

``python benchmarks/shutter_prior.py [--scene DIR] [--size 160] [--steps 2000] [--columns 1/60,1/240]
[--candidates 0,1e-2,1e-3,1e-4] [--seconds S] [--methods ROWS] [--set SETTING=VALUE]``:
the scene (default ``../shared/data/multiview/fern``) as
``rawfield bench shutter`` builds it (its split, sensor calibration and captures); ``--seconds``: each
training's budget sets its steps, as the bench's cells' (``rawfield bench shutter --seconds``). Run it alone
(2 cores). Writes ``shutter_prior.{json,md}`` under ``-o``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from _common import ROOT, SHARED, write_results

from rawfield.bench.shutter import SHUTTERS, _calibrate, _scene, select_cue_weights

NLL = "ours (noise-aware NLL)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", type=Path, default=SHARED / "multiview" / "fern")
    ap.add_argument("--size", type=int, default=160)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seconds", type=float, default=None, help="each training's budget (sets the steps)")
    ap.add_argument("--columns", default="1/60,1/240")
    ap.add_argument("--candidates", default="0,1e-2,1e-3,1e-4")
    ap.add_argument("--setting", default="nll_prior_noise", help="the config setting the candidates are of")
    ap.add_argument("--methods", default=NLL, help="rows, comma-separated (default: the NLL)")
    ap.add_argument("--set", action="append", default=[], metavar="SETTING=VALUE",
                    help="a setting of those rows fixed under the candidates (e.g. one chosen before), repeatable")
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "benchmarks" / "results" / "shutter_prior")
    a = ap.parse_args()
    cands = tuple(float(c) for c in a.candidates.split(","))
    methods = tuple(a.methods.split(","))
    fixed = {k: float(v) for k, v in (kv.split("=", 1) for kv in a.set)}
    sc = _scene(a.scene, a.size, None)
    sc["crop"] = max(2, min(sc["size"]) // 32)
    sensor = _calibrate(sc, sc["crop"], 23.33)
    shutters = dict(SHUTTERS)
    t0, rows = time.perf_counter(), {}
    for col in a.columns.split(","):
        sel = select_cue_weights(sc, sensor, shutters[col], a.steps, cands, log=print, setting=a.setting,
                                 methods=methods, seconds=a.seconds, fit_steps=a.seconds is not None,
                                 overrides=dict.fromkeys(methods, fixed) if fixed else None)
        rows[col] = sel
    lines = [f"# `{a.setting}` on {sc['name']}: validation MSE (noisy validation frames, lower is better)", "",
             f"{len(sc['cams'])} training frames (one in eight for validation), {a.size} px, "
             + (f"{a.seconds:g} s" if a.seconds else f"{a.steps} steps") + " a training, "
             + (f"with {', '.join(a.set)}, " if a.set else "")
             + f"{time.perf_counter() - t0:.0f} s in all, run alone", "",
             "| column | " + " | ".join(f"{c:g}" for c in cands) + " | chosen |",
             "|---|" + "---|" * (len(cands) + 1)]
    for col, by_method in rows.items():
        for m, sel in by_method.items():
            lines.append(f"| {col} {m} | " + " | ".join(f"{sel['validation_mse'][c]:.6g}" for c in cands)
                         + f" | {sel['weight']:g} |")
    write_results(a.output, "shutter_prior", {"scene": str(a.scene), "size": a.size, "steps": a.steps,
                                              "seconds": a.seconds, "setting": a.setting, "candidates": cands,
                                              "fixed": fixed, "columns": rows}, lines)


if __name__ == "__main__":
    main()
