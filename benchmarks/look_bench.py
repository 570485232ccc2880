"""The default look against rawpy's on skies pushed over white (issue 49), through ``rawfield develop`` (the
command a user types).

Six Kodak images with sky (kodim03, 13, 16, 20, 21, 22) are unprocessed to camera raw (the default camera's
colour matrix), scaled so their 99.5th-percentile raw value sits at 0.9 of white, mosaicked (RGGB, 16-bit) and
written as DNGs with BaselineExposure 0, +1.5 and +3 (``write_dng``). Each is developed by ``rawfield develop
FOLDER -o OUT`` (the default look; ``--tonemap T`` for the others) and by rawpy's default ``postprocess()``
(which ignores BaselineExposure and auto-brightens). Measured over the pixels whose scene-linear luminance is
in the image's top 10% (the sky and the brightest clouds): the standard deviation of the output's 8-bit luma
(Rec. 709 weights on the encoded values), ours against rawpy's, and the fraction of clipped pixels (a channel at
255). Targets: ≥ 0.8× rawpy's standard deviation, ≤ 1.5% clipped. The median luma of the shared raws developed
by default is recorded beside, with the medians of the look before the change (``baseline_median_luma``, carried
from the first recorded run; the regression check of ``tests/isp/test_look.py`` reads it). Run alone.

    python benchmarks/look_bench.py [--tonemap auto,agx,none]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import ROOT, SHARED, write_results

IMAGES = ("kodim03", "kodim13", "kodim16", "kodim20", "kodim21", "kodim22")
BASELINES = (0.0, 1.5, 3.0)
LUMA = np.array([0.2126, 0.7152, 0.0722])
SHARED_RAWS = ("canon550d_colorchecker.dng", "kodak_dc50.kdc", "edge/lg_g4_linear_lossy.dng",
               "edge/nikon_coolscan_rgb.nef")
BIN = Path(sys.executable).with_name("rawfield")


def make_dngs(folder: Path, images: tuple[str, ...] = IMAGES) -> dict[str, np.ndarray]:
    """The DNGs (``<image>_b<B>.dng``) of ``images`` and each one's top-10% mask of scene-linear luminance."""

    from rawfield.capture.dng import write_dng
    from rawfield.imageio import load_linear
    from rawfield.isp.unprocess import unprocess
    from rawfield.sim.sensor import Sensor

    xyz_to_cam = Sensor().xyz_to_camera
    folder.mkdir(parents=True, exist_ok=True)
    masks = {}
    for name in images:
        lin = load_linear(SHARED / "demosaic" / "kodak24" / f"{name}.png")  # (3, H, W) linear sRGB
        lum = np.einsum("c,chw->hw", LUMA, lin.numpy())
        masks[name] = lum >= np.percentile(lum, 90)
        raw, neutral = unprocess(lin[None], xyz_to_camera=xyz_to_cam, cfa="RGGB")
        raw = raw[0, 0].numpy()
        raw = raw * (0.9 / max(float(np.percentile(raw, 99.5)), 1e-6))
        counts = np.round(np.clip(raw, 0, 1) * 65535).astype(np.uint16)
        for b in BASELINES:
            write_dng(folder / f"{name}_b{b:g}.dng", counts, cfa="RGGB", white_level=65535, as_shot_neutral=neutral,
                      color_matrix=xyz_to_cam, baseline_exposure=b)
    return masks


def luma8(img: np.ndarray) -> np.ndarray:
    return np.einsum("c,hwc->hw", LUMA, img[..., :3].astype(np.float64) / 255.0)


def rawpy_default(path: Path) -> np.ndarray:
    import rawpy

    with rawpy.imread(str(path)) as r:
        return r.postprocess()


def develop_all(folder: Path, out: Path, tonemap: str) -> None:
    cmd = [str(BIN), "develop", str(folder), "-o", str(out), "--overwrite"]
    if tonemap != "auto":
        cmd += ["--tonemap", tonemap]
    subprocess.run(cmd, check=True, capture_output=True, text=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tonemap", default="auto", help="comma-separated tone curves to measure (auto: the default)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    from rawfield.imageio import read_image

    tmp = Path(tempfile.mkdtemp(prefix="look_bench_"))
    masks = make_dngs(tmp / "dngs")
    ref = {}
    for name in IMAGES:
        for b in BASELINES:
            img = rawpy_default(tmp / "dngs" / f"{name}_b{b:g}.dng")
            ref[name, b] = (float(luma8(img)[masks[name]].std()), float((img >= 255).any(-1).mean()))
    results, lines = {"images": list(IMAGES), "baselines": list(BASELINES), "rawpy": {}}, []
    for (name, b), (sd, clip) in ref.items():
        results["rawpy"][f"{name}_b{b:g}"] = {"std": sd, "clipped": clip}
    for tm in args.tonemap.split(","):
        out = tmp / f"out_{tm}"
        t0 = time.perf_counter()
        develop_all(tmp / "dngs", out, tm)
        secs = time.perf_counter() - t0
        per = {}
        for name in IMAGES:
            for b in BASELINES:
                img = read_image(out / f"{name}_b{b:g}.png")[0]
                sd, clip = float(luma8(img)[masks[name]].std()), float((img >= 255).any(-1).mean())
                per[f"{name}_b{b:g}"] = {"std": sd, "clipped": clip, "ratio": sd / max(ref[name, b][0], 1e-9)}
        results[tm] = {"per_image": per, "develop_s": secs}
        lines += [f"### `--tonemap {tm}`" + (" (the default)" if tm == "auto" else ""), "",
                  "| BaselineExposure | highlight luma std / rawpy's (min, mean over images) | clipped % (max) | "
                  "target ≥ 0.8×, ≤ 1.5% |", "|---|---|---|---|"]
        for b in BASELINES:
            r = [per[f"{n}_b{b:g}"]["ratio"] for n in IMAGES]
            c = [per[f"{n}_b{b:g}"]["clipped"] * 100 for n in IMAGES]
            ok = min(r) >= 0.8 and max(c) <= 1.5
            lines.append(f"| {b:+g} | {min(r):.2f}, {np.mean(r):.2f} | {max(c):.2f} | {'hit' if ok else 'missed'} |")
        lines.append("")
    medians = {}
    for rel in SHARED_RAWS:
        f = SHARED / "raw" / rel
        if f.is_file():
            o = tmp / "shared"
            subprocess.run([str(BIN), "develop", str(f), "-o", str(o), "--overwrite"], check=True, capture_output=True)
            medians[rel] = float(np.median(luma8(read_image(o / f"{f.stem}.png")[0])))
    results["shared_raw_median_luma"] = medians
    prev = args.out / "look_bench" / "look_bench.json"  # the first recorded medians: the look before issue 49's
    old = json.loads(prev.read_text()) if prev.is_file() else {}
    results["baseline_median_luma"] = base = old.get("baseline_median_luma") or {
        "commit": old.get("commit", "this run"), "values": old.get("shared_raw_median_luma", medians)}
    head = [f"# The default look on skies pushed over white ({time.strftime('%Y-%m-%d %H:%M')})", "",
            f"Kodak {', '.join(IMAGES)} unprocessed to DNGs (99.5th percentile at 0.9 of white) with BaselineExposure "
            f"{', '.join(f'{b:+g}' for b in BASELINES)}; `rawfield develop` against rawpy's default `postprocess()` "
            "over each image's top 10% of scene-linear luminance. rawpy (ignores BaselineExposure, auto-brightens): "
            "clipped " + ", ".join(f"{b:+g}: {max(ref[n, b][1] for n in IMAGES) * 100:.2f}%" for b in BASELINES)
            + " (max).", ""]
    tail = [f"Median 8-bit luma of the shared raws, default develop, against the look before (commit "
            f"{base['commit'][:7]}; target within ±5%, `tests/isp/test_look.py`):", "",
            "| raw | median luma | before | change |", "|---|---|---|---|",
            *[f"| {k} | {v:.4f} | {base['values'].get(k, float('nan')):.4f} | "
              f"{(v / base['values'][k] - 1) * 100:+.1f}% |" for k, v in medians.items() if k in base["values"]]]
    write_results(args.out / "look_bench", "look_bench", results, head + lines + tail)


if __name__ == "__main__":
    main()
