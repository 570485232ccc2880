"""Develop benchmark: rawfield develop next to rawpy/LibRaw postprocess, in one run.

Measures (``--quick`` shrinks every size):
1. a 24 MP synthetic mosaic and the real Bayer files of ../shared/data/raw: ms/MP of
   ``develop`` (fused bilinear, fused Menon 2007, staged Menon) and of rawpy ``postprocess``
   (AHD and LINEAR, 8-bit sRGB, same white balance), decode excluded and included;
2. Kodak24 CPSNR of the same demosaic methods (the numbers the speed is bought with);
3. a folder of 20 raws through ``develop_batch`` with ``jobs`` 1 and 2 (throughput ratio);
4. peak memory (max RSS of a fresh process) developing one 24 MP raw;
5. the ACES 2.0 OCIO view: OCIO's processor against the baked 3D LUT (ms/MP, code error).
Writes ``develop_bench.json`` and ``develop_bench.md``.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import ROOT, SHARED, best_of, write_results

ACES = "ACES 2.0 - SDR 100 nits (Rec.709)"


def speed_table(path: Path, repeats: int) -> dict[str, float]:
    import rawpy

    from rawfield.bench.data import rawpy_postprocess
    from rawfield.capture import read_raw
    from rawfield.isp import develop

    raw = read_raw(path)
    mp = raw.height * raw.width / 1e6
    wb = [*map(float, raw.metadata.as_shot_wb), float(raw.metadata.as_shot_wb[1])]
    develop(raw, demosaic="bilinear"), develop(raw, demosaic="menon2007")  # compile / warm up
    t: dict[str, float] = {}
    # the headline row is the default develop (Menon 2007, fused); bilinear is its own labelled row
    t["rawfield develop (default: fused menon2007)"] = best_of(lambda: develop(raw), repeats)
    t["rawfield develop --demosaic bilinear (fused)"] = best_of(lambda: develop(raw, demosaic="bilinear"), repeats)
    t["rawfield develop, staged menon2007 (torch)"] = best_of(lambda: develop(raw, demosaic="menon2007", fast=False), 1)
    for alg in ("AHD", "LINEAR"):
        algo = getattr(rawpy.DemosaicAlgorithm, alg)
        with rawpy.imread(str(path)) as r:
            _ = r.raw_image_visible  # decode before timing
            t[f"rawpy postprocess {alg}"] = best_of(lambda r=r, a=algo: r.postprocess(
                demosaic_algorithm=a, user_wb=wb, output_bps=8, no_auto_bright=True), repeats)

    def rawpy_file():
        rawpy_postprocess(path, "AHD", wb)

    t["file→8-bit: rawfield read_raw + develop (default: fused menon2007)"] = best_of(
        lambda: develop(read_raw(path)), repeats)
    t["file→8-bit: rawfield read_raw + develop --demosaic bilinear"] = best_of(
        lambda: develop(read_raw(path), demosaic="bilinear"), repeats)
    t["file→8-bit: rawpy imread + postprocess AHD"] = best_of(rawpy_file, repeats)
    return {k: v / mp * 1e3 for k, v in t.items()}


def kodak_cpsnr(limit: int) -> dict[str, float]:
    """Ours only (the anchors' scores come from isp_bench): torch bilinear and the numba Menon."""
    import torch

    from rawfield.bench.data import demosaic_cpsnr, kodak_images
    from rawfield.isp import demosaic
    from rawfield.isp.kernels import menon_planes

    methods = {"bilinear": lambda m: demosaic(torch.from_numpy(m)[None], "RGGB", "bilinear").permute(1, 2, 0).numpy(),
               "menon2007 (numba)": lambda m: np.stack(menon_planes(m, "RGGB"), -1)}
    return {k: float(np.mean(v)) for k, v in demosaic_cpsnr(methods, kodak_images(limit)).items()}


def jobs_scaling(tmp: Path, n_files: int, size: tuple[int, int]) -> dict[str, float]:
    from rawfield.isp import get_preset
    from rawfield.sim.charts import reference_chart, write_synthetic_dng
    from rawfield.workflows.develop import develop_batch

    folder = tmp / "folder"
    scene = reference_chart(*size)
    files = [write_synthetic_dng(folder / f"f{i:02d}.dng", scene, seed=i) for i in range(n_files)]
    develop_batch(files[:1], tmp / "warm", get_preset("default"), "png")
    out = {}
    for jobs in (1, 2):
        t = time.perf_counter()
        res = develop_batch(files, tmp / f"out{jobs}", get_preset("default"), "png", jobs=jobs, overwrite=True)
        assert all(r.status == "done" for r in res)
        out[f"jobs {jobs} files/s"] = n_files / (time.perf_counter() - t)
    out["jobs 2 / jobs 1"] = out["jobs 2 files/s"] / out["jobs 1 files/s"]
    return out


PEAK = """
import sys
from rawfield.capture import read_raw
from rawfield.isp import develop

def hwm():  # VmHWM resets at exec (ru_maxrss would inherit the parent's peak)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM"):
            return float(line.split()[1]) / 1024

base = hwm()
raw = read_raw(sys.argv[1])
img = develop(raw, demosaic=sys.argv[2])
print(base, hwm())
"""


def peak_memory(path: Path) -> dict[str, float]:
    out = {}
    for method in ("bilinear", "menon2007"):
        res = subprocess.run([sys.executable, "-c", PEAK, str(path), method], capture_output=True, text=True)
        base, peak = map(float, res.stdout.split()[-2:])
        out[f"{method}: peak RSS MB"] = peak
        out[f"{method}: above imports MB"] = peak - base
    return out


def ocio_view(size: tuple[int, int]) -> dict[str, float]:
    from rawfield.isp.display import apply_view, baked_view

    rng = np.random.default_rng(0)
    img = np.exp2(rng.uniform(-10, 6, (*size, 3))).astype(np.float32)
    mp = size[0] * size[1] / 1e6
    baked_view(ACES)
    apply_view(img[:8], ACES)
    exact = apply_view(img, ACES, exact=True)
    t_exact = best_of(lambda: apply_view(img, ACES, exact=True), 1)
    t_baked = best_of(lambda: apply_view(img, ACES), 3)
    d = np.abs(apply_view(img, ACES).astype(int) - exact.astype(int))
    return {"exact OCIO ms/MP (2 threads)": t_exact / mp * 1e3, "baked 65³ LUT ms/MP": t_baked / mp * 1e3,
            "LUT error mean (8-bit codes)": float(d.mean()), "LUT error p99.9": float(np.percentile(d, 99.9)),
            "LUT error max": float(d.max())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    import rawpy
    import torch

    from rawfield.sim.charts import reference_chart, write_synthetic_dng

    size = (1000, 1500) if args.quick else (4000, 6000)
    res: dict = {"date": time.strftime("%Y-%m-%d %H:%M"), "machine": platform.platform(),
                 "torch_threads": torch.get_num_threads(), "libraw": ".".join(map(str, rawpy.libraw_version)),
                 "mosaic": f"{size[0] * size[1] / 1e6:.1f} MP synthetic DNG (14-bit, RGGB)"}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        big = write_synthetic_dng(tmp / "big.dng", reference_chart(*size))
        res["speed_ms_per_mp"] = {"synthetic": speed_table(big, 2 if args.quick else 5)}
        for name in ("canon550d_colorchecker.dng", "kodak_dc50.kdc"):
            if (SHARED / "raw" / name).exists():
                res["speed_ms_per_mp"][name] = speed_table(SHARED / "raw" / name, 7)
        res["peak_memory"] = peak_memory(big)
        n, fsize = (6, (600, 900)) if args.quick else (20, (2000, 3000))
        res["jobs"] = {"files": n, "size": f"{fsize[0] * fsize[1] / 1e6:.1f} MP", **jobs_scaling(tmp, n, fsize)}
    if (SHARED / "demosaic" / "kodak24").exists():
        res["kodak24_cpsnr_db"] = kodak_cpsnr(3 if args.quick else 24)
    res["ocio_aces2"] = ocio_view((500, 1000) if args.quick else (2000, 2000))

    lines = [f"# develop benchmark ({res['date']}, {res['torch_threads']} threads, LibRaw {res['libraw']})", ""]
    for src, table in res["speed_ms_per_mp"].items():
        ahd = table["rawpy postprocess AHD"]
        lines += [f"## {src}", "", "| what | ms/MP | speed-up vs rawpy AHD |", "|---|---|---|"]
        for k, v in table.items():
            ref = table["file→8-bit: rawpy imread + postprocess AHD"] if k.startswith("file") else ahd
            lines.append(f"| {k} | {v:.1f} | {ref / v:.2f}× |")
        lines.append("")
    for section in ("kodak24_cpsnr_db", "jobs", "peak_memory", "ocio_aces2"):
        if section in res:
            lines += [f"## {section}", "", "| | |", "|---|---|"]
            lines += [f"| {k} | {v:.3f} |" if isinstance(v, float) else f"| {k} | {v} |"
                      for k, v in res[section].items()]
            lines.append("")
    write_results(args.out, "develop_bench", res, lines)


if __name__ == "__main__":
    main()
