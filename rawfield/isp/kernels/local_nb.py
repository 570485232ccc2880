"""Numba passes of the fused develop's ``local`` tone operator (:mod:`rawfield.isp.kernels.local`): the block
mean of log2 max-channel, and one per-pixel pass (the upsampled base's gain and detail boost, the roll-off, the
encoding LUT) — the numpy twin's values to within one code value."""

from __future__ import annotations

import math

from numba import njit, prange

from rawfield.isp.kernels import keep_torch_threads

keep_torch_threads()  # numba's pool must not reset torch's thread count (rawfield.isp.kernels)


@njit(parallel=True, nogil=True, cache=True)
def pool_logmax(lin, f, out):
    """``out (hh, ww)``: the mean over each ``f×f`` block of ``log2(clip(max channel, 1e-8, 1e6))`` of
    ``lin (H, W, 3)`` (a partial last block averaged over its pixels)."""
    h, w = lin.shape[0], lin.shape[1]
    hh, ww = out.shape
    for by in prange(hh):
        for bx in range(ww):
            s = 0.0
            n = 0
            for y in range(by * f, min(by * f + f, h)):
                for x in range(bx * f, min(bx * f + f, w)):
                    m = max(lin[y, x, 0], lin[y, x, 1], lin[y, x, 2])
                    s += math.log2(min(max(m, 1e-8), 1e6))
                    n += 1
            out[by, bx] = s / n


@njit(parallel=True, nogil=True, cache=True)
def apply_local(lin, base, compress, knee, c, detail, rknee, rtop, lut, out):
    """Per pixel of ``lin (H, W, 3)``: the base bilinear from ``base (hs, ws)`` (half-pixel centres), where it
    is above ``knee`` (and ``compress``) the gain ``knee + u / (1 + u c) − base`` plus the boosted detail, every
    channel scaled alike, the tanh roll-off of the largest channel above ``rknee`` towards ``rtop``, then the
    nearest entry of ``lut`` (2^16 samples of [0, 1]) into ``out (H, W, 3)``."""
    h, w = lin.shape[0], lin.shape[1]
    hs, ws = base.shape
    sy, sx = hs / h, ws / w
    n1 = lut.shape[0] - 1
    span = rtop - rknee
    for y in prange(h):
        py = max((y + 0.5) * sy - 0.5, 0.0)
        y0 = min(int(py), hs - 1)
        y1 = min(y0 + 1, hs - 1)
        fy = py - y0
        for x in range(w):
            r = min(max(lin[y, x, 0], 0.0), 1e6)
            g = min(max(lin[y, x, 1], 0.0), 1e6)
            b = min(max(lin[y, x, 2], 0.0), 1e6)
            m = max(r, g, b)
            if compress:
                px = max((x + 0.5) * sx - 0.5, 0.0)
                x0 = min(int(px), ws - 1)
                x1 = min(x0 + 1, ws - 1)
                fx = px - x0
                bb = ((1.0 - fy) * ((1.0 - fx) * base[y0, x0] + fx * base[y0, x1])
                      + fy * ((1.0 - fx) * base[y1, x0] + fx * base[y1, x1]))
                if bb > knee:
                    u = bb - knee
                    den = 1.0 + u * c
                    k = 2.0 ** (knee + u / den - bb + detail * (1.0 - 1.0 / (den * den))
                                * (math.log2(max(m, 1e-8)) - bb))
                    r *= k
                    g *= k
                    b *= k
                    m *= k
            if m > rknee:
                s = (rknee + span * math.tanh((m - rknee) / span)) / m
                r *= s
                g *= s
                b *= s
            out[y, x, 0] = lut[min(max(int(r * n1 + 0.5), 0), n1)]
            out[y, x, 1] = lut[min(max(int(g * n1 + 0.5), 0), n1)]
            out[y, x, 2] = lut[min(max(int(b * n1 + 0.5), 0), n1)]
