"""Menon 2007 (DDFAPD with refining, Menon et al. 2007) as numba stencil passes, and the fused
develop around it: levels/WB/clip → numba Menon → matrix × 2^EV → tone LUT. Same decisions and
values as the torch :func:`rawfield.isp.demosaic.menon2007` (the oracle in the tests) to 1e-5.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from rawfield.isp.kernels import keep_torch_threads
from rawfield.isp.kernels.bilinear import _refl
from rawfield.isp.kernels.tone import tone_lut

keep_torch_threads()  # numba's pool must not reset torch's thread count (rawfield.isp.kernels)

# Same maths, order and mirror borders as rawfield.isp.demosaic.menon2007 (its torch twin is the
# oracle in the tests). Arrays are (H, W) float32; ``c`` is the colour index map of the 2x2 tile.


@njit(parallel=True, nogil=True, cache=True)
def _normalise(raw, cidx, black, scale, clip_hi, out):
    h, w = raw.shape
    for y in prange(h):
        for x in range(w):
            out[y, x] = min((raw[y, x] - black[y & 1, x & 1]) * scale[y & 1, x & 1], clip_hi)


@njit(parallel=True, nogil=True, cache=True)
def _menon_green(m, cidx, gh, gv, ch, cv):
    h, w = m.shape
    for y in prange(h):
        for x in range(w):
            v = m[y, x]
            if cidx[y & 1, x & 1] == 1:
                gh[y, x] = v
                gv[y, x] = v
                ch[y, x] = 0.0
                cv[y, x] = 0.0
            else:
                a = 0.5 * (m[y, _refl(x - 1, w)] + m[y, _refl(x + 1, w)]) + 0.5 * v
                gh[y, x] = a - 0.25 * (m[y, _refl(x - 2, w)] + m[y, _refl(x + 2, w)])
                b = 0.5 * (m[_refl(y - 1, h), x] + m[_refl(y + 1, h), x]) + 0.5 * v
                gv[y, x] = b - 0.25 * (m[_refl(y - 2, h), x] + m[_refl(y + 2, h), x])
                ch[y, x] = v - gh[y, x]
                cv[y, x] = v - gv[y, x]


@njit(parallel=True, nogil=True, cache=True)
def _menon_gradients(ch, cv, dh, dv):
    h, w = ch.shape
    for y in prange(h):
        for x in range(w):
            dh[y, x] = abs(ch[y, x] - ch[y, _refl(x + 2, w)])
            dv[y, x] = abs(cv[y, x] - cv[_refl(y + 2, h), x])


@njit(parallel=True, nogil=True, cache=True)
def _menon_decide(dh, dv, gh, gv, horiz):
    """Directional classifier (true convolution with the paper's 5x5 kernel and its transpose);
    writes the chosen green into ``gh`` and the decision into ``horiz``."""
    h, w = dh.shape
    for y in prange(h):
        ym1, yp1, ym2, yp2 = _refl(y - 1, h), _refl(y + 1, h), _refl(y - 2, h), _refl(y + 2, h)
        for x in range(w):
            xm1, xp1, xm2, xp2 = _refl(x - 1, w), _refl(x + 1, w), _refl(x - 2, w), _refl(x + 2, w)
            s_h = (dh[yp2, x] + dh[yp2, xm2] + dh[yp1, xm1] + 3.0 * dh[y, x] + 3.0 * dh[y, xm2]
                   + dh[ym1, xm1] + dh[ym2, x] + dh[ym2, xm2])
            s_v = (dv[y, xp2] + dv[ym2, xp2] + dv[ym1, xp1] + 3.0 * dv[y, x] + 3.0 * dv[ym2, x]
                   + dv[ym1, xm1] + dv[y, xm2] + dv[ym2, xm2])
            hz = s_v >= s_h
            horiz[y, x] = hz
            if not hz:
                gh[y, x] = gv[y, x]


@njit(parallel=True, nogil=True, cache=True)
def _menon_rb_at_green(m, cidx, g, r, b):
    h, w = m.shape
    for y in prange(h):
        for x in range(w):
            c = cidx[y & 1, x & 1]
            v = m[y, x]
            r[y, x] = v if c == 0 else 0.0
            b[y, x] = v if c == 2 else 0.0
    for y in prange(h):
        for x in range(w):
            if cidx[y & 1, x & 1] != 1:
                continue
            xm, xp, ym, yp = _refl(x - 1, w), _refl(x + 1, w), _refl(y - 1, h), _refl(y + 1, h)
            dh = 0.5 * (m[y, xm] + m[y, xp]) - 0.5 * (g[y, xm] + g[y, xp])  # the row's other colour
            dvv = 0.5 * (m[ym, x] + m[yp, x]) - 0.5 * (g[ym, x] + g[yp, x])
            if cidx[y & 1, (x + 1) & 1] == 0:  # red left/right, blue above/below
                r[y, x] = g[y, x] + dh
                b[y, x] = g[y, x] + dvv
            else:
                b[y, x] = g[y, x] + dh
                r[y, x] = g[y, x] + dvv


@njit(parallel=True, nogil=True, cache=True)
def _menon_rb_at_rb(cidx, horiz, r, b):
    h, w = r.shape
    for y in prange(h):
        for x in range(w):
            c = cidx[y & 1, x & 1]
            if c == 1:
                continue
            if horiz[y, x]:
                i0, j0, i1, j1 = _refl(y, h), _refl(x - 1, w), _refl(y, h), _refl(x + 1, w)
            else:
                i0, j0, i1, j1 = _refl(y - 1, h), _refl(x, w), _refl(y + 1, h), _refl(x, w)
            if c == 2:  # red at a blue site
                r[y, x] = b[y, x] + 0.5 * (r[i0, j0] + r[i1, j1]) - 0.5 * (b[i0, j0] + b[i1, j1])
    for y in prange(h):
        for x in range(w):
            if cidx[y & 1, x & 1] != 0:
                continue
            if horiz[y, x]:
                i0, j0, i1, j1 = _refl(y, h), _refl(x - 1, w), _refl(y, h), _refl(x + 1, w)
            else:
                i0, j0, i1, j1 = _refl(y - 1, h), _refl(x, w), _refl(y + 1, h), _refl(x, w)
            b[y, x] = r[y, x] + 0.5 * (b[i0, j0] + b[i1, j1]) - 0.5 * (r[i0, j0] + r[i1, j1])


@njit(inline="always")
def _along(a, o, y, x, h, w, hz):
    """Mean of (a - o) over 3 pixels along the chosen direction."""
    if hz:
        xm, xp = _refl(x - 1, w), _refl(x + 1, w)
        return (a[y, xm] - o[y, xm] + a[y, x] - o[y, x] + a[y, xp] - o[y, xp]) / 3.0
    ym, yp = _refl(y - 1, h), _refl(y + 1, h)
    return (a[ym, x] - o[ym, x] + a[y, x] - o[y, x] + a[yp, x] - o[yp, x]) / 3.0


@njit(parallel=True, nogil=True, cache=True)
def _menon_refine(cidx, horiz, r, g, b, g2, r2, b2):
    """Menon 2007 §III-D refining, into (r2, g2, b2)."""
    h, w = g.shape
    for y in prange(h):
        for x in range(w):
            c = cidx[y & 1, x & 1]
            if c == 2:
                g2[y, x] = b[y, x] - _along(b, g, y, x, h, w, horiz[y, x])
            elif c == 0:
                g2[y, x] = r[y, x] - _along(r, g, y, x, h, w, horiz[y, x])
            else:
                g2[y, x] = g[y, x]
    for y in prange(h):
        for x in range(w):
            r2[y, x] = r[y, x]
            b2[y, x] = b[y, x]
            if cidx[y & 1, x & 1] != 1:
                continue
            xm, xp, ym, yp = _refl(x - 1, w), _refl(x + 1, w), _refl(y - 1, h), _refl(y + 1, h)
            gv = g2[y, x]
            rv = 0.5 * (r[ym, x] - g2[ym, x] + r[yp, x] - g2[yp, x])
            rh = 0.5 * (r[y, xm] - g2[y, xm] + r[y, xp] - g2[y, xp])
            bv = 0.5 * (b[ym, x] - g2[ym, x] + b[yp, x] - g2[yp, x])
            bh = 0.5 * (b[y, xm] - g2[y, xm] + b[y, xp] - g2[y, xp])
            if cidx[y & 1, (x + 1) & 1] == 0:  # red row: red left/right, blue above/below
                r2[y, x] = gv + rh
                b2[y, x] = gv + bv
            else:
                r2[y, x] = gv + rv
                b2[y, x] = gv + bh
    for y in prange(h):  # r - b along the direction, from the refined r2/b2 (copy into r/b first)
        for x in range(w):
            r[y, x] = r2[y, x]
            b[y, x] = b2[y, x]
    for y in prange(h):
        for x in range(w):
            c = cidx[y & 1, x & 1]
            if c == 2:
                r2[y, x] = b[y, x] + _along(r, b, y, x, h, w, horiz[y, x])
            elif c == 0:
                b2[y, x] = r[y, x] - _along(r, b, y, x, h, w, horiz[y, x])


@njit(parallel=True, nogil=True, cache=True)
def _planes_display(r, g, b, m, lut, lut_scale, out):
    h, w = r.shape
    n = lut.shape[0] - 1
    for y in prange(h):
        for x in range(w):
            rv, gv, bv = r[y, x], g[y, x], b[y, x]
            for c in range(3):
                t = (m[c, 0] * rv + m[c, 1] * gv + m[c, 2] * bv) * lut_scale + np.float32(0.5)
                i = 0 if t < 0 else (n if t >= n else np.int64(t))
                out[y, x, c] = lut[i]


@njit(parallel=True, nogil=True, cache=True)
def _planes_linear(r, g, b, m, out):
    h, w = r.shape
    for y in prange(h):
        for x in range(w):
            rv, gv, bv = r[y, x], g[y, x], b[y, x]
            for c in range(3):
                out[y, x, c] = m[c, 0] * rv + m[c, 1] * gv + m[c, 2] * bv


def menon_planes(mosaic: np.ndarray, cfa: str, refining: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Menon 2007 on a normalised float32 mosaic ``(H, W)`` (H, W >= 6) → R, G, B planes."""
    from rawfield.isp.cfa import channel_index_np

    cidx = channel_index_np(cfa)
    m = np.ascontiguousarray(mosaic, dtype=np.float32)
    gh, gv, ch, cv = (np.empty_like(m) for _ in range(4))
    _menon_green(m, cidx, gh, gv, ch, cv)
    dh, dv = np.empty_like(m), np.empty_like(m)
    _menon_gradients(ch, cv, dh, dv)
    horiz = np.empty(m.shape, np.bool_)
    _menon_decide(dh, dv, gh, gv, horiz)
    g, r, b = gh, ch, cv  # reuse buffers
    del gv
    _menon_rb_at_green(m, cidx, g, r, b)
    _menon_rb_at_rb(cidx, horiz, r, b)
    if not refining:
        return r, g, b
    g2, r2, b2 = dh, dv, np.empty_like(m)
    _menon_refine(cidx, horiz, r, g, b, g2, r2, b2)
    return r2, g2, b2


def fused_menon(counts: np.ndarray, cfa: str, black2x2: np.ndarray, white2x2: np.ndarray, gains: np.ndarray,
                matrix: np.ndarray, ev: float, clip_highlights: bool, *, tonemap_name: str = "none",
                tonemap_white: float | None = None,
                encoding: str = "srgb", bits: int = 8) -> np.ndarray:
    """The default develop with Menon 2007: levels/WB/clip → numba Menon → matrix × 2^EV → LUT."""
    return fused_develop(menon_planes, counts, cfa, black2x2, white2x2, gains, matrix, ev, clip_highlights,
                         tonemap_name=tonemap_name, tonemap_white=tonemap_white, encoding=encoding, bits=bits)


def fused_develop(planes, counts: np.ndarray, cfa: str, black2x2: np.ndarray, white2x2: np.ndarray,
                  gains: np.ndarray, matrix: np.ndarray, ev: float, clip_highlights: bool, *,
                  tonemap_name: str = "none", tonemap_white: float | None = None, encoding: str = "srgb",
                  bits: int = 8) -> np.ndarray:
    """Levels/WB/clip of the uint16 ``counts`` ``(H, W)`` → ``planes(mosaic float32, cfa) -> (R, G, B)``
    (a demosaic) → matrix × 2^EV → tone LUT; ``(H, W, 3)`` uint8 / uint16, or float32 for ``bits`` 32."""
    from rawfield.isp.cfa import channel_index_np

    cidx = channel_index_np(cfa)
    gain_map = np.asarray(gains, np.float64)[cidx]
    scale = (gain_map / np.maximum(white2x2 - black2x2, 1e-6)).astype(np.float32)
    raw = np.ascontiguousarray(counts)
    norm = np.empty(raw.shape, np.float32)
    _normalise(raw, cidx, np.asarray(black2x2, np.float32), scale, np.float32(1.0 if clip_highlights else np.inf), norm)
    r, g, b = planes(norm, cfa)
    del norm
    m = (np.asarray(matrix, np.float64) * 2.0**ev).astype(np.float32)
    if bits == 32:
        out = np.empty((*raw.shape, 3), np.float32)
        _planes_linear(r, g, b, m, out)
        return out
    lut, lut_max = tone_lut(tonemap_name, encoding, bits, tonemap_white)
    out = np.empty((*raw.shape, 3), lut.dtype)
    _planes_display(r, g, b, m, lut, np.float32((lut.shape[0] - 1) / lut_max), out)
    return out
