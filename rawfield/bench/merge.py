"""Merge section: simulated handheld bursts, PSNR against the clean image for the reference frame
alone, BM3D of that one frame, the plain mean of the frames and our align-and-merge, and time."""

from __future__ import annotations

import importlib.util
import math
import time
from pathlib import Path

import numpy as np
import torch

from rawfield.bench.data import kodak_images
from rawfield.bench.report import Section, Table


def _psnr(a: torch.Tensor, clean: torch.Tensor, crop: int = 16) -> float:
    return 10 * math.log10(1 / float(((a - clean)[crop:-crop, crop:-crop] ** 2).mean()))


def merge_section(out: Path, quick: bool) -> Section:
    from rawfield.isp.cfa import channel_index_np, mosaic
    from rawfield.isp.encode import decode
    from rawfield.isp.merge import merge_burst
    from rawfield.isp.unprocess import unprocess
    from rawfield.sim.charts import reference_chart
    from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, noise_at_iso, simulate_capture
    from rawfield.sim.sources import handheld_motion, moved

    images = kodak_images(1 if quick else 3)
    scenes = ([decode(torch.from_numpy(im).permute(2, 0, 1).contiguous(), "srgb") for im in images]
              or [reference_chart(256, 384)])
    if quick:
        scenes = [s[:, :128, :192].contiguous() for s in scenes]
    isos = (3200,) if quick else (800, 3200, 12800)
    frames, shake = (4 if quick else 8), 2.0
    sensor = Sensor()
    rows, data = [], []
    has_bm3d = importlib.util.find_spec("bm3d") is not None  # the denoise extra
    nan = float("nan")
    for iso in isos:
        st0 = CaptureSettings(shutter=(1 / 100) * 100 / iso, iso=iso)
        noise = noise_at_iso(sensor, st0)
        site = channel_index_np(sensor.cfa).reshape(-1)
        shot = torch.tensor([noise.shot[c] for c in site], dtype=torch.float32)
        read = torch.tensor([noise.read[c] for c in site], dtype=torch.float32)
        p_single, p_mean, p_merge, ms, p_bm3d, s_bm3d = [], [], [], [], [], []
        for k, scene in enumerate(scenes):
            scene = scene * 0.8  # leave headroom under white
            motion = handheld_motion(frames, shake, seed=k)
            caps = []
            for i, mv in enumerate(motion):
                cap = simulate_capture(Scene(moved(scene, mv["dy"], mv["dx"], mv["angle_deg"])), sensor,
                                       CaptureSettings(shutter=st0.shutter, iso=iso, seed=100 * k + i), normalised=True)
                caps.append(cap.counts[0])
            burst = torch.stack(caps)
            raw_clean, _ = unprocess(scene, xyz_to_camera=sensor.xyz_to_camera, cfa=None, space="srgb")
            clean = mosaic(raw_clean, sensor.cfa)[0].clamp(max=1.0)  # the noise-free capture, clipped at white
            t = time.perf_counter()
            merged, _ = merge_burst(burst, shot=shot, read=read, reference=0)
            dt = time.perf_counter() - t
            if has_bm3d:  # the one-frame alternative, given the same noise
                from rawfield.isp.denoise import denoise_bm3d

                t = time.perf_counter()
                den = denoise_bm3d(burst[0][None], sensor.cfa, noise)[0]
                s_bm3d.append((time.perf_counter() - t) / (burst[0].numel() / 1e6))
                p_bm3d.append(_psnr(den, clean))
            p_single.append(_psnr(burst[0], clean))
            p_mean.append(_psnr(burst.mean(0), clean))
            p_merge.append(_psnr(merged, clean))
            ms.append(dt / (burst[0].numel() / 1e6) / frames * 1e3)
        b3 = float(np.mean(p_bm3d)) if p_bm3d else nan
        rows.append([iso, float(np.mean(p_single)), b3, b3 - float(np.mean(p_single)),
                     float(np.mean(s_bm3d)) if s_bm3d else nan, float(np.mean(p_mean)), float(np.mean(p_merge)),
                     float(np.mean(p_merge) - np.mean(p_single)), float(np.mean(ms))])
        data.append({"iso": iso, "single": p_single, "bm3d": p_bm3d, "bm3d_s_per_mp": s_bm3d, "mean": p_mean,
                     "merge": p_merge, "ms_per_mp_frame": ms})
    label = f"{len(scenes)} Kodak image(s)" if images else "the built-in chart"
    sec = Section("merge", f"Burst merge: {frames}-frame handheld bursts (shake σ {shake:g} px) of {label}")
    sec.tables.append(Table("PSNR (dB, linear raw mosaic, 16 px crop) against the clean capture, and merge time",
                            ["ISO", "reference frame", "BM3D-VST (1 frame)", "BM3D gain dB", "BM3D s/MP",
                             "plain mean", "align + merge", "merge gain dB", "ms/MP/frame"],
                            rows))
    sec.notes.append(f"√{frames} would be +{10 * math.log10(frames):.1f} dB; the plain mean ghosts under shake; "
                     "targets: ≥ +7 dB at ISO 3200, ≤ 100 ms/MP/frame")
    sec.notes.append("BM3D-VST: the reference frame alone, its four Bayer planes stabilised by the generalised "
                     "Anscombe transform of the same noise, bm3d at σ = 1, exact unbiased inverse "
                     "(rawfield.isp.denoise)"
                     + ("" if has_bm3d else " — not run: the denoise extra (bm3d) is not installed"))
    sec.notes.append("the merge is given the sensor's noise as the simulated DNG's NoiseProfile states it (the "
                     "simulator's model at that ISO): a calibration, as a camera's own profile would be")
    sec.data = {"rows": data, "frames": frames, "shake_px": shake}
    return sec
