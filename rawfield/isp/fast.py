"""Fused fast path of the default develop (numba): levels → white balance → highlight clip →
bilinear demosaic → colour matrix × 2^EV → tone curve and display encoding through a 1D LUT →
quantise, in one pass over the uint16 mosaic with no float intermediates.

It computes exactly what the staged :class:`~rawfield.isp.Pipeline` computes for the same settings
(bilinear demosaic with mirror borders, per-channel tone curves), up to float32 rounding and the
LUT's sampling (nearest of 2^16 or 2^18 entries): max difference 1 code value (tests check it).
:func:`rawfield.isp.develop` uses it when the settings allow (bilinear demosaic; tonemap ``none``,
``hable`` or ``aces_narkowicz2015``; no defect repair); anything else runs the staged pipeline.
Menon 2007 (with refining) has a numba twin too (:func:`fused_menon`, eight stencil passes): same
decisions and values as the torch version to 1e-5.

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


FAST_DEMOSAIC = ("bilinear", "menon2007")


def can_fuse(config) -> bool:
    """True when the fused kernels reproduce the staged pipeline for ``config``."""
    return config.demosaic in FAST_DEMOSAIC and config.tonemap in FAST_TONEMAPS and not config.defects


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


# --- Menon 2007 (DDFAPD with refining) as numba passes -------------------------------------------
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
    from rawfield.isp.cfa import channel_index

    cidx = channel_index(cfa).numpy().astype(np.int64)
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
                encoding: str = "srgb", bits: int = 8) -> np.ndarray:
    """The default develop with Menon 2007: levels/WB/clip → numba Menon → matrix × 2^EV → LUT."""
    from rawfield.isp.cfa import channel_index

    cidx = channel_index(cfa).numpy().astype(np.int64)
    gain_map = np.asarray(gains, np.float64)[cidx]
    scale = (gain_map / np.maximum(white2x2 - black2x2, 1e-6)).astype(np.float32)
    raw = np.ascontiguousarray(counts)
    norm = np.empty(raw.shape, np.float32)
    _normalise(raw, cidx, np.asarray(black2x2, np.float32), scale, np.float32(1.0 if clip_highlights else np.inf), norm)
    r, g, b = menon_planes(norm, cfa)
    del norm
    m = (np.asarray(matrix, np.float64) * 2.0**ev).astype(np.float32)
    if bits == 32:
        out = np.empty((*raw.shape, 3), np.float32)
        _planes_linear(r, g, b, m, out)
        return out
    lut, lut_max = tone_lut(tonemap_name, encoding, bits)
    out = np.empty((*raw.shape, 3), lut.dtype)
    _planes_display(r, g, b, m, lut, np.float32((lut.shape[0] - 1) / lut_max), out)
    return out
