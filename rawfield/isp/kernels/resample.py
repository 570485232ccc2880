"""Bicubic resampling of a demosaiced frame at moved CFA sites (numba), the hot loop of the burst
merge's demosaic warp (:func:`rawfield.isp.merge.warp.resample_planes`).

It reads the demosaic as its 12 site planes (colour × CFA phase, as the plane convolution makes them),
lays each frame's three colours out at full resolution (one pass), and samples, for each reference site
``s`` of colour ``c``, colour ``c`` at ``(2i + sy + 2·dy, 2j + sx + 2·dx)`` mosaic px with Keys' cubic
convolution (a = −0.75) and each tap clamped to the frame — what ``torch.nn.functional.grid_sample(...,
mode="bicubic", padding_mode="border", align_corners=True)`` computes, to its float32 coordinate rounding
(the torch path, kept for other devices, is the oracle in the tests). On 2 CPU threads the sampling is ~4×
faster than grid_sample, the whole resampling (with the demosaic convolution) 1.8×. Sub-pixel parts under
``deadzone`` plane px are dropped, as in the torch path.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from rawfield.isp.kernels import keep_torch_threads

keep_torch_threads()  # numba's pool must not reset torch's thread count (rawfield.isp.kernels)

_A = np.float32(-0.75)


@njit(inline="always", fastmath=True)
def _keys(t):
    """Keys' cubic weights of the taps at −1, 0, 1, 2 for a fractional position ``t`` in [0, 1)."""
    a = _A
    u = t + np.float32(1.0)
    w0 = ((a * u - np.float32(5.0) * a) * u + np.float32(8.0) * a) * u - np.float32(4.0) * a
    w1 = ((a + np.float32(2.0)) * t - (a + np.float32(3.0))) * t * t + np.float32(1.0)
    v = np.float32(1.0) - t
    w2 = ((a + np.float32(2.0)) * v - (a + np.float32(3.0))) * v * v + np.float32(1.0)
    u = np.float32(2.0) - t
    w3 = ((a * u - np.float32(5.0) * a) * u + np.float32(8.0) * a) * u - np.float32(4.0) * a
    return w0, w1, w2, w3


@njit(parallel=True, nogil=True, cache=True, fastmath=True, error_model="numpy")
def bicubic_sites(sites, field, chan, deadzone, out):
    """``sites (M, 12, h, w)`` float32 (plane ``4c + 2·(Y%2) + X%2`` holds colour ``c`` at the mosaic
    pixels of that phase), ``field (M, 2, h, w)`` float32 (dy, dx in plane px), ``chan (4,)`` int64
    (the colour of each CFA site) → ``out (M, 4, h, w)`` float32 (module doc). Each frame's three
    colours are first laid out at full resolution (one pass), so the 16 taps are plain loads."""
    m_n, _, h, w = sites.shape
    hh, ww = 2 * h, 2 * w
    dz = np.float32(deadzone)
    img = np.empty((3, hh, ww), dtype=np.float32)
    for m in range(m_n):
        for r in prange(3 * h):
            c, i = r // h, r % h
            for p in range(2):
                for j in range(w):
                    img[c, 2 * i + p, 2 * j] = sites[m, 4 * c + 2 * p, i, j]
                    img[c, 2 * i + p, 2 * j + 1] = sites[m, 4 * c + 2 * p + 1, i, j]
        for r in prange(4 * h):
            s, i = r // h, r % h
            sy, sx = s // 2, s % 2
            im = img[chan[s]]
            for j in range(w):
                fy = field[m, 0, i, j]
                fx = field[m, 1, i, j]
                ry, rx = np.float32(np.rint(fy)), np.float32(np.rint(fx))
                if abs(fy - ry) < dz:
                    fy = ry
                if abs(fx - rx) < dz:
                    fx = rx
                y = np.float32(2 * i + sy) + np.float32(2.0) * fy
                x = np.float32(2 * j + sx) + np.float32(2.0) * fx
                y0, x0 = np.floor(y), np.floor(x)
                wy0, wy1, wy2, wy3 = _keys(np.float32(y - y0))
                wx0, wx1, wx2, wx3 = _keys(np.float32(x - x0))
                iy, ix = np.int64(y0) - 1, np.int64(x0) - 1
                if iy >= 0 and iy + 3 < hh and ix >= 0 and ix + 3 < ww:  # inside: no clamping
                    y_0, y_1, y_2, y_3 = iy, iy + 1, iy + 2, iy + 3
                    x_0, x_1, x_2, x_3 = ix, ix + 1, ix + 2, ix + 3
                else:  # each tap clamped to the frame (grid_sample's border padding)
                    y_0, y_1 = min(max(iy, 0), hh - 1), min(max(iy + 1, 0), hh - 1)
                    y_2, y_3 = min(max(iy + 2, 0), hh - 1), min(max(iy + 3, 0), hh - 1)
                    x_0, x_1 = min(max(ix, 0), ww - 1), min(max(ix + 1, 0), ww - 1)
                    x_2, x_3 = min(max(ix + 2, 0), ww - 1), min(max(ix + 3, 0), ww - 1)
                r0 = wx0 * im[y_0, x_0] + wx1 * im[y_0, x_1] + wx2 * im[y_0, x_2] + wx3 * im[y_0, x_3]
                r1 = wx0 * im[y_1, x_0] + wx1 * im[y_1, x_1] + wx2 * im[y_1, x_2] + wx3 * im[y_1, x_3]
                r2 = wx0 * im[y_2, x_0] + wx1 * im[y_2, x_1] + wx2 * im[y_2, x_2] + wx3 * im[y_2, x_3]
                r3 = wx0 * im[y_3, x_0] + wx1 * im[y_3, x_1] + wx2 * im[y_3, x_2] + wx3 * im[y_3, x_3]
                out[m, s, i, j] = wy0 * r0 + wy1 * r1 + wy2 * r2 + wy3 * r3
    return out
