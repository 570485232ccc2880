"""Fused bilinear develop (numba): levels → white balance → highlight clip → bilinear demosaic →
colour matrix × 2^EV → tone curve and display encoding through a 1D LUT → quantise, in one pass
over the uint16 mosaic with no float intermediates. Bilinear with mirror borders, as
:func:`rawfield.isp.demosaic.bilinear`; the staged pipeline is the oracle in the tests.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from rawfield.isp.kernels import keep_torch_threads
from rawfield.isp.kernels.tone import tone_lut

keep_torch_threads()  # numba's pool must not reset torch's thread count (rawfield.isp.kernels)


@njit(inline="always")
def _refl(i: int, n: int) -> int:
    if i < 0:
        i = -i
    if i >= n:
        i = 2 * n - 2 - i
    return np.int64(min(max(i, 0), n - 1))


@njit(inline="always", fastmath=True)
def _fill_row(raw, y, w, black, scale, clip_hi, buf):
    """Normalised, white-balanced, clipped row ``y`` into ``buf[1 : w + 1]`` with mirrored ends."""
    p = y & 1
    b0, b1, s0, s1 = black[p, 0], black[p, 1], scale[p, 0], scale[p, 1]
    clip_hi = np.float32(clip_hi)
    for x in range(0, w - 1, 2):
        buf[x + 1] = min((raw[y, x] - b0) * s0, clip_hi)
        buf[x + 2] = min((raw[y, x + 1] - b1) * s1, clip_hi)
    if w & 1:
        buf[w] = min((raw[y, w - 1] - b0) * s0, clip_hi)
    buf[0] = buf[2] if w > 1 else buf[1]
    buf[w + 1] = buf[w - 1] if w > 1 else buf[w]


@njit(inline="always", fastmath=True)
def _bilinear_row(up, mid, down, w, gp, a, g, c):
    """Bilinear demosaic of one row from three normalised row buffers into three planes:
    ``a`` = this row's non-green colour, ``g`` = green, ``c`` = the other rows' non-green colour.
    ``gp`` is the parity of the green sites in this row. Branch-free loops over each site kind."""
    for x in range(gp, w, 2):  # green sites: a from left/right, c from above/below
        a[x] = 0.5 * (mid[x] + mid[x + 2])
        g[x] = mid[x + 1]
        c[x] = 0.5 * (up[x + 1] + down[x + 1])
    for x in range(1 - gp, w, 2):  # a sites: green from 4 neighbours, c from the diagonals
        a[x] = mid[x + 1]
        g[x] = 0.25 * (mid[x] + mid[x + 2] + up[x + 1] + down[x + 1])
        c[x] = 0.25 * (up[x] + up[x + 2] + down[x] + down[x + 2])


@njit(inline="always")
def _row_layout(cidx, y):
    """(green parity, matrix column order) of row ``y``: planes (a, g, c) → camera (R, G, B)."""
    p = y & 1
    gp = 0 if cidx[p, 0] == 1 else 1
    ca = cidx[p, 1 - gp]
    cc = cidx[1 - p, gp]
    return gp, ca, cc


_BLOCK = 32  # rows per parallel work item: each raw row is normalised once per block, not thrice


@njit(parallel=True, nogil=True, cache=True, fastmath=True, error_model="numpy")
def _fused_display(raw, cidx, black, scale, clip_hi, m, lut, lut_scale, out):
    h, w = raw.shape
    n = lut.shape[0] - 1
    for blk in prange((h + _BLOCK - 1) // _BLOCK):
        bufs = np.empty((3, w + 2), np.float32)
        pa, pg, pc = np.empty(w, np.float32), np.empty(w, np.float32), np.empty(w, np.float32)
        y0 = blk * _BLOCK
        _fill_row(raw, _refl(y0 - 1, h), w, black, scale, clip_hi, bufs[0])
        _fill_row(raw, y0, w, black, scale, clip_hi, bufs[1])
        for y in range(y0, min(y0 + _BLOCK, h)):
            k = y - y0
            _fill_row(raw, _refl(y + 1, h), w, black, scale, clip_hi, bufs[(k + 2) % 3])
            gp, ca, cc = _row_layout(cidx, y)
            _bilinear_row(bufs[k % 3], bufs[(k + 1) % 3], bufs[(k + 2) % 3], w, gp, pa, pg, pc)
            m0a, m0g, m0c = m[0, ca] * lut_scale, m[0, 1] * lut_scale, m[0, cc] * lut_scale
            m1a, m1g, m1c = m[1, ca] * lut_scale, m[1, 1] * lut_scale, m[1, cc] * lut_scale
            m2a, m2g, m2c = m[2, ca] * lut_scale, m[2, 1] * lut_scale, m[2, cc] * lut_scale
            half, zero, top = np.float32(0.5), np.float32(0.0), np.float32(n)
            for x in range(w):
                va, vg, vc = pa[x], pg[x], pc[x]
                t0 = min(max(m0a * va + m0g * vg + m0c * vc + half, zero), top)
                t1 = min(max(m1a * va + m1g * vg + m1c * vc + half, zero), top)
                t2 = min(max(m2a * va + m2g * vg + m2c * vc + half, zero), top)
                out[y, x, 0] = lut[np.int64(t0)]
                out[y, x, 1] = lut[np.int64(t1)]
                out[y, x, 2] = lut[np.int64(t2)]


@njit(parallel=True, nogil=True, cache=True)
def _fused_linear(raw, cidx, black, scale, clip_hi, m, out):
    h, w = raw.shape
    for blk in prange((h + _BLOCK - 1) // _BLOCK):
        bufs = np.empty((3, w + 2), np.float32)
        pa, pg, pc = np.empty(w, np.float32), np.empty(w, np.float32), np.empty(w, np.float32)
        y0 = blk * _BLOCK
        _fill_row(raw, _refl(y0 - 1, h), w, black, scale, clip_hi, bufs[0])
        _fill_row(raw, y0, w, black, scale, clip_hi, bufs[1])
        for y in range(y0, min(y0 + _BLOCK, h)):
            k = y - y0
            _fill_row(raw, _refl(y + 1, h), w, black, scale, clip_hi, bufs[(k + 2) % 3])
            gp, ca, cc = _row_layout(cidx, y)
            _bilinear_row(bufs[k % 3], bufs[(k + 1) % 3], bufs[(k + 2) % 3], w, gp, pa, pg, pc)
            for c in range(3):
                ma, mg, mc = m[c, ca], m[c, 1], m[c, cc]
                for x in range(w):
                    out[y, x, c] = ma * pa[x] + mg * pg[x] + mc * pc[x]


def fused_bilinear(counts: np.ndarray, cfa: str, black2x2: np.ndarray, white2x2: np.ndarray, gains: np.ndarray,
                   matrix: np.ndarray, ev: float, clip_highlights: bool, *, tonemap_name: str = "none",
                   tonemap_white: float | None = None,
                   encoding: str = "srgb", bits: int = 8, threads: int | None = None) -> np.ndarray:
    """Run the fused kernel on raw counts ``(H, W)`` uint16 → ``(H, W, 3)`` uint8/uint16, or float32
    scene-linear for ``bits=32`` (no tone curve, no encoding)."""
    from rawfield.isp.cfa import channel_index_np

    cidx = channel_index_np(cfa)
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
    lut, lut_max = tone_lut(tonemap_name, encoding, bits, tonemap_white)
    out = np.empty((*raw.shape, 3), lut.dtype)
    _fused_display(raw, cidx, black, scale, clip, m, lut, np.float32((lut.shape[0] - 1) / lut_max), out)
    return out
