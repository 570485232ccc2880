"""ISP benchmark: demosaic and develop speed (ms/MP) next to rawpy/LibRaw, and Kodak24 CPSNR.

Run: ``python benchmarks/isp_bench.py [--quick] [--out benchmarks/results]``. Everything is
measured in this one run, anchors included (absolute times drift between runs; ratios are what
to compare). Writes ``isp_bench.json`` and ``isp_bench.md``.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from _common import ROOT, SHARED, best_of, write_results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="4 MP mosaic, 3 Kodak images")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    import rawpy

    from rawfield.bench.data import rawpy_postprocess
    from rawfield.capture import read_raw
    from rawfield.isp import DEMOSAIC_METHODS, demosaic, develop
    from rawfield.sim.charts import reference_chart, write_synthetic_dng

    h, w = (1632, 2448) if args.quick else (4000, 6000)
    mp = h * w / 1e6
    repeats = 1 if not args.quick else 2
    results: dict = {"machine": {"platform": platform.platform(), "cpu_threads": torch.get_num_threads(),
                                 "torch": torch.__version__, "rawpy": rawpy.__version__,
                                 "libraw": ".".join(map(str, rawpy.libraw_version))},
                     "date": time.strftime("%Y-%m-%d %H:%M"), "megapixels": mp}
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        dng = write_synthetic_dng(Path(tmp) / "bench.dng", reference_chart(h, w))
        raw = read_raw(dng)
        x = raw.normalised()
        speed = {}
        for name in DEMOSAIC_METHODS:
            with torch.no_grad():
                speed[f"demosaic {name}"] = best_of(lambda n=name: demosaic(x, "RGGB", n), repeats) / mp * 1e3
        for name in DEMOSAIC_METHODS:
            speed[f"develop (read + {name} + 8-bit sRGB)"] = best_of(
                lambda n=name: develop(read_raw(dng), demosaic=n), repeats) / mp * 1e3
        wb = list(raw.metadata.as_shot_wb) + [raw.metadata.as_shot_wb[1]]

        def libraw(alg):
            rawpy_postprocess(dng, alg, wb)

        speed["anchor: rawpy postprocess AHD (8-bit sRGB)"] = best_of(
            lambda: libraw("AHD"), repeats) / mp * 1e3
        speed["anchor: rawpy postprocess LINEAR (8-bit sRGB)"] = best_of(
            lambda: libraw("LINEAR"), repeats) / mp * 1e3
    results["ms_per_mp"] = speed
    ahd = speed["anchor: rawpy postprocess AHD (8-bit sRGB)"]
    results["ratio_vs_rawpy_ahd"] = {k: ahd / v for k, v in speed.items() if k.startswith("develop")}

    if (SHARED / "demosaic" / "kodak24").exists():
        from rawfield.bench.data import demosaic_cpsnr, kodak_images
        from rawfield.bench.isp import demosaic_methods

        methods = demosaic_methods()  # ours and every installed anchor, shared with `rawfield bench`
        scores = demosaic_cpsnr(methods, kodak_images(3 if args.quick else 24))
        results["kodak24_cpsnr_db"] = {k: float(np.mean(v)) for k, v in scores.items()}
        results["kodak24_images"] = 3 if args.quick else 24

    lines = [f"# ISP benchmark ({results['date']}, {mp:.1f} MP synthetic mosaic, "
             f"{results['machine']['cpu_threads']} threads, torch {torch.__version__}, "
             f"LibRaw {results['machine']['libraw']})", "", "| what | ms/MP | rawpy AHD / this |", "|---|---|---|"]
    for k, v in speed.items():
        lines.append(f"| {k} | {v:.1f} | {ahd / v:.2f} |")
    if "kodak24_cpsnr_db" in results:
        lines += ["", f"Kodak24 CPSNR (RGGB re-mosaic of the 8-bit sRGB truth, 10 px crop, "
                  f"{results['kodak24_images']} images):", "", "| method | dB |", "|---|---|"]
        lines += [f"| {k} | {v:.2f} |" for k, v in results["kodak24_cpsnr_db"].items()]
    write_results(args.out, "isp_bench", results, lines)


if __name__ == "__main__":
    main()
