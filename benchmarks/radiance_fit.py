"""Radiance fields on real captures through the command line a user types (issue 46): for each case,
``rawfield train SCENE -o RUN [--size PX] [--seconds S | --steps N] [...]`` then ``rawfield eval RUN --json``,
each a fresh process run alone; the held-out and training scores, the steps reached and the seconds go to
``benchmarks/results/radiance_fit/<name>.json`` and a line of ``radiance_fit.md``.

    python benchmarks/radiance_fit.py fern --size 504 --seconds 1200
    python benchmarks/radiance_fit.py beer --size 160 --seconds 600
    python benchmarks/radiance_fit.py beer --size 160 --steps 2000 --name beer_2000
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, SHARED

from rawfield.bench.report import source_commit

BIN = Path(sys.executable).with_name("rawfield")


def run_case(scene: str, name: str, extra: list[str], out: Path, keep: Path | None = None) -> dict:
    folder = SHARED / "multiview" / scene if not Path(scene).is_dir() else Path(scene)
    run = Path(tempfile.mkdtemp(prefix=f"fit_{name}_")) / "run"
    train_cmd = ["rawfield", "train", str(folder), "-o", str(run), *extra]
    t0 = time.perf_counter()
    res = subprocess.run([str(BIN), *train_cmd[1:]], capture_output=True, text=True)
    train_s = time.perf_counter() - t0
    if res.returncode:
        raise SystemExit(f"{' '.join(train_cmd)} failed:\n{res.stdout[-2000:]}{res.stderr[-2000:]}")
    ev = subprocess.run([str(BIN), "eval", str(run), "--json"], capture_output=True, text=True, check=True)
    doc = json.loads(ev.stdout)
    info = json.loads((run / "run.json").read_text())
    shown = ["rawfield", "train", f"../shared/data/multiview/{scene}" if not Path(scene).is_dir() else scene, "-o",
             "RUN", *extra]
    rec = {"name": name, "scene": scene, "command": " ".join(shown),
           "eval_command": "rawfield eval RUN --json", "commit": source_commit(),
           "date": time.strftime("%Y-%m-%d %H:%M"), "train_wall_s": round(train_s, 1),
           "steps": info["config"]["steps"], "batch_rays": info["config"]["batch_rays"],
           "samples": info["config"]["coarse_samples"], "grid": info["config"]["grid_resolution"],
           "preset": info["preset"], "capture": info["capture"], "space": info["space"],
           "train_size": info["train_size"], "test_frames": info["test_frames"],
           "test": doc["test"]["mean"], "train": doc["train"]["mean"], "gap_db": doc.get("gap_db"),
           "views": doc["test"]["views"], "train_log_tail": res.stdout.strip().splitlines()[-3:]}
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(rec, indent=2))
    for png in sorted((run / "eval").glob("test_*.png"))[:1]:  # one side-by-side panel per case
        shutil.copy(png, out / f"{name}_{png.name}")
    if keep is not None:
        shutil.copytree(run, keep, dirs_exist_ok=True)
    line = (f"| {name} | `{rec['command']}` | {rec['steps']} | {rec['train_wall_s']:.0f} | "
            f"{rec['test']['psnr']:.2f} | {rec['test']['psnr_affine']:.2f} | {rec['test']['ssim']:.3f} | "
            f"{rec['train']['psnr']:.2f} | {rec['space']['kind']} | {rec['commit'][:7]} | {rec['date']} |")
    with open(out / "runs.md", "a") as f:
        f.write(line + "\n")
    print(line)
    return rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", help="a folder of ../shared/data/multiview (fern, beer, lego) or a path")
    ap.add_argument("--name", default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "radiance_fit")
    ap.add_argument("--keep", type=Path, default=None, help="copy the run folder here")
    args, extra = ap.parse_known_args()
    run_case(args.scene, args.name or args.scene, extra, args.out, args.keep)


if __name__ == "__main__":
    main()
