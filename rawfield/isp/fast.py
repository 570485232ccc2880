"""Fused fast path of the default develop (numba): levels → white balance → highlight clip →
bilinear demosaic → colour matrix × 2^EV → tone curve and display encoding through a 1D LUT →
quantise, in one pass over the uint16 mosaic with no float intermediates.

It computes exactly what the staged :class:`~rawfield.isp.Pipeline` computes for the same settings
(bilinear demosaic with mirror borders, per-channel tone curves), up to float32 rounding and the
LUT's sampling (nearest of 2^16 or 2^18 entries): max difference 1 code value (tests check it).
Used by :func:`develop_fast` when the settings allow (bilinear demosaic; tonemap ``none``, ``hable``
or ``aces_narkowicz2015``; no defect repair); anything else falls back to the staged pipeline.

A 3D LUT kernel (trilinear, log2 shaper) applies baked OpenColorIO display views, see
:mod:`rawfield.isp.display`.
"""

from __future__ import annotations

from functools import lru_cache

import numba
import numpy as np
import torch
from numba import njit, prange

from rawfield.isp.encode import encode
from rawfield.isp.tonemap import tonemap

FAST_TONEMAPS = ("none", "hable", "aces_narkowicz2015")


@njit(inline="always")
def _refl(i: int, n: int) -> int:
    if i < 0:
        i = -i
    if i >= n:
        i = 2 * n - 2 - i
    return min(max(i, 0), n - 1)


@njit(inline="always")
def _fill_row(raw, y, w, black, scale, clip_hi, buf):
    """Normalised, white-balanced, clipped row ``y`` into ``buf[1 : w + 1]`` with mirrored ends."""
    p = y & 1
    b0, b1, s0, s1 = black[p, 0], black[p, 1], scale[p, 0], scale[p, 1]
    for x in range(0, w - 1, 2):
        buf[x + 1] = min((raw[y, x] - b0) * s0, clip_hi)
        buf[x + 2] = min((raw[y, x + 1] - b1) * s1, clip_hi)
    if w & 1:
        buf[w] = min((raw[y, w - 1] - b0) * s0, clip_hi)
    buf[0] = buf[2] if w > 1 else buf[1]
    buf[w + 1] = buf[w - 1] if w > 1 else buf[w]


@njit(inline="always")
def _bilinear_row(up, mid, down, y, w, cidx, rgb_row):
    """Bilinear demosaic of one row from three normalised row buffers → ``rgb_row (w, 3)``."""
    for x in range(w):
        c0 = cidx[y & 1, x & 1]
        centre = mid[x + 1]
        horiz = 0.5 * (mid[x] + mid[x + 2])
        vert = 0.5 * (up[x + 1] + down[x + 1])
        if c0 == 1:  # green site: the colour left/right and the one above/below
            rgb_row[x, 1] = centre
            rgb_row[x, cidx[y & 1, (x + 1) & 1]] = horiz
            rgb_row[x, cidx[(y + 1) & 1, x & 1]] = vert
        else:  # red or blue site: green from the 4 neighbours, the other colour from the diagonals
            rgb_row[x, c0] = centre
            rgb_row[x, 1] = 0.5 * (horiz + vert)
            rgb_row[x, 2 - c0] = 0.25 * (up[x] + up[x + 2] + down[x] + down[x + 2])


_BLOCK = 32  # rows per parallel work item: each raw row is normalised once per block, not thrice


@njit(parallel=True, nogil=True, cache=True)
def _fused_display(raw, cidx, black, scale, clip_hi, m, lut, lut_scale, out):
    h, w = raw.shape
    n = lut.shape[0] - 1
    for blk in prange((h + _BLOCK - 1) // _BLOCK):
        bufs = np.empty((3, w + 2), np.float32)
        rgb = np.empty((w, 3), np.float32)
        y0 = blk * _BLOCK
        _fill_row(raw, _refl(y0 - 1, h), w, black, scale, clip_hi, bufs[0])
        _fill_row(raw, y0, w, black, scale, clip_hi, bufs[1])
        for y in range(y0, min(y0 + _BLOCK, h)):
            k = y - y0
            _fill_row(raw, _refl(y + 1, h), w, black, scale, clip_hi, bufs[(k + 2) % 3])
            _bilinear_row(bufs[k % 3], bufs[(k + 1) % 3], bufs[(k + 2) % 3], y, w, cidx, rgb)
            for x in range(w):
                r, g, b = rgb[x, 0], rgb[x, 1], rgb[x, 2]
                for c in range(3):
                    t = (m[c, 0] * r + m[c, 1] * g + m[c, 2] * b) * lut_scale + np.float32(0.5)
                    i = 0 if t < 0 else (n if t >= n else np.int64(t))
                    out[y, x, c] = lut[i]


@njit(parallel=True, nogil=True, cache=True)
def _fused_linear(raw, cidx, black, scale, clip_hi, m, out):
    h, w = raw.shape
    for blk in prange((h + _BLOCK - 1) // _BLOCK):
        bufs = np.empty((3, w + 2), np.float32)
        rgb = np.empty((w, 3), np.float32)
        y0 = blk * _BLOCK
        _fill_row(raw, _refl(y0 - 1, h), w, black, scale, clip_hi, bufs[0])
        _fill_row(raw, y0, w, black, scale, clip_hi, bufs[1])
        for y in range(y0, min(y0 + _BLOCK, h)):
            k = y - y0
            _fill_row(raw, _refl(y + 1, h), w, black, scale, clip_hi, bufs[(k + 2) % 3])
            _bilinear_row(bufs[k % 3], bufs[(k + 1) % 3], bufs[(k + 2) % 3], y, w, cidx, rgb)
            for x in range(w):
                r, g, b = rgb[x, 0], rgb[x, 1], rgb[x, 2]
                for c in range(3):
                    out[y, x, c] = m[c, 0] * r + m[c, 1] * g + m[c, 2] * b


@njit(parallel=True, nogil=True, cache=True)
def apply_lut3d(img, lut, lo, hi, top, out):
    """Trilinear 3D LUT on a log2 shaper: ``s = (log2(max(v, 2^lo)) - lo) / (hi - lo)`` per channel.

    ``img (H, W, 3)`` float32 linear; ``lut (N, N, N, 3)`` indexed [r, g, b]; writes ``out`` quantised to
    ``top`` (255 or 65535), or unquantised when ``top == 0`` (float output)."""
    h, w, _ = img.shape
    n = lut.shape[0] - 1
    floor = 2.0**lo
    for y in prange(h):
        for x in range(w):
            idx = np.empty(3, np.int64)
            frac = np.empty(3, np.float32)
            for c in range(3):
                s = (np.log2(max(img[y, x, c], floor)) - lo) / (hi - lo)
                t = min(max(s, 0.0), 1.0) * n
                i = min(int(t), n - 1)
                idx[c] = i
                frac[c] = t - i
            for k in range(3):
                acc = 0.0
                for dr in range(2):
                    wr = frac[0] if dr else 1.0 - frac[0]
                    for dg in range(2):
                        wg = frac[1] if dg else 1.0 - frac[1]
                        for db in range(2):
                            wb = frac[2] if db else 1.0 - frac[2]
                            acc += wr * wg * wb * lut[idx[0] + dr, idx[1] + dg, idx[2] + db, k]
                if top > 0:
                    out[y, x, k] = min(max(acc * top + 0.5, 0.0), top)
                else:
                    out[y, x, k] = acc


@lru_cache(maxsize=16)
def tone_lut(tonemap_name: str, encoding: str, bits: int) -> tuple[np.ndarray, float]:
    """Quantised 1D LUT of ``quantise(encode(tonemap(v)))`` sampled on ``[0, lut_max]`` (nearest entry):
    2^16 entries on [0, 1] without a tone curve, 2^18 on [0, 64] with one. Returns (lut, lut_max)."""
    lut_max, size = (1.0, 1 << 16) if tonemap_name == "none" else (64.0, 1 << 18)
    v = torch.linspace(0.0, lut_max, size, dtype=torch.float64)
    x = v.reshape(1, 1, -1).expand(3, 1, -1)
    y = x.clamp(0, 1) if tonemap_name == "none" else tonemap(x, tonemap_name)
    q = torch.round(encode(y, encoding)[0, 0].clamp(0, 1) * (2**bits - 1))
    return q.numpy().astype(np.uint8 if bits == 8 else np.uint16), lut_max


def can_fuse(config) -> bool:
    """True when :func:`develop_fast` reproduces the staged pipeline for ``config``."""
    return config.demosaic == "bilinear" and config.tonemap in FAST_TONEMAPS and not config.defects


def fused_bilinear(counts: np.ndarray, cfa: str, black2x2: np.ndarray, white2x2: np.ndarray, gains: np.ndarray,
                   matrix: np.ndarray, ev: float, clip_highlights: bool, *, tonemap_name: str = "none",
                   encoding: str = "srgb", bits: int = 8, threads: int | None = None) -> np.ndarray:
    """Run the fused kernel on raw counts ``(H, W)`` uint16 → ``(H, W, 3)`` uint8/uint16, or float32
    scene-linear for ``bits=32`` (no tone curve, no encoding)."""
    from rawfield.isp.cfa import channel_index

    cidx = channel_index(cfa).numpy().astype(np.int64)
    gain_map = np.asarray(gains, np.float64)[cidx]
    scale = (gain_map / np.maximum(white2x2 - black2x2, 1e-6)).astype(np.float32)
    m = (np.asarray(matrix, np.float64) * 2.0**ev).astype(np.float32)
    clip = np.float32(1.0 if clip_highlights else np.inf)
    raw = np.ascontiguousarray(counts)
    black = np.asarray(black2x2, np.float32)
    if threads:
        numba.set_num_threads(threads)
    if bits == 32:
        out = np.empty((*raw.shape, 3), np.float32)
        _fused_linear(raw, cidx, black, scale, clip, m, out)
        return out
    lut, lut_max = tone_lut(tonemap_name, encoding, bits)
    out = np.empty((*raw.shape, 3), lut.dtype)
    _fused_display(raw, cidx, black, scale, clip, m, lut, np.float32((lut.shape[0] - 1) / lut_max), out)
    return out
