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

STEEP = 1e3
"""Above this ``a + |b| + c`` (a kernel narrower than ~0.03 input px) a sample's weights are computed cell by cell:
the recurrence's ratios could leave float64's range."""


@njit(nogil=True, cache=True, fastmath=True, error_model="numpy")
def scatter(frames, positions, weights, cfa, kernels, scale, radius, fill_var, row0, num, den):
    """``frames (N, H, W)`` float32, ``positions (N, 2, H, W)`` float32 (y, x input px in the reference),
    ``weights (N, H, W)`` float32, ``cfa (2, 2)`` int64 colour of each site, ``kernels (3, h, w)`` float32
    inverse covariances → adds into ``num``, ``den`` ``(2, 3, oh, ow)`` float64 ([kernel, fill] × colour),
    whose row 0 is output row ``row0`` (a strip of the output; ``frames`` start on an even input row).

    Along an output row the kernel's weight ``exp(−q/2)``, ``q = a·dy² + 2b·dy·dx + c·dx²``, steps by a ratio
    that itself steps by ``exp(−c·h²)`` (``h = 1/scale``, dx's step), and the isotropic fill kernel is a product
    of a row and a column factor: 2 exponentials a row and 2r + 2 a sample instead of 2 a window cell."""
    n, hh, ww = frames.shape
    oh, ow = num.shape[2], num.shape[3]
    kh, kw = kernels.shape[1], kernels.shape[2]
    k = 2 * radius + 1
    fx = np.empty(k)
    h = 1.0 / scale
    for z in range(n):
        for y in range(hh):
            for x in range(ww):
                w = weights[z, y, x]
                if w <= 0:
                    continue
                py = positions[z, 0, y, x]
                qy = (py + 0.5) * scale - 0.5
                cy = int(np.round(qy))
                if cy + radius < row0 or cy - radius >= row0 + oh:
                    continue  # lands outside this band of rows
                px = positions[z, 1, y, x]
                qx = (px + 0.5) * scale - 0.5
                cx = int(np.round(qx))
                v = frames[z, y, x]
                c = cfa[y % 2, x % 2]
                sy = min(max(int((py + 0.5) / 2), 0), kh - 1)
                sx = min(max(int((px + 0.5) / 2), 0), kw - 1)
                a, b, cc = float(kernels[0, sy, sx]), float(kernels[1, sy, sx]), float(kernels[2, sy, sx])
                dx0 = (cx - radius - qx) * h  # the window's first column
                for j in range(k):
                    d = dx0 + j * h
                    fx[j] = math.exp(-0.5 * d * d / fill_var)
                steep = a + abs(b) + cc > STEEP
                kappa = math.exp(-cc * h * h)
                for oy in range(-radius, radius + 1):
                    iy = cy + oy - row0
                    if iy < 0 or iy >= oh:
                        continue
                    dy = (iy + row0 - qy) * h
                    fy = math.exp(-0.5 * dy * dy / fill_var) * w
                    e = math.exp(-0.5 * (a * dy * dy + 2 * b * dy * dx0 + cc * dx0 * dx0)) * w
                    rho = math.exp(-(b * dy + cc * dx0) * h - 0.5 * cc * h * h)
                    for j in range(k):
                        ix = cx - radius + j
                        if steep and j > 0:
                            d = dx0 + j * h
                            e = math.exp(-0.5 * (a * dy * dy + 2 * b * dy * d + cc * d * d)) * w
                        if 0 <= ix < ow:
                            wf = fy * fx[j]
                            num[0, c, iy, ix] += e * v
                            den[0, c, iy, ix] += e
                            num[1, c, iy, ix] += wf * v
                            den[1, c, iy, ix] += wf
                        if not steep:
                            e *= rho
                            rho *= kappa
