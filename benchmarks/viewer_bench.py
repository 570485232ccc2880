"""The live viewer's render times (issue 49): the coarse image it shows while the camera moves (target ≤ 0.5 s
for a 160 px run on this CPU) and the full-size image it refines to, through the viewer's own
``Viewer.render`` + ``Viewer.display`` (the path a moving browser camera takes, without the browser), at every
training camera of a run; with the aperture open too (8 lens samples a pixel). Run alone.

    python benchmarks/viewer_bench.py RUN          # a trained run (e.g. rawfield train beer --size 160 ...)
    python benchmarks/viewer_bench.py              # trains beer at 160 px for 60 s first
    python benchmarks/viewer_bench.py RUN --device cuda --out DIR --name NAME   # gpu_check.sh's viewer row
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import ROOT, SHARED, write_results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", nargs="?", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "viewer_bench")
    ap.add_argument("--name", default="viewer_bench", help="the report's file name (OUT/NAME.md, .json)")
    ap.add_argument("--device", default="cpu", help="the viewer's torch device (cpu, cuda)")
    ap.add_argument("--views", type=int, default=0, help="the first N training cameras (0: all; at least 2)")
    ap.add_argument("--pinhole-only", action="store_true", help="skip the open-aperture rows")
    args = ap.parse_args()
    run = args.run
    if run is None:
        run = Path(tempfile.mkdtemp(prefix="viewer_bench_")) / "run"
        subprocess.run([str(Path(sys.executable).with_name("rawfield")), "train", str(SHARED / "multiview" / "beer"),
                        "-o", str(run), "--size", "160", "--seconds", "60"], check=True, capture_output=True)
    import torch

    from rawfield.workflows.viewer import COARSE, Viewer, browser_camera

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    v = Viewer(run, port=port, device=args.device)
    rows, res = [], {}
    try:
        w, h = v.cams[0].width, v.cams[0].height
        fov = 2 * np.arctan(0.5 * h / v.cams[0].fy)
        from scipy.spatial.transform import Rotation

        for aperture in (0.0,) if args.pinhole_only else (0.0, 0.01 * float(v.info.get("far") or 1.0)):
            v.aperture.value = aperture
            for scale in (COARSE, 1.0):
                times = []
                for c in v.cams[: args.views or None]:
                    x, y, z, q = Rotation.from_matrix(c.c2w[:, :3]).as_quat()
                    cam = browser_camera(c.c2w[:, 3], (q, x, y, z), fov, max(1, round(w * scale)),
                                         max(1, round(h * scale)))
                    t0 = time.perf_counter()
                    v.display(v.render(cam))  # display() returns the 8-bit image on the host: the GPU has finished
                    times.append(time.perf_counter() - t0)
                times = times[1:]  # the first call warms up
                key = f"{'coarse' if scale < 1 else 'full'}{'_aperture' if aperture else ''}"
                res[key] = {"size": [cam.width, cam.height], "median_s": float(np.median(times)),
                            "max_s": float(np.max(times)), "views": len(times), "aperture": aperture}
                rows.append(f"| {key} | {cam.width}×{cam.height} | {np.median(times):.3f} | {np.max(times):.3f} | "
                            f"{len(times)} |")
    finally:
        v.stop()
    coarse = res["coarse"]["max_s"]
    where = f"{torch.get_num_threads()} CPU threads" if args.device == "cpu" else f"device {args.device}"
    lines = [f"# Viewer render times ({time.strftime('%Y-%m-%d %H:%M')}, {where}, run `{run}`: {w}×{h} training size)",
             "",
             "`Viewer.render` + `Viewer.display` (the default look) at every training camera, run alone.",
             "", "| image | size | median s | max s | views |", "|---|---|---|---|---|", *rows, "",
             f"Coarse image while moving: max {coarse:.3f} s against the ≤ 0.5 s target: "
             f"**{'hit' if coarse <= 0.5 else 'missed'}**."]
    write_results(args.out, args.name, {"run": str(run), "train_size": [w, h], "device": args.device, **res}, lines)


if __name__ == "__main__":
    main()
