"""Adaptive residual interpolation (``ari2017``, Monno et al. 2017) as numba passes, and the fused
develop around it: levels/WB/clip → numba ARI → matrix × 2^EV → tone LUT.

The same passes, windows, borders, constants and float64 arithmetic as the torch
:func:`rawfield.isp.demosaic_residual.ari2017` (the differentiable oracle in the tests; read its
module doc for the method); only the summation order differs: ~1e-12 after one guided filter, which
the iterations (each guided by the last estimate) carry to ~1e-6 of white on fine detail and ~1e-5 on
texture against clipped highlights, and a near-tied per-pixel iteration choice can flip (as between
the torch tiles). 5× faster than the torch one: each horizontal/vertical guided filter is two streamed
sweeps (running column sums of the window moments and a prefix sum along the row, then the fit; the
same for the weighted averaging), the new estimate, residual interpolation and criterion one more,
all with no per-op allocation (``rawfield bench demosaic`` prices it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from rawfield.isp.kernels.menon import fused_develop

_EPS = 1e-10  # guided-filter regularisation on the 0..255 scale (Monno et al.)


# -- stencils on stacks of planes (P, H, W), float64 ------------------------------------------------
@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _box_diag(zp, a, b, tmp, out):
    """Zero-padded sums over the rotated rectangle ``{(i+j, i-j): |i| ≤ a, |j| ≤ b}`` (as the torch
    ``box_diag``) of ``zp``, the stack zero-padded by ``a + b``: a main-diagonal line sum on a canvas
    ``b`` px larger than the image (``tmp``), then an anti-diagonal one."""
    n, h, w = out.shape
    P = a + b
    hh, ww = h + 2 * b, w + 2 * b
    for qy in prange(n * hh):
        q, yy = qy // hh, qy % hh
        t = tmp[q, yy]
        t[:] = 0.0
        for i in range(-a, a + 1):
            off = i + P - b
            row = zp[q, yy - b + i + P, off : off + ww]
            for xx in range(ww):
                t[xx] += row[xx]
    for qy in prange(n * h):
        q, y = qy // h, qy % h
        o = out[q, y]
        o[:] = 0.0
        for j in range(-b, b + 1):
            off = b - j
            row = tmp[q, y + j + b, off : off + w]
            for x in range(w):
                o[x] += row[x]


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _conv(src, ph, pw, dy, dx, wt, out):
    """True convolution on a mirror-padded stack (``ph``, ``pw`` px each side):
    ``out[y, x] = Σ_t wt[t] · src[y − dy[t], x − dx[t]]``."""
    n, h, w = out.shape
    for qy in prange(n * h):
        q, y = qy // h, qy % h
        o = out[q, y]
        o[:] = 0.0
        for t in range(wt.shape[0]):
            x0 = pw - dx[t]
            row = src[q, y + ph - dy[t], x0 : x0 + w]  # a view: plain indices below (they vectorise)
            k = wt[t]
            for x in range(w):
                o[x] += k * row[x]


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _mirror_pad(src, ph, pw, out):
    n, h, w = src.shape
    for qy in prange(n * (h + 2 * ph)):
        q, yy = qy // (h + 2 * ph), qy % (h + 2 * ph)
        y = abs(yy - ph)
        y = 2 * h - 2 - y if y >= h else y
        row, o, inner = src[q, y], out[q, yy], out[q, yy, pw : pw + w]
        for x in range(w):
            inner[x] = row[x]
        for j in range(pw):
            o[pw - 1 - j] = row[j + 1]
            o[pw + w + j] = row[w - 2 - j]


def _taps(rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = np.asarray(rows, np.float64)
    ii, jj = np.nonzero(k)
    return (ii - k.shape[0] // 2).astype(np.int64), (jj - k.shape[1] // 2).astype(np.int64), k[ii, jj]


def conv(x: np.ndarray, taps) -> np.ndarray:
    """True 2D convolution of ``(P, H, W)`` with mirror borders (``x[-1] = x[1]``, as the torch ``sparse_conv``)."""
    dy, dx, _ = taps
    ph, pw = int(np.abs(dy).max()), int(np.abs(dx).max())
    pad = np.empty((x.shape[0], x.shape[1] + 2 * ph, x.shape[2] + 2 * pw)) if ph or pw else x
    if ph or pw:
        _mirror_pad(x, ph, pw, pad)
    out = np.empty_like(x)
    _conv(pad, ph, pw, *taps, out)
    return out


# -- the masked guided filter (Kiku et al. 2016; MLRI's Laplacian slope) -----------------------------
@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _moments(I, p, M, out):
    """``out[k, c]`` = M, I·M, p·M, I²·M, p²·M, I·p·M."""
    c_, h, w = I.shape
    for qy in prange(c_ * h):
        c, y = qy // h, qy % h
        for x in range(w):
            i, v, m = I[c, y, x], p[c, y, x], M[c, y, x]
            out[0, c, y, x] = m
            out[1, c, y, x] = i * m
            out[2, c, y, x] = v * m
            out[3, c, y, x] = i * i * m
            out[4, c, y, x] = v * v * m
            out[5, c, y, x] = i * v * m


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _lap_moments(di, dp, ml, out):
    c_, h, w = di.shape
    for qy in prange(c_ * h):
        c, y = qy // h, qy % h
        for x in range(w):
            a, b, m = di[c, y, x], dp[c, y, x], ml[c, y, x]
            out[0, c, y, x] = a * b * m
            out[1, c, y, x] = a * a * m
            out[2, c, y, x] = m


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _coefficients(S, L, mlri, out):
    """Per window: slope a, offset b, and the weight 1 / RMS residual of its fit → ``out`` = wt, a·wt, b·wt."""
    _, c_, h, w = S.shape
    for qy in prange(c_ * h):
        c, y = qy // h, qy % h
        for x in range(w):
            n = S[0, c, y, x]
            if not n > 0.5:
                n = 1.0
            s_i, s_p, s_ii, s_pp, s_ip = S[1, c, y, x], S[2, c, y, x], S[3, c, y, x], S[4, c, y, x], S[5, c, y, x]
            m_i, m_p = s_i / n, s_p / n
            if mlri:
                a = L[0, c, y, x] / (L[1, c, y, x] + _EPS * max(L[2, c, y, x], 1.0))
            else:
                a = (s_ip / n - m_i * m_p) / (s_ii / n - m_i * m_i + _EPS)
            b = m_p - a * m_i
            dif = (s_ii * a * a + b * b * n + s_pp + 2 * a * b * s_i - 2 * b * s_p - 2 * a * s_ip) / n
            wt = 1.0 / math.sqrt(max(dif, 1e-6))
            out[0, c, y, x] = wt
            out[1, c, y, x] = a * wt
            out[2, c, y, x] = b * wt


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _tentative(B, I, out):
    _, c_, h, w = B.shape
    for qy in prange(c_ * h):
        c, y = qy // h, qy % h
        for x in range(w):
            ws = B[0, c, y, x] + 1e-4
            out[c, y, x] = B[1, c, y, x] / ws * I[c, y, x] + B[2, c, y, x] / ws


class _Geometry:
    """One pass's directional pieces (as the torch ``_Geometry``): window sums and the Laplacian taps
    (the residual interpolation and criterion gradient taps are :func:`_update`'s ±1 neighbours)."""

    def __init__(self, diagonal: bool, ri: tuple[int, int], mlri: tuple[int, int]) -> None:
        self.diagonal, self.ri, self.mlri = diagonal, ri, mlri
        if diagonal:
            lap = [[1, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, -2, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 1]]
            self.lap = _taps(lap)
        else:
            self.lap = _taps([[1, 0, -2, 0, 1]])

    def box(self, x: np.ndarray, along: int, across: int) -> np.ndarray:
        """Window sums of a stack ``(..., H, W)`` over the diagonal pass's rotated rectangles (the
        horizontal passes stream theirs inside :func:`_coefficients_hv`)."""
        shape, a, b = x.shape, along, across
        x = x.reshape(-1, *shape[-2:])
        out = np.empty_like(x)
        zp = np.zeros((x.shape[0], shape[-2] + 2 * (a + b), shape[-1] + 2 * (a + b)))
        zp[:, a + b : a + b + shape[-2], a + b : a + b + shape[-1]] = x
        _box_diag(zp, a, b, np.empty((x.shape[0], shape[-2] + 2 * b, shape[-1] + 2 * b)), out)
        return out.reshape(shape)


@njit(inline="always", error_model="numpy")
def _add_row(col, I, p, M, di, dp, ml, c, y, sgn, mlri):
    """Add (``sgn`` = 1) or remove (−1) row ``y``'s moments to the column sums ``col`` (K, W)."""
    ir, pr, mr = I[c, y], p[c, y], M[c, y]
    c0, c1, c2, c3, c4, c5 = col[0], col[1], col[2], col[3], col[4], col[5]
    for x in range(col.shape[1]):
        i, v, m = ir[x], pr[x], mr[x] * sgn
        c0[x] += m
        c1[x] += i * m
        c2[x] += v * m
        c3[x] += i * i * m
        c4[x] += v * v * m
        c5[x] += i * v * m
    if mlri:
        ar, br, qr = di[c, y], dp[c, y], ml[c, y]
        c6, c7, c8 = col[6], col[7], col[8]
        for x in range(col.shape[1]):
            a, b, q = ar[x], br[x], qr[x] * sgn
            c6[x] += a * b * q
            c7[x] += a * a * q
            c8[x] += q


@njit(inline="always", error_model="numpy")
def _prefix(col, rx, ext):
    """``ext[k, j]`` = Σ of ``col[k, :j − rx]`` (clamped at both ends), so the zero-padded window sum
    over ``[x − rx, x + rx]`` is ``ext[k, x + 2rx + 1] − ext[k, x]``."""
    k_, w = col.shape  # k_: a multiple of 3 — three independent running sums at a time
    for k in range(k_):
        for j in range(rx + 1):
            ext[k, j] = 0.0
    for k in range(0, k_, 3):
        a, b, c = col[k], col[k + 1], col[k + 2]
        ea, eb, ec = ext[k], ext[k + 1], ext[k + 2]
        ra, rb, rc = 0.0, 0.0, 0.0
        for j in range(w):
            ra += a[j]
            rb += b[j]
            rc += c[j]
            ea[j + rx + 1] = ra
            eb[j + rx + 1] = rb
            ec[j + rx + 1] = rc
        for j in range(w + rx + 1, w + 2 * rx + 1):
            ea[j] = ra
            eb[j] = rb
            ec[j] = rc


@njit(inline="always", error_model="numpy")
def _fit_row(ext, d, w, mlri, o0, o1, o2):
    """One row of window fits from the prefix sums ``ext`` (see :func:`_prefix`). (Views offset by
    ``d`` keep every index a plain ``x``: the loops vectorise.)"""
    n0, n1, n2, n3, n4, n5 = ext[0, :w], ext[1, :w], ext[2, :w], ext[3, :w], ext[4, :w], ext[5, :w]
    h0, h1, h2, h3, h4, h5 = ext[0, d:], ext[1, d:], ext[2, d:], ext[3, d:], ext[4, d:], ext[5, d:]
    for x in range(w):
        n = h0[x] - n0[x]
        n = n if n > 0.5 else 1.0
        inv = 1.0 / n
        m_i, m_p = (h1[x] - n1[x]) * inv, (h2[x] - n2[x]) * inv
        s_ii, s_ip = h3[x] - n3[x], h5[x] - n5[x]
        o1[x] = (s_ip * inv - m_i * m_p) / (s_ii * inv - m_i * m_i + _EPS)  # the RI slope; MLRI's below
        o0[x] = n
    if mlri:
        n6, n7, n8, h6, h7, h8 = ext[6, :w], ext[7, :w], ext[8, :w], ext[6, d:], ext[7, d:], ext[8, d:]
        for x in range(w):
            o1[x] = (h6[x] - n6[x]) / ((h7[x] - n7[x]) + _EPS * max(h8[x] - n8[x], 1.0))
    for x in range(w):
        n, a = o0[x], o1[x]
        inv = 1.0 / n
        s_i = h1[x] - n1[x]
        s_p = h2[x] - n2[x]
        s_ii = h3[x] - n3[x]
        s_pp = h4[x] - n4[x]
        s_ip = h5[x] - n5[x]
        b = s_p * inv - a * (s_i * inv)
        # mean squared residual of the window's own fit (uncentred, as the torch _guided)
        dif = (s_ii * a * a + b * b * n + s_pp + 2 * a * b * s_i - 2 * b * s_p - 2 * a * s_ip) * inv
        wt = 1.0 / math.sqrt(max(dif, 1e-6))
        o0[x] = wt
        o1[x] = a * wt
        o2[x] = b * wt


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _coefficients_hv(I, p, M, di, dp, ml, ry, rx, mlri, bands, out):
    """Moments, their ``(2ry+1) × (2rx+1)`` zero-padded window sums and each window's linear fit in
    one streamed sweep per (channel, band of rows): running column sums, prefix sums along the row.
    ``out`` ``(3, C, H, W)``: wt = 1 / RMS residual of the fit, a·wt, b·wt."""
    c_, h, w = I.shape
    k_ = 9 if mlri else 6
    d = 2 * rx + 1
    for task in prange(c_ * bands):
        c, band = task // bands, task % bands
        y0, y1 = band * h // bands, (band + 1) * h // bands
        col = np.zeros((k_, w))
        ext = np.empty((k_, w + d))
        for y in range(max(y0 - ry, 0), min(y0 + ry, h - 1) + 1):
            _add_row(col, I, p, M, di, dp, ml, c, y, 1.0, mlri)
        for y in range(y0, y1):
            _prefix(col, rx, ext)
            _fit_row(ext, d, w, mlri, out[0, c, y], out[1, c, y], out[2, c, y])
            if y + 1 < y1:
                if y + ry + 1 < h:
                    _add_row(col, I, p, M, di, dp, ml, c, y + ry + 1, 1.0, mlri)
                if y - ry >= 0:
                    _add_row(col, I, p, M, di, dp, ml, c, y - ry, -1.0, mlri)


@njit(inline="always", error_model="numpy")
def _add_b(col, B, c, y, sgn):
    for k in range(3):
        src, dst = B[k, c, y], col[k]
        for x in range(dst.shape[0]):
            dst[x] += sgn * src[x]


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _tentative_hv(B, I, ry, rx, bands, out):
    """Window sums of (wt, a·wt, b·wt), streamed as above → ``a̅·I + b̅`` (the weighted averages)."""
    _, c_, h, w = B.shape
    d = 2 * rx + 1
    for task in prange(c_ * bands):
        c, band = task // bands, task % bands
        y0, y1 = band * h // bands, (band + 1) * h // bands
        col = np.zeros((3, w))
        ext = np.empty((3, w + d))
        for y in range(max(y0 - ry, 0), min(y0 + ry, h - 1) + 1):
            _add_b(col, B, c, y, 1.0)
        for y in range(y0, y1):
            _prefix(col, rx, ext)
            o, g = out[c, y], I[c, y]
            n0, n1, n2, h0, h1, h2 = ext[0, :w], ext[1, :w], ext[2, :w], ext[0, d:], ext[1, d:], ext[2, d:]
            for x in range(w):
                inv = 1.0 / ((h0[x] - n0[x]) + 1e-4)
                o[x] = (h1[x] - n1[x]) * inv * g[x] + (h2[x] - n2[x]) * inv
            if y + 1 < y1:
                if y + ry + 1 < h:
                    _add_b(col, B, c, y + ry + 1, 1.0)
                if y - ry >= 0:
                    _add_b(col, B, c, y - ry, -1.0)


_BANDS = 8  # row bands per channel: the parallel tasks of the streamed sweeps


def _guided(I, p, M, geo: _Geometry, along: int, across: int, mlri: bool, Ml) -> np.ndarray:
    """Masked guided filter of ``p`` by ``I`` over samples ``M`` (``(C, H, W)``), MLRI slope over ``Ml``."""
    di, dp = (conv(I, geo.lap), conv(p, geo.lap)) if mlri else (I, p)
    B = np.empty((3, *I.shape))
    out = np.empty_like(I)
    if not geo.diagonal:
        bands = max(1, min(_BANDS, I.shape[1] // 64))
        _coefficients_hv(I, p, M, di, dp, Ml, across, along, mlri, bands, B)
        _tentative_hv(B, I, across, along, bands, out)
        return out
    S = np.empty((6, *I.shape))
    _moments(I, p, M, S)
    S = geo.box(S, along, across)
    if mlri:
        L = np.empty((3, *I.shape))
        _lap_moments(di, dp, Ml, L)
        L = geo.box(L, along, across)
    else:
        L = S[:3]
    _coefficients(S, L, mlri, B)
    B = geo.box(B, along, across)
    _tentative(B, I, out)
    return out


@njit(inline="always", error_model="numpy")
def _update_px(ob, te, oo, ff, pp, mm, pn, obm, tem, oom, ppm, mmm, obp, tep, oop, ppp, mmp, s0, s1, x, xm, xp):
    t, tm, tq = te[x], tem[xm], tep[xp]
    r0 = (ob[x] - t) * oo[x]
    rm = (obm[xm] - tm) * oom[xm]
    rp = (obp[xp] - tq) * oop[xp]
    pn[x] = ob[x] + (t + (0.5 * rm + r0 + 0.5 * rp)) * ff[x]
    s0[x] += abs((pp[x] - t) * mm[x])
    s1[x] += abs((ppm[xm] - tm) * mmm[xm] - (ppp[xp] - tq) * mmp[xp])


@njit(inline="always", error_model="numpy")
def _update_row(ob, te, oo, ff, pp, mm, pn, obm, tem, oom, ppm, mmm, obp, tep, oop, ppp, mmp, s0, s1):
    """One row of :func:`_update` for one channel: the neighbours are (row above/below for the
    diagonal pass, the same row otherwise) at x − 1 and x + 1, mirrored at the ends."""
    w = ob.shape[0]
    for x in range(1, w - 1):
        t, tm, tq = te[x], tem[x - 1], tep[x + 1]
        r0 = (ob[x] - t) * oo[x]
        rm = (obm[x - 1] - tm) * oom[x - 1]
        rp = (obp[x + 1] - tq) * oop[x + 1]
        pn[x] = ob[x] + (t + (0.5 * rm + r0 + 0.5 * rp)) * ff[x]
        s0[x] += abs((pp[x] - t) * mm[x])
        s1[x] += abs((ppm[x - 1] - tm) * mmm[x - 1] - (ppp[x + 1] - tq) * mmp[x + 1])
    _update_px(ob, te, oo, ff, pp, mm, pn, obm, tem, oom, ppm, mmm, obp, tep, oop, ppp, mmp, s0, s1, 0, 1, 1)
    _update_px(ob, te, oo, ff, pp, mm, pn, obm, tem, oom, ppm, mmm, obp, tep, oop, ppp, mmp, s0, s1,
               w - 1, w - 2, w - 2)


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _update(obs, tent, o, f, p, M, diagonal, p_new, sums):
    """One iteration's new estimate and criterion inputs, in one sweep (mirror borders):
    ``p_new = obs + (tent + interp((obs − tent)·o))·f``; with ``cri = (p − tent)·M``,
    ``sums[0] = Σ_c |cri|`` and ``sums[1] = Σ_c |grad(cri)|`` (the ±1 taps along the pass's direction:
    the same row for the horizontal pass, the main diagonal for the diagonal one)."""
    c_, h, w = obs.shape
    for y in prange(h):
        ym = (1 if y == 0 else y - 1) if diagonal else y + 0
        yp = (h - 2 if y == h - 1 else y + 1) if diagonal else y + 0
        s0, s1 = sums[0, y], sums[1, y]
        s0[:] = 0.0
        s1[:] = 0.0
        for c in range(c_):
            _update_row(obs[c, y], tent[c, y], o[c, y], f[c, y], p[c, y], M[c, y], p_new[c, y],
                        obs[c, ym], tent[c, ym], o[c, ym], p[c, ym], M[c, ym],
                        obs[c, yp], tent[c, yp], o[c, yp], p[c, yp], M[c, yp], s0, s1)


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _keep_best(sm, norm, region, p_new, best, w_best):
    """Criterion ``w = c² · grad`` (Gaussian-smoothed, normalised); where it is lower, keep ``p_new``."""
    c_, h, w = p_new.shape
    for y in prange(h):
        rr, nr, s0, s1, wb = region[0, y], norm[0, y], sm[0, y], sm[1, y], w_best[y]
        for x in range(w):
            c = s0[x] / nr[x] * rr[x]
            g = s1[x] / nr[x] * rr[x]
            v = c * c * g
            if v < wb[x]:
                wb[x] = v
                for k in range(c_):
                    best[k, y, x] = p_new[k, y, x]


def _gauss_taps():
    g = [math.exp(-(i * i) / 8.0) for i in range(-2, 3)]  # sigma = 2, separable
    s = sum(g)
    return _taps([[gi / s for gi in g]]), _taps([[gi / s] for gi in g])


_GAUSS = _gauss_taps()


def _smooth(x: np.ndarray) -> np.ndarray:
    """The 5 × 5 Gaussian (σ = 2) of the criterion, as two 1D passes."""
    return conv(conv(x, _GAUSS[0]), _GAUSS[1])


def _pass(obs, o, f, M, p0, guide, geo: _Geometry, iterations: int, region):
    """One directional ARI pass for RI and for MLRI (Monno et al. 2017, Algorithm 1): per filter
    ``(best estimate (C, H, W), its criterion (H, W))``."""
    norm = np.maximum(_smooth(region), 1e-12)
    out = []
    for use_lap, (along0, across0) in ((False, geo.ri), (True, geo.mlri)):
        p, best = p0, p0.copy()
        w_best = np.full(region.shape[-2:], np.inf)
        for k in range(iterations):
            along, across = along0 + k, across0 + k
            I = guide(p)
            tent = _guided(I, p, M, geo, along, across, use_lap, o)
            p_new, sums = np.empty_like(obs), np.empty((2, *obs.shape[-2:]))
            _update(obs, tent, o, f, p, M, geo.diagonal, p_new, sums)
            _keep_best(_smooth(sums), norm, region, p_new, best, w_best)
            p = p_new
        out.append((best, w_best))
    return out


def _combine(cands):
    ws = [1.0 / (w + 1e-10) for _, w in cands]
    return sum(w * v for w, (v, _) in zip(ws, cands, strict=True)) / sum(ws)


def _t(*xs):
    return [np.ascontiguousarray(np.swapaxes(x, -1, -2)) for x in xs]


def _flip(*xs):
    return [np.ascontiguousarray(x[..., ::-1]) for x in xs]


_HALF_HV = _taps([[0.5, 0, 0.5]])  # the linear interpolation of the initial estimate


def _green(x, rm, gm, bm, iterations):
    cands = []
    for vertical in (False, True):
        xx, r, g, b = _t(x, rm, gm, bm) if vertical else (x, rm, gm, bm)
        r_row = np.broadcast_to(r.max(-1, keepdims=True), r.shape)
        b_row = np.broadcast_to(b.max(-1, keepdims=True), b.shape)
        g_r, g_b = g * r_row, g * b_row
        o = np.stack([g_r, g_b, r, b])
        f = np.stack([r, b, g_r, g_b])
        M = np.stack([r_row, b_row, r_row, b_row])
        obs = xx * o
        p0 = obs + conv(xx[None], _HALF_HV) * f
        geo = _Geometry(False, ri=(2, 1), mlri=(4, 0))
        for best, w in _pass(obs, o, f, M, p0, lambda p: np.ascontiguousarray(p[[2, 3, 0, 1]]), geo, iterations,
                             np.ones((1, *xx.shape))):
            green = best[0] + best[1]
            cands.append(tuple(_t(green, w)) if vertical else (green, w))
    return _combine(cands)


def _rb_diagonal(x, rm, bm, green, iterations):
    cands = []
    for flip in (False, True):
        xx, r, b, g = _flip(x, rm, bm, green) if flip else (x, rm, bm, green)
        rb = r + b
        o, f = np.stack([r, b]), np.stack([b, r])
        obs = xx * o
        geo = _Geometry(True, ri=(2, 2), mlri=(2, 0))
        p0 = obs + conv(obs, _taps([[0.5, 0, 0], [0, 0, 0], [0, 0, 0.5]])) * f
        guide = np.stack([g * rb, g * rb])
        for best, w in _pass(obs, o, f, np.stack([rb, rb]), p0, lambda p, gd=guide: gd, geo, iterations,
                             rb[None]):
            cands.append(tuple(_flip(best, w)) if flip else (best, w))
    return _combine(cands)


def _rb_at_green(red, blue, rm, bm, green, iterations):
    cands = []
    for vertical in (False, True):
        rr, bb, r, b, g = _t(red, blue, rm, bm, green) if vertical else (red, blue, rm, bm, green)
        rb = r + b
        o, f = np.stack([rb, rb]), np.stack([1 - rb, 1 - rb])
        obs = np.stack([rr, bb]) * o
        p0 = obs + conv(obs, _HALF_HV) * f
        geo = _Geometry(False, ri=(2, 2), mlri=(2, 0))
        ones = np.ones_like(o)
        guide = np.stack([g, g])
        for best, w in _pass(obs, o, f, ones, p0, lambda p, gd=guide: gd, geo, iterations, ones[:1]):
            cands.append(tuple(_t(best, w)) if vertical else (best, w))
    return _combine(cands)


def _ari(x: np.ndarray, cidx: np.ndarray, y0: int, x0: int, iterations: int) -> np.ndarray:
    """ARI of one scaled float64 mosaic ``(H, W)`` whose top-left pixel has CFA phase ``(y0, x0)`` → ``(3, H, W)``."""
    h, w = x.shape
    c = cidx[(np.arange(h)[:, None] + y0) % 2, (np.arange(w)[None, :] + x0) % 2]
    rm, gm, bm = ((c == k).astype(np.float64) for k in range(3))
    green = _green(x, rm, gm, bm, iterations) * (1 - gm) + x * gm
    rb = _rb_diagonal(x, rm, bm, green, 2)
    red = x * rm + rb[0] * bm
    blue = x * bm + rb[1] * rm
    rb = _rb_at_green(red, blue, rm, bm, green, 2)
    return np.stack([red + rb[0] * gm, green, blue + rb[1] * gm])


_MIN_SIDE = 8
"""Mosaics with a side under this many pixels go to the torch implementation (its mirror borders
reflect repeatedly; the stencils here reflect once)."""


def ari_planes(mosaic: np.ndarray, cfa: str, iterations: int = 11, peak: float = 1.0, tile: int = 1024,
               margin: int = 64) -> np.ndarray:
    """ARI of a mosaic ``(H, W)`` (float, nominal range [0, ``peak``]) → ``(3, H, W)`` float64.

    The arguments are the torch :func:`~rawfield.isp.demosaic_residual.ari2017`'s, tiled the same way
    for the same ``tile`` and ``margin``; the default tile is larger here (1024 px: the margins cost 27%
    more pixels instead of 56%, and each tile's float64 planes take ~0.9 GB).
    """
    from rawfield.isp.cfa import channel_index_np

    if iterations < 1:
        raise ValueError(f"ari2017: iterations must be ≥ 1, got {iterations}")
    h, w = mosaic.shape
    if min(h, w) < _MIN_SIDE:  # the torch oracle's repeated mirror borders; nothing to gain here
        import torch

        from rawfield.isp.demosaic_residual import ari2017

        m = torch.from_numpy(np.asarray(mosaic, np.float64))[None]
        return ari2017(m, cfa, iterations, peak, tile, margin).numpy()
    cidx = channel_index_np(cfa)
    scale = 255.0 / peak
    x = np.asarray(mosaic, np.float64) * scale
    t, mg = tile + tile % 2, margin + margin % 2
    if t <= 0 or (h <= t + 2 * mg and w <= t + 2 * mg):
        out = _ari(x, cidx, 0, 0, iterations)
    else:
        out = np.empty((3, h, w))
        for y0 in range(0, h, t):
            for x0 in range(0, w, t):
                y1, x1 = min(y0 + t, h), min(x0 + t, w)
                a, b, c, d = max(y0 - mg, 0), min(y1 + mg, h), max(x0 - mg, 0), min(x1 + mg, w)
                res = _ari(np.ascontiguousarray(x[a:b, c:d]), cidx, a, c, iterations)
                out[:, y0:y1, x0:x1] = res[:, y0 - a : y1 - a, x0 - c : x1 - c]
    out /= scale
    return out


def fused_ari(counts: np.ndarray, cfa: str, black2x2: np.ndarray, white2x2: np.ndarray, gains: np.ndarray,
              matrix: np.ndarray, ev: float, clip_highlights: bool, *, tonemap_name: str = "none",
              tonemap_white: float | None = None, encoding: str = "srgb", bits: int = 8,
              iterations: int = 11) -> np.ndarray:
    """The default develop with ARI: levels/WB/clip → numba ARI → matrix × 2^EV → LUT (the signature of
    :func:`rawfield.isp.kernels.menon.fused_menon`; ``iterations``: the green pass's, as ``ari2017``)."""
    return fused_develop(lambda m, c: ari_planes(m, c, iterations).astype(np.float32), counts, cfa, black2x2,
                         white2x2, gains, matrix, ev, clip_highlights, tonemap_name=tonemap_name,
                         tonemap_white=tonemap_white, encoding=encoding, bits=bits)
