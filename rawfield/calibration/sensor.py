"""Black level and defective pixels from dark frames; lens shading and dead pixels from flat fields.

Frames are Bayer ``(N, H, W)``: raw counts for :func:`calibrate_dark`, normalised values for
:func:`calibrate_flat`. The lens-shading result is a per-CFA-position gain map ``(4, gh, gw)``
spanning the image corner to corner, in the form :func:`rawfield.isp.lens_shading` applies (and
the DNG GainMap opcode stores).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from rawfield.errors import CalibrationError


def _check(frames: np.ndarray, what: str) -> np.ndarray:
    f = np.asarray(frames, dtype=np.float64)
    if f.ndim == 2:
        f = f[None]
    if f.ndim != 3 or min(f.shape[1:]) < 4:
        raise CalibrationError(f"{what}: expected (N, H, W) frames of at least 4x4, got {f.shape}")
    if not np.all(np.isfinite(f)):
        raise CalibrationError(f"{what}: frames hold NaN or inf")
    return f


@dataclass
class DarkCalibration:
    black_level: list[float]  # per 2x2 CFA position, row-major
    read_std: list[float]  # temporal std per position (NaN-free; 0 with one frame)
    hot_pixels: np.ndarray  # (K, 2) rows/cols


def calibrate_dark(frames: np.ndarray, k: float = 8.0) -> DarkCalibration:
    """Black level per CFA position (median of the mean dark frame) and hot pixels (mean dark above
    black by more than ``k`` robust deviations of that position's pixels)."""
    f = _check(frames, "dark frames")
    mean = f.mean(0)
    black, std, hot = [], [], []
    for dy in (0, 1):
        for dx in (0, 1):
            site = mean[dy::2, dx::2]
            med = float(np.median(site))
            mad = float(np.median(np.abs(site - med))) * 1.4826
            black.append(med)
            std.append(float(f[:, dy::2, dx::2].std(0, ddof=1).mean()) if f.shape[0] > 1 else 0.0)
            thr = med + k * max(mad, 1e-9) + 1.0
            ys, xs = np.nonzero(site > thr)
            hot.append(np.stack([ys * 2 + dy, xs * 2 + dx], 1))
    return DarkCalibration(black, std, np.concatenate(hot).astype(np.int64) if hot else np.zeros((0, 2), np.int64))


@dataclass
class FlatCalibration:
    gain_map: np.ndarray  # (4, gh, gw)
    dead_pixels: np.ndarray  # (K, 2)


def calibrate_flat(frames: np.ndarray, grid: tuple[int, int] = (13, 17), dead_ratio: float = 0.5) -> FlatCalibration:
    """Lens shading from flat fields (normalised, black subtracted): the mean flat per CFA position,
    area-averaged onto ``grid`` (rows, cols) sample points, gain = peak / value; dead pixels are
    those below ``dead_ratio`` × the median of their same-colour 5x5 neighbourhood."""
    f = _check(frames, "flat fields")
    mean = f.mean(0)
    if float(np.median(mean)) <= 0.01:
        raise CalibrationError("flat fields are dark (median below 1% of white)",
                               hint="expose the flat field to 30–70% of white")
    maps = []
    for dy in (0, 1):
        for dx in (0, 1):
            site = torch.from_numpy(mean[dy::2, dx::2].copy())[None, None]
            # sample points spanning corner to corner: average blocks centred on each point
            h, w = site.shape[-2:]
            blur = F.avg_pool2d(F.pad(site, (2, 2, 2, 2), mode="replicate"), 5, stride=1)
            ys = torch.linspace(0, h - 1, grid[0]).round().long()
            xs = torch.linspace(0, w - 1, grid[1]).round().long()
            maps.append(blur[0, 0][ys][:, xs].numpy())
    m = np.stack(maps)
    if np.any(m <= 0):
        raise CalibrationError("flat field has black regions; cannot compute a shading gain")
    gain = m.max(axis=(1, 2), keepdims=True) / m
    from rawfield.isp.defects import _neighbours

    nb = _neighbours(torch.from_numpy(mean)[None].float())
    med = nb.median(dim=-3).values[0].numpy()
    dead = np.argwhere(mean < dead_ratio * med)
    return FlatCalibration(gain.astype(np.float32), dead.astype(np.int64))
