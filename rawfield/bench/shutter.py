"""RawNeRF's shutter-speed experiment (Mildenhall et al. 2022, Table 1 layout) on any multi-view set.

1. The scene's clean linear views are unprocessed to raw (Brooks 2019; the default camera's
   colour matrix and white balance, RGGB), exposed so the brightest value sits at 90% of white.
2. Captures at shutter ∞ (noise-free), 1/7, 1/15, 1/30, 1/60, 1/120, 1/240 s with the project's
   Poisson-Gaussian noise model: each column halves the light before the noise and restores the
   brightness after it (an ISO gain ``2^k``: shot variance ×2^k, read variance ×4^k). The sensor is
   scaled so that the noisy input at 1/7 s scores ``target_db`` (the paper's 23.33 dB); the noisy
   input is scored on all three raw channels (no mosaic) so that it measures the noise alone.
3. Per column, three fields are trained for the same wall-clock budget on the training views:
   LDR NeRF (plain L2 on the noisy frames demosaiced, white-balanced, colour-corrected and
   clipped to 8-bit sRGB), RawNeRF (its weighted L2 on the raw mosaics) and ours (the noise-aware
   negative log-likelihood of the same mosaics under the sensor model at that ISO).
4. Scoring on held-out views against the clean renders, the same for all: the prediction is taken
   to raw space (LDR NeRF: sRGB decoded and the colour processing inverted), aligned per channel
   by an affine least-squares fit to the clean raw, then processed to sRGB at a fixed exposure
   (the clean view's 97th percentile at 0.9) and compared in 8-bit PSNR.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch

from rawfield.bench.data import scene_views
from rawfield.bench.report import Section, Table, plot_lines
from rawfield.metrics import psnr, quantise_srgb8

SHUTTERS = [("∞", None), ("1/7", 0), ("1/15", 1), ("1/30", 2), ("1/60", 3), ("1/120", 4), ("1/240", 5)]
PAPER = {"noisy input": [None, 23.33, None, None, None, None, 7.18],
         "LDR NeRF": [33.16, 31.25, None, None, None, None, 14.87],
         "RawNeRF": [32.15, 32.11, None, None, None, None, 27.73]}


class RawSpace:
    """Camera raw ↔ linear sRGB for the default camera, as :func:`~rawfield.isp.unprocess.unprocess`
    maps them (``raw = M · srgb`` with M the sRGB→camera matrix; white → the camera neutral)."""

    def __init__(self, peak: float = 1.0) -> None:
        from rawfield.isp.unprocess import working_to_camera_matrix
        from rawfield.sim.sensor import DEFAULT_XYZ_TO_CAMERA

        m = working_to_camera_matrix(DEFAULT_XYZ_TO_CAMERA, "srgb")
        m = m * (peak / (m @ np.ones(3)).max())  # sRGB white → raw with its largest channel at ``peak``
        self.neutral = m @ np.ones(3)
        self.to_raw = torch.as_tensor(m, dtype=torch.float32)  # linear sRGB → camera raw
        self.to_srgb = torch.linalg.inv(self.to_raw)

    def srgb_to_raw(self, x: torch.Tensor) -> torch.Tensor:
        """``(3, ...)`` linear sRGB → camera raw."""
        return torch.einsum("ij,j...->i...", self.to_raw, x)

    def raw_to_srgb(self, x: torch.Tensor) -> torch.Tensor:
        """``(3, ...)`` camera raw → linear sRGB."""
        return torch.einsum("ij,j...->i...", self.to_srgb, x)


def _q8(lin: torch.Tensor, gain: float) -> torch.Tensor:
    return quantise_srgb8(lin * gain)


def _affine(pred: torch.Tensor, clean: torch.Tensor) -> torch.Tensor:
    """Per-channel least-squares ``a·pred + b`` matching ``clean`` (``(3, H, W)``)."""
    p, c = pred.reshape(3, -1).double(), clean.reshape(3, -1).double()
    out = torch.empty_like(p)
    for k in range(3):
        a = torch.stack([p[k], torch.ones_like(p[k])], 1)
        sol = torch.linalg.lstsq(a, c[k][:, None]).solution
        out[k] = (a @ sol)[:, 0]
    return out.reshape(pred.shape).float()


def _demosaic_rgb(mosaic: torch.Tensor, cfa: str = "RGGB") -> torch.Tensor:
    from rawfield.isp.demosaic import demosaic

    return demosaic(mosaic, cfa, "bilinear")


def shutter_section(out: Path, quick: bool, scene: Path | None = None, *, size: int | None = None,
                    seconds: float | None = None, views: tuple[int, int] | None = None,
                    target_db: float = 23.33) -> Section:
    """The experiment of the module doc. ``size`` (longer side, px), ``seconds`` (training per
    cell) and ``views`` (training, held-out) default to tiny values in quick mode."""
    from rawfield.isp.cfa import mosaic
    from rawfield.isp.noise import NoiseModel
    from rawfield.radiance import RayBatchSource, Trainer, get_preset, render_view

    size = size or (16 if quick else 48)
    seconds = seconds or (0.8 if quick else 30.0)
    n_train, n_test = views or ((10, 1) if quick else (40, 4))
    cams, imgs, tcams, timgs, aabb, name, bg = scene_views(size, n_train, n_test, scene)
    peak = max(float(torch.stack([x.reshape(3, -1).max(1).values for x in imgs]).max()), 1e-6)
    space = RawSpace(0.9 / peak)  # the brightest scene value reaches 90% of the white level: no clipping
    raw_train = [space.srgb_to_raw(x) for x in imgs]  # clean raw (3, H, W)
    raw_test = [space.srgb_to_raw(x) for x in timgs]
    gain = 0.9 / max(float(torch.quantile(torch.cat([t.reshape(-1) for t in timgs]), 0.97)), 1e-6)
    clean8 = [_q8(t, gain) for t in timgs]
    gen = torch.Generator().manual_seed(0)

    def capture(raw_rgb: torch.Tensor, noise: NoiseModel | None) -> torch.Tensor:
        m = mosaic(raw_rgb, "RGGB")
        return m if noise is None else noise.sample(m, "RGGB", generator=gen, exact_poisson=False)

    def noisy_input_psnr(noise: NoiseModel) -> float:
        """The noise alone: all three raw channels captured (no mosaic, so no demosaic error at
        these tiny sizes), processed like the renders."""
        g = torch.Generator().manual_seed(1)
        vals = []
        for r, c8 in zip(raw_test, clean8, strict=True):
            noisy = noise.sample(r, None, generator=g, exact_poisson=False)
            vals.append(psnr(_q8(space.raw_to_srgb(noisy), gain), c8))
        return float(np.mean(vals))

    # sensor: read = 0.05·shot (a mid-ISO phone sensor ratio), scaled by bisection to the target at 1/7 s
    lo, hi = math.log(1e-7), math.log(1.0)
    for _ in range(18):
        mid = 0.5 * (lo + hi)
        if noisy_input_psnr(NoiseModel(shot=[math.exp(mid)] * 3, read=[0.05 * math.exp(mid)] * 3)) > target_db:
            lo = mid
        else:
            hi = mid
    shot = math.exp(0.5 * (lo + hi))
    sensor = NoiseModel(shot=[shot] * 3, read=[0.05 * shot] * 3)

    rows: dict[str, list] = {"noisy input": [], "LDR NeRF": [], "RawNeRF": [], "ours (noise-aware NLL)": []}
    raw_bg = tuple(space.srgb_to_raw(torch.full((3,), float(bg))).tolist())  # the background's raw colour
    base = get_preset("fast").replace(steps=10**6, background=raw_bg)
    t_all = time.perf_counter()
    for _, k in SHUTTERS:
        noise = None if k is None else sensor.scaled(2.0**k)
        rows["noisy input"].append(noisy_input_psnr(noise) if noise is not None else float("inf"))
        mosaics = [capture(r, noise) for r in raw_train]
        bayer = [_bayer_cam(c) for c in cams]
        ldr_imgs = [_q8(space.raw_to_srgb(_demosaic_rgb(m)), 1.0) for m in mosaics]
        runs = {"LDR NeRF": (base.replace(loss="l2", background=bg), [_lin_cam(c) for c in cams], ldr_imgs, None),
                "RawNeRF": (base.replace(loss="rawnerf"), bayer, mosaics, None),
                "ours (noise-aware NLL)": (base.replace(loss="nll"), bayer, mosaics,
                                           noise or NoiseModel(shot=[1e-6] * 3, read=[1e-8] * 3))}
        for method, (cfg, cc, ims, nm) in runs.items():
            tr = Trainer(cfg, RayBatchSource.from_frames(cc, ims), aabb, noise=nm)
            tr.train(seconds=seconds, progress=False)
            scores = []
            for cam, r, c8 in zip(tcams, raw_test, clean8, strict=True):
                pred = render_view(tr.model, _lin_cam(cam))["rgb"]
                if method == "LDR NeRF":  # sRGB prediction → linear → raw
                    from rawfield.isp.encode import decode

                    pred = space.srgb_to_raw(decode(pred.clamp(0, 1), "srgb"))
                aligned = _affine(pred, r)
                scores.append(psnr(_q8(space.raw_to_srgb(aligned), gain), c8))
            rows[method].append(float(np.mean(scores)))
    elapsed = time.perf_counter() - t_all
    sec = Section("shutter", f"RawNeRF shutter-speed experiment on {name} at {size} px")
    header = ["method"] + [lbl for lbl, _ in SHUTTERS]
    table = [[m] + [("—" if math.isinf(v) else round(v, 2)) for v in vals] for m, vals in rows.items()]
    table += [[f"paper: {m}"] + ["" if v is None else v for v in vals] for m, vals in PAPER.items()]
    sec.tables.append(Table(f"Held-out PSNR (dB; {len(tcams)} views) after {seconds:g} s of training per cell, "
                            f"{len(cams)} training views; sensor shot {shot:.3g}, read {0.05 * shot:.3g} at 1/7 s",
                            header, table))
    xs = [2**k for _, k in SHUTTERS if k is not None]
    sec.plots.append(plot_lines(out / "shutter_psnr.png",
                                {m: (xs, v[1:]) for m, v in rows.items()},
                                title="PSNR against shutter speed (light ÷ 2 per step)",
                                xlabel="light reduction vs 1/7 s (×)", ylabel="PSNR (dB)", logx=True))
    sec.notes += [
        "postprocessing for every method: prediction → raw space, per-channel affine alignment to the clean raw, "
        "white balance + colour matrix to linear sRGB, exposure so the clean 97th percentile maps to 0.9, clip, "
        "sRGB, 8-bit",
        f"{3 * len(SHUTTERS)} trainings in {elapsed:.0f} s; each column re-samples the noise with the same seed",
    ]
    sec.data = {"rows": rows, "paper": PAPER, "shot": shot, "read": 0.05 * shot, "seconds": seconds, "size": size,
                "scene": name}
    return sec


def _bayer_cam(cam):
    from dataclasses import replace

    return replace(cam, cfa="RGGB")


def _lin_cam(cam):
    from dataclasses import replace

    return replace(cam, cfa=None)
