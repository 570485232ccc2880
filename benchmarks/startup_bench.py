"""The first file in a second: wall time of fresh processes, ours next to the anchor, same run.

1. one file: ``rawfield develop FILE -o OUT`` (default settings: Menon 2007, as-shot WB, 8-bit sRGB
   PNG plus its JSON sidecar) against a rawpy + OpenImageIO script (``postprocess`` with the camera
   WB, 8-bit, PNG through OpenImageIO) — each a new Python process, as a user runs them;
2. ``rawfield inspect FILE`` (target ≤ 1 s);
3. a 20-file batch: ``rawfield develop FOLDER`` (``--jobs 1`` and the default) against the same
   script looping over the 20 files in one process.

The file is ``../shared/data/raw/canon550d_colorchecker.dng`` (2 MP) when present, else a 2 MP
synthetic DNG. Best of ``--repeats`` runs each, after one warm-up run (numba cache, LUT cache, disk).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, SHARED, write_results

from rawfield.imageio import PNG_FILTER, PNG_LEVEL

SCRIPT_TEMPLATE = '''
import sys
import OpenImageIO as oiio
import rawpy

for src, dst in zip(sys.argv[1::2], sys.argv[2::2]):
    with rawpy.imread(src) as r:
        rgb = r.postprocess(use_camera_wb=True, output_bps=8)
    out = oiio.ImageOutput.create(dst)
    spec = oiio.ImageSpec(rgb.shape[1], rgb.shape[0], 3, "uint8")
    spec.attribute("png:compressionLevel", {level})  # the same zlib level and row filter as rawfield's PNGs
    spec.attribute("png:filter", {filt})
    out.open(dst, spec)
    out.write_image(rgb)
    out.close()
'''
SCRIPT = SCRIPT_TEMPLATE.replace("{level}", str(PNG_LEVEL)).replace("{filt}", str(PNG_FILTER))


def wall(cmd: list[str], repeats: int) -> float:
    """Best wall-clock seconds of ``repeats`` runs of a fresh process (after one warm-up run)."""
    subprocess.run(cmd, check=True, capture_output=True)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--files", type=int, default=20)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    rawfield = str(Path(sys.executable).parent / "rawfield")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src = SHARED / "raw" / "canon550d_colorchecker.dng"
        if not src.is_file():
            from rawfield.sim.charts import reference_chart, write_synthetic_dng

            src = write_synthetic_dng(tmp / "synthetic.dng", reference_chart(1156, 1734))
        script = tmp / "rawpy_develop.py"
        script.write_text(SCRIPT)
        batch = tmp / "batch"
        batch.mkdir()
        for i in range(args.files):
            shutil.copy(src, batch / f"f{i:02d}{src.suffix}")
        pairs = [str(x) for i in range(args.files) for x in (batch / f"f{i:02d}{src.suffix}", tmp / f"r{i:02d}.png")]
        r = args.repeats
        res = {"date": time.strftime("%Y-%m-%d %H:%M"), "file": src.name, "repeats": r, "files": args.files,
               "seconds": {
                   "rawfield develop FILE": wall([rawfield, "develop", str(src), "-o", str(tmp / "o1"),
                                                  "--overwrite"], r),
                   "rawpy + OpenImageIO script, one file": wall([sys.executable, str(script), str(src),
                                                                 str(tmp / "r.png")], r),
                   "rawfield inspect FILE": wall([rawfield, "inspect", str(src)], r),
                   f"rawfield develop FOLDER ({args.files} files, --jobs 1)": wall(
                       [rawfield, "develop", str(batch), "-o", str(tmp / "o2"), "--overwrite", "--jobs", "1"], r),
                   f"rawfield develop FOLDER ({args.files} files, default jobs)": wall(
                       [rawfield, "develop", str(batch), "-o", str(tmp / "o3"), "--overwrite"], r),
                   f"rawpy + OpenImageIO script, {args.files} files": wall([sys.executable, str(script), *pairs], r),
               }}
    s = res["seconds"]
    one = s["rawfield develop FILE"] / s["rawpy + OpenImageIO script, one file"]
    many = s[f"rawfield develop FOLDER ({args.files} files, default jobs)"] / s[
        f"rawpy + OpenImageIO script, {args.files} files"]
    res["ratios"] = {"one file, ours / rawpy script (target <= 1.5)": one,
                     f"{args.files} files, ours (default jobs) / rawpy script": many}
    lines = [f"# start-up benchmark ({res['date']}, {src.name}, best of {r} fresh processes)", "",
             "| what | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in s.items()]
    lines += ["", "| ratio | value |", "|---|---|"] + [f"| {k} | {v:.2f} |" for k, v in res["ratios"].items()]
    write_results(args.out, "startup_bench", res, lines)


if __name__ == "__main__":
    main()
