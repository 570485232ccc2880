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
    d = (a - b)[crop:-crop, crop:-crop]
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
    sec.tables.append(Table("PSNR (dB, linear raw mosaic, 16 px crop) against the clean capture, and time", head,
                            rows))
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
    sec.notes.append(f"merges: temporal Wiener merge, then HDR+'s spatial denoising of the merged tiles (§5) at "
                     f"strength {SPATIAL:g} (chosen on kodim10/13/20, not these images); 'temporal only' = strength 0")
    sec.notes.append("BM3D-VST: the reference frame alone, its four Bayer planes stabilised by the generalised "
                     "Anscombe transform of the same noise, bm3d at σ = 1, exact unbiased inverse "
                     "(rawfield.isp.denoise)"
                     + ("" if has_bm3d else " — not run: the denoise extra (bm3d) is not installed"))
    sec.notes.append("the merge is given the sensor's noise as the simulated DNG's NoiseProfile states it (the "
                     "simulator's model at that ISO): a calibration, as a camera's own profile would be")
    sec.data = {"rows": data, "frames": frames, "shake_px": shake}
    return sec
