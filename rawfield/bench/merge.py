"""Merge section: simulated handheld bursts, PSNR against the clean image for the reference frame
alone, BM3D of that one frame, the plain mean of the frames and our align-and-merge, and time — on the
path a user takes (:func:`cli_row`: ``rawfield simulate`` DNGs in, ``rawfield merge`` DNG out, read back
through rawpy, scored against ``simulate --clean``'s noise-free capture of the reference view), per
image, and on float frames through the library (the timing table)."""

from __future__ import annotations

import importlib.util
import math
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch

from rawfield.bench.data import best_of, kodak_images
from rawfield.bench.report import Section, Table


def _psnr(a: torch.Tensor, clean: torch.Tensor, crop: int = 16) -> float:
    return 10 * math.log10(1 / float(((a - clean)[crop:-crop, crop:-crop] ** 2).mean()))


def _bursts(quick: bool) -> list[tuple[str, list[torch.Tensor]]]:
    """Scene groups ``(label, [linear (3, H, W)])``: Kodak images (3; 1 quick) and the first beer
    frame (a real phone capture, its longer side at 768 px), or the built-in chart without shared data."""
    from rawfield.bench.data import SHARED_DATA
    from rawfield.imageio import load_linear
    from rawfield.isp.encode import decode
    from rawfield.sim.charts import reference_chart

    groups = []
    images = kodak_images(1 if quick else 3)
    if images:
        groups.append((f"Kodak ({len(images)})",
                       [decode(torch.from_numpy(im).permute(2, 0, 1).contiguous(), "srgb") for im in images]))
    beer = sorted((SHARED_DATA / "multiview" / "beer" / "images").glob("*.jpg"))
    if beer and not quick:
        groups.append(("beer", [load_linear(beer[0], max_size=768)]))
    if not groups:
        groups.append(("built-in chart", [reference_chart(256, 384)]))
    if quick:
        groups = [(n, [s[:, :128, :192].contiguous() for s in sc]) for n, sc in groups]
    return groups


def _mosaic_psnr(a: np.ndarray, b: np.ndarray, crop: int = 16) -> float:
    d = (a - b)[..., crop:-crop, crop:-crop]
    return 10 * math.log10(1 / max(float((d * d).mean()), 1e-20))


def read_mosaic(path: str | Path) -> np.ndarray:
    """A DNG's normalised mosaic ``(H, W)`` float64 (0 = black, 1 = white), read through rawpy."""
    from rawfield.capture import read_raw

    return read_raw(path).normalised()[0].numpy().astype(np.float64)


def cli_row(source: str | Path, work: str | Path, *, iso: float, shake: float, seed: int = 5, frames: int = 8,
            shutter: str = "auto", max_size: int | None = None, **merge_kw) -> dict:
    """One burst through the user's path: :func:`rawfield.workflows.simulate.simulate` of ``source`` (an
    image; ``--clean``) into ``work/burst``, :func:`rawfield.workflows.merge.merge` into ``work/merged.dng``
    (``merge_kw`` as the CLI's options; ``reference`` defaults to ``auto``), both read back → PSNR (dB,
    normalised mosaic, 16 px crop) of the reference frame, the plain mean and the merge against the clean
    capture of the reference view, the clipped fraction of that view, the merge's seconds and its record."""
    from rawfield.workflows.merge import merge
    from rawfield.workflows.simulate import simulate

    work = Path(work)
    sim = simulate(source, work / "burst", frames=frames, iso=iso, seed=seed, shake=shake, clean=True,
                   shutter=shutter, max_size=max_size)
    rec = merge(work / "burst", work / "merged.dng", **{"reference": "auto", **merge_kw})
    ref = rec["reference_index"]
    clean = read_mosaic(sim["clean"][ref])
    shots = [read_mosaic(f) for f in sim["files"]]
    single = _mosaic_psnr(shots[ref], clean)
    return {"reference": ref, "single": single, "mean": _mosaic_psnr(np.mean(shots, 0), clean),
            "merge": _mosaic_psnr(read_mosaic(work / "merged.dng"), clean),
            "clipped": float((clean >= 0.999).mean()), "seconds": rec["seconds"], "record": rec, "simulate": sim}


def _sources(quick: bool, work: Path) -> list[Path]:
    """Image files for the command-line rows: Kodak24 (1 quick), else the built-in chart as a PNG."""
    from rawfield.bench.data import KODAK

    files = sorted(KODAK.glob("kodim*.png"))[: 1 if quick else 24]
    if files:
        return files
    from rawfield.imageio import write_image
    from rawfield.isp.encode import encode
    from rawfield.sim.charts import reference_chart

    work.mkdir(parents=True, exist_ok=True)
    srgb = encode(reference_chart(256, 384), "srgb").permute(1, 2, 0).numpy()
    return [write_image(work / "chart.png", np.round(srgb * 255).astype(np.uint8))]


def _sr_row(source: Path, work: Path, *, iso: float, frames: int, scale: int, quick: bool) -> dict:
    """One super-resolution burst through the CLI's functions (``simulate --downsample 2``, ``merge
    --super-resolution``), scored in linear camera RGB (16 px crop) against the full-size truth (scale 2)
    or its 2× area-downsample (scale 1), beside Menon 2007 of the reference (+ bicubic) and the merge's
    mosaic → Menon (+ bicubic)."""
    from rawfield.imageio import read_image
    from rawfield.isp.demosaic import menon2007
    from rawfield.isp.merge.superres import upscale_bicubic
    from rawfield.workflows.merge import merge
    from rawfield.workflows.simulate import simulate

    sim = simulate(source, work / "burst", frames=frames, iso=iso, seed=5, shake=2.0, downsample=2,
                   max_size=256 if quick else None)
    rec = merge(work / "burst", work / "sr.dng", super_resolution=scale, reference=0)
    merge(work / "burst", work / "m.dng", reference=0)
    from rawfield.capture import read_raw

    sr = read_raw(work / "sr.dng").normalised().double()
    truth = torch.from_numpy(read_image(sim["truth"][0])[0]).permute(2, 0, 1).double()
    if scale == 1:
        truth = torch.nn.functional.avg_pool2d(truth[None], 2)[0]
    ref = torch.from_numpy(read_mosaic(sim["files"][0]))
    merged = torch.from_numpy(read_mosaic(work / "m.dng"))
    h, w = sr.shape[-2:]
    truth = truth[:, :h, :w]

    def score(x: torch.Tensor) -> float:
        return _mosaic_psnr(x[:, :h, :w].numpy(), truth.numpy())

    frames_mp = ref.numel() / 1e6
    return {"sr": score(sr), "ref_menon": score(upscale_bicubic(menon2007(ref[None], "RGGB"), scale)),
            "merge_menon": score(upscale_bicubic(menon2007(merged[None], "RGGB"), scale)),
            "s_per_mp_frame": rec["seconds"] / frames_mp / frames}


def _warm_super_resolution() -> None:
    """Compile (or load from numba's cache) the super-resolution scatter before the timed rows, as a user's first
    merge does once per install: the rows then time the merge, not the compiler."""
    from rawfield.isp.merge import superres

    g = torch.Generator().manual_seed(0)
    frames = torch.rand(2, 64, 64, generator=g)
    yy, xx = torch.meshgrid(torch.arange(64.0), torch.arange(64.0), indexing="ij")
    pos = torch.stack([yy, xx]).expand(2, 2, 64, 64).contiguous()
    kern = superres._kernels(torch.rand(32, 32, generator=g), torch.full((32, 32), 1e-4))
    for threads in {1, torch.get_num_threads()}:  # one band (contiguous accumulators) and several (row views)
        with _torch_threads(threads):
            superres.accumulate(frames, pos, torch.ones(2, 64, 64), "RGGB", kern, 2, jit=True)


class _torch_threads:
    def __init__(self, n: int) -> None:
        self.n = n

    def __enter__(self) -> None:
        self.old = torch.get_num_threads()
        torch.set_num_threads(self.n)

    def __exit__(self, *exc) -> None:
        torch.set_num_threads(self.old)


def cli_tables(work: Path, quick: bool) -> tuple[list[Table], dict]:
    """The command-line rows (module doc): every Kodak image at ISO 3200 with shake 2; kodim01–06 × ISO ×
    shake; the issue's over-exposed setting (1/100 s at ISO 3200: most pixels clipped); 8 consecutive
    frames of beer's phone video; super-resolution."""
    from rawfield.bench.data import SHARED_DATA

    sources = _sources(quick, work / "src")
    tables, data = [], {}
    head = ["image", "ISO", "shake px", "shutter", "reference frame", "plain mean", "merge", "gain dB", "s"]

    def rows_for(jobs):
        rows = []
        for src, iso, shake, shutter in jobs:
            r = cli_row(src, work / f"{src.stem}_{iso}_{shake}_{shutter.replace('/', '_')}", iso=iso, shake=shake,
                        shutter=shutter, max_size=192 if quick else None)
            rows.append([src.stem, iso, shake, shutter, r["single"], r["mean"], r["merge"], r["merge"] - r["single"],
                         r["seconds"]])
        return rows

    every = rows_for([(s, 3200, 2.0, "auto") for s in sources])
    gains = [r[7] for r in every]
    every.append(["mean", 3200, 2.0, "auto", *(float(np.mean([r[k] for r in every])) for k in (4, 5, 6, 7, 8))])
    tables.append(Table(f"rawfield simulate → rawfield merge (--reference auto), per image: ISO 3200, shake σ 2 px, "
                        f"8 frames, seed 5 (target: every image ≥ reference + 3 dB; min {min(gains):+.2f})",
                        head, every))
    data["every"] = every
    if not quick:
        grid = rows_for([(s, iso, sh, "auto") for s in sources[:6] for iso in (100, 800, 3200, 12800)
                         for sh in (0.0, 2.0, 5.0)])
        tables.append(Table("kodim01–06 × ISO × shake (target: merge ≥ reference everywhere; on a tripod, merge ≥ "
                            f"plain mean − 0.5 dB; min gain {min(r[7] for r in grid):+.2f})", head, grid))
        clipped = rows_for([(s, 3200, 2.0, "1/100") for s in sources if s.stem in ("kodim01", "kodim02", "kodim03",
                                                                               "kodim19")])
        tables.append(Table("The issue's setting: 1/100 s at ISO 3200, 5 stops over (most pixels clipped)", head,
                            clipped))
        data.update(grid=grid, clipped=clipped)
        beer = sorted((SHARED_DATA / "multiview" / "beer" / "images").glob("*.jpg"))[:8]
        if beer:
            import shutil

            from rawfield.workflows.merge import merge
            from rawfield.workflows.simulate import simulate

            bdir = work / "beer" / "burst"
            (bdir / "clean").mkdir(parents=True, exist_ok=True)
            for i, im in enumerate(beer):  # one frame per video frame: real parallax and motion
                sim = simulate(im, work / "beer" / f"f{i}", frames=1, iso=3200, seed=5 + i, clean=True, max_size=768)
                shutil.copy(sim["files"][0], bdir / f"f{i:02d}.dng")
                shutil.copy(sim["clean"][0], bdir / "clean" / f"f{i:02d}.dng")
            brows = []
            for refsel in ("0", "auto"):
                rec = merge(bdir, work / "beer" / f"m_{refsel}.dng", reference=refsel)
                z = rec["reference_index"]
                files = sorted(bdir.glob("f*.dng"))
                clean = read_mosaic(bdir / "clean" / files[z].name)
                shots = [read_mosaic(f) for f in files]
                single = _mosaic_psnr(shots[z], clean)
                m = _mosaic_psnr(read_mosaic(work / "beer" / f"m_{refsel}.dng"), clean)
                brows.append([f"beer frames 1–8 (reference {refsel} → {z})", 3200, "video", "auto", single,
                              _mosaic_psnr(np.mean(shots, 0), clean), m, m - single, rec["seconds"]])
            tables.append(Table("A burst with real parallax and motion: 8 consecutive frames of beer's phone video "
                                "(768 px), each simulated to raw, scored against the reference's own clean capture",
                                head, brows))
            data["beer"] = brows
    sr_rows = []
    _warm_super_resolution()
    jobs = ([(sources[0], 100, 8, 2)] if quick else
            [(s, iso, n, sc) for s in sources[:4] for iso in (100, 800) for n in (8, 15) for sc in (2, 1)])
    for src, iso, n, sc in jobs:
        r = _sr_row(src, work / f"sr_{src.stem}_{iso}_{n}_{sc}", iso=iso, frames=n, scale=sc, quick=quick)
        sr_rows.append([src.stem, iso, n, sc, r["ref_menon"], r["merge_menon"], r["sr"], r["sr"] - r["ref_menon"],
                        r["sr"] - r["merge_menon"], r["s_per_mp_frame"]])
    tables.append(Table("Multi-frame super-resolution (merge --super-resolution S) of `simulate --downsample 2` "
                        "bursts, shake σ 2 px: PSNR (dB, linear camera RGB, 16 px crop) against the full-size truth "
                        "(S = 2) or its 2× area-downsample (S = 1); targets at S = 2: ≥ +1.5 dB over Menon + bicubic "
                        "of the reference, ≥ +0.5 over merge → Menon → bicubic; at S = 1 ≥ Menon of the merged mosaic",
                        ["image", "ISO", "frames", "S", "Menon (+ bicubic) of the reference",
                         "merge → Menon (+ bicubic)", "super-resolution", "vs reference dB", "vs merge dB",
                         "s/MP/frame"], sr_rows))
    data["super_resolution"] = sr_rows
    return tables, data


def merge_section(out: Path, quick: bool) -> Section:
    import rawfield.isp.kernels.resample  # noqa: F401  (numba loaded: the demosaic warp's CPU kernel is measured)
    from rawfield.isp.cfa import channel_index_np, mosaic
    from rawfield.isp.merge import SPATIAL, WARPS, merge_burst
    from rawfield.isp.unprocess import unprocess
    from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, noise_at_iso, simulate_capture
    from rawfield.sim.sources import handheld_motion, moved

    groups = _bursts(quick)
    isos = (3200,) if quick else (800, 3200, 12800)
    frames, shake = (4 if quick else 8), 2.0
    sensor = Sensor()
    rows, data = [], []
    has_bm3d = importlib.util.find_spec("bm3d") is not None  # the denoise extra
    nan = float("nan")
    for label, scenes in groups:
        for iso in isos:
            st0 = CaptureSettings(shutter=(1 / 100) * 100 / iso, iso=iso)
            noise = noise_at_iso(sensor, st0)
            site = channel_index_np(sensor.cfa).reshape(-1)
            shot = torch.tensor([noise.shot[c] for c in site], dtype=torch.float32)
            read = torch.tensor([noise.read[c] for c in site], dtype=torch.float32)
            p: dict[str, list[float]] = {k: [] for k in ("single", "mean", "bm3d", "bm3d_s_per_mp",
                                                         *(f"merge_{w}" for w in WARPS), *(f"ms_{w}" for w in WARPS),
                                                         "merge_temporal")}
            for k, scene in enumerate(scenes):
                scene = scene * 0.8  # leave headroom under white
                motion = handheld_motion(frames, shake, seed=k)
                caps = []
                for i, mv in enumerate(motion):
                    cap = simulate_capture(Scene(moved(scene, mv["dy"], mv["dx"], mv["angle_deg"])), sensor,
                                           CaptureSettings(shutter=st0.shutter, iso=iso, seed=100 * k + i),
                                           normalised=True)
                    caps.append(cap.counts[0])
                burst = torch.stack(caps)
                mp = burst[0].numel() / 1e6
                raw_clean, _ = unprocess(scene, xyz_to_camera=sensor.xyz_to_camera, cfa=None, space="srgb")
                clean = mosaic(raw_clean, sensor.cfa)[0].clamp(max=1.0)  # the noise-free capture, clipped at white
                for w in WARPS:
                    run = partial(merge_burst, burst, shot=shot, read=read, reference=0, cfa=sensor.cfa, warp=w)
                    p[f"ms_{w}"].append(best_of(run, 2) / mp / frames * 1e3)
                    p[f"merge_{w}"].append(_psnr(run()[0], clean))
                p["merge_temporal"].append(_psnr(merge_burst(burst, shot=shot, read=read, reference=0, cfa=sensor.cfa,
                                                             spatial=0.0)[0], clean))
                if has_bm3d:  # the one-frame alternative, given the same noise
                    from rawfield.isp.denoise import denoise_bm3d

                    t = time.perf_counter()
                    den = denoise_bm3d(burst[0][None], sensor.cfa, noise)[0]
                    p["bm3d_s_per_mp"].append((time.perf_counter() - t) / mp)
                    p["bm3d"].append(_psnr(den, clean))
                p["single"].append(_psnr(burst[0], clean))
                p["mean"].append(_psnr(burst.mean(0), clean))
            m = {k: (float(np.mean(v)) if v else nan) for k, v in p.items()}
            row = [label, iso, m["single"], m["bm3d"], m["bm3d"] - m["single"], m["bm3d_s_per_mp"], m["mean"],
                   m["merge_temporal"] - m["single"]]
            for w in WARPS:
                row += [m[f"merge_{w}"], m[f"merge_{w}"] - m["single"], m[f"ms_{w}"]]
            rows.append(row)
            data.append({"scenes": label, "iso": iso, **p})
    label = " and ".join(n for n, _ in groups)
    sec = Section("merge", f"Burst merge: {frames}-frame handheld bursts (shake σ {shake:g} px) of {label}")
    head = ["scenes", "ISO", "reference frame", "BM3D-VST (1 frame)", "BM3D gain dB", "BM3D s/MP", "plain mean",
            "demosaic warp, temporal only: gain dB"]
    for w in WARPS:
        head += [f"merge, {w} warp", "gain dB", "ms/MP/frame"]
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cli, cli_data = cli_tables(Path(tmp), quick)
    sec.tables.extend(cli)
    sec.tables.append(Table("Library path (float frames, the simulator's noise): PSNR (dB, linear raw mosaic, 16 px "
                            "crop) against the clean capture, and time", head, rows))
    sec.notes.append(f"√{frames} would be +{10 * math.log10(frames):.1f} dB; the plain mean ghosts under shake; "
                     "targets: ≥ +7 dB at ISO 3200, ≤ 100 ms/MP/frame")
    sec.notes.append("warps: demosaic = each alternate frame demosaiced (Malvar 2004), resampled bicubically at full "
                     "resolution along the smoothed tile displacements and re-mosaiced on the reference's sites "
                     "(rawfield.isp.merge.warp); planes = each CFA plane shifted on its own inside the merge "
                     "(integer gather + Fourier phase, HDR+, with its quadratic sub-pixel fit; the demosaic "
                     "warp refines it by Lucas–Kanade); the same tile search and Wiener merge for both; "
                     "time: best of 2 runs, alignment included, 2 CPU threads, the demosaic warp's numba resampling "
                     "kernel loaded (a process that has not loaded numba resamples bursts under 50 MP in all with "
                     "torch's grid_sample: numba's start-up would cost more than the kernel saves)")
    sec.notes.append(f"merges: temporal Wiener merge, then HDR+'s spatial denoising of the merged tiles (§5), each "
                     f"tile at the strength up to {SPATIAL:g} with the lowest Stein risk estimate (the top chosen on "
                     "kodim10/13/20, not these images); 'temporal only' = strength 0")
    sec.notes.append("BM3D-VST: the reference frame alone, its four Bayer planes stabilised by the generalised "
                     "Anscombe transform of the same noise, bm3d at σ = 1, exact unbiased inverse "
                     "(rawfield.isp.denoise)"
                     + ("" if has_bm3d else " — not run: the denoise extra (bm3d) is not installed"))
    sec.notes.append("the merge is given the sensor's noise as the simulated DNG's NoiseProfile states it (the "
                     "simulator's model at that ISO): a calibration, as a camera's own profile would be")
    sec.data = {"rows": data, "frames": frames, "shake_px": shake, "cli": cli_data}
    return sec
