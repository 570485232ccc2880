"""The kernel accumulation of multi-frame super-resolution (numba), the hot loop of
:func:`rawfield.isp.merge.superres.accumulate`: every Bayer sample adds its anisotropic-kernel weight ×
value (and the wide fill kernel's) to the output pixels within ``radius`` px of its place on the
``scale``× grid — what the torch path computes (kept for other devices and gradients; the oracle in the
tests), as one serial scatter loop (no temporaries of samples × window; ~20× faster on 2 CPU threads).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(nogil=True, cache=True, fastmath=True, error_model="numpy")
def scatter(frames, positions, weights, cfa, kernels, scale, radius, fill_var, row0, num, den):
    """``frames (N, H, W)`` float32, ``positions (N, 2, H, W)`` float32 (y, x input px in the reference),
    ``weights (N, H, W)`` float32, ``cfa (2, 2)`` int64 colour of each site, ``kernels (3, h, w)`` float32
    inverse covariances → adds into ``num``, ``den`` ``(2, 3, oh, ow)`` float64 ([kernel, fill] × colour),
    whose row 0 is output row ``row0`` (a strip of the output; ``frames`` start on an even input row)."""
    n, hh, ww = frames.shape
    oh, ow = num.shape[2], num.shape[3]
    kh, kw = kernels.shape[1], kernels.shape[2]
    for z in range(n):
        for y in range(hh):
            for x in range(ww):
                w = weights[z, y, x]
                if w <= 0:
                    continue
                v = frames[z, y, x]
                c = cfa[y % 2, x % 2]
                py, px = positions[z, 0, y, x], positions[z, 1, y, x]
                qy, qx = (py + 0.5) * scale - 0.5, (px + 0.5) * scale - 0.5
                sy = min(max(int((py + 0.5) / 2), 0), kh - 1)
                sx = min(max(int((px + 0.5) / 2), 0), kw - 1)
                a, b, cc = kernels[0, sy, sx], kernels[1, sy, sx], kernels[2, sy, sx]
                cy, cx = np.round(qy), np.round(qx)
                for oy in range(-radius, radius + 1):
                    iy = int(cy) + oy - row0
                    if iy < 0 or iy >= oh:
                        continue
                    dy = (iy + row0 - qy) / scale
                    for ox in range(-radius, radius + 1):
                        ix = int(cx) + ox
                        if ix < 0 or ix >= ow:
                            continue
                        dx = (ix - qx) / scale
                        wk = math.exp(-0.5 * (a * dy * dy + 2 * b * dy * dx + cc * dx * dx)) * w
                        wf = math.exp(-0.5 * (dy * dy + dx * dx) / fill_var) * w
                        num[0, c, iy, ix] += wk * v
                        den[0, c, iy, ix] += wk
                        num[1, c, iy, ix] += wf * v
                        den[1, c, iy, ix] += wf
