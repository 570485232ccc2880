"""Adaptive residual interpolation (``ari2017``, Monno et al. 2017) as numba passes, and the fused
develop around it: levels/WB/clip → numba ARI → matrix × 2^EV → tone LUT.

The same passes, windows, borders, constants and float64 arithmetic as the torch
:func:`rawfield.isp.demosaic_residual.ari2017` (the differentiable oracle in the tests; read its
module doc for the method); only the summation order differs: ~1e-12 after one guided filter, which
the iterations (each guided by the last estimate) carry to ~1e-6 of white on fine detail and ~1e-5 on
texture against clipped highlights, and a near-tied per-pixel iteration choice can flip (as between
the torch tiles). Faster than the torch one (``rawfield bench demosaic`` prices both): each
horizontal/vertical guided filter is two streamed sweeps (running column sums of the window moments and
a prefix sum along the row, then the fit; the same for the weighted averaging), the new estimate,
residual interpolation and criterion one more. What the masks make zero is not computed: rows without
samples add no moments, and the rows whose estimate the update multiplies by zero are neither averaged
nor updated; the green pass's channel pairs that guide each other (G and R on R rows, G and B on B
rows) share one set of window sums (the same six moments, guide and estimate exchanged). The scratch
planes are allocated once per stage and reused by every iteration (a fresh plane of this size is mapped
anew and page-faults on first touch). Each of these leaves the output bit for bit as it was.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from rawfield.isp.kernels import keep_torch_threads
from rawfield.isp.kernels.menon import fused_develop

keep_torch_threads()  # numba's pool must not reset torch's thread count (rawfield.isp.kernels)

_EPS = 1e-10  # guided-filter regularisation on the 0..255 scale (Monno et al.)


# -- stencils on stacks of planes (P, H, W), float64 ------------------------------------------------
@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _box_diag(x, a, b, tmp, out):
    """Zero-padded sums over the rotated rectangle ``{(i+j, i-j): |i| ≤ a, |j| ≤ b}`` (as the torch
    ``box_diag``) of the stack ``x`` ``(n, H, W)``: a main-diagonal line sum on a canvas ``b`` px larger
    than the image (``tmp``; the terms outside the image are zero and skipped), then an anti-diagonal one."""
    n, h, w = out.shape
    hh, ww = h + 2 * b, w + 2 * b
    for qy in prange(n * hh):
        q, yy = qy // hh, qy % hh
        t = tmp[q, yy]
        t[:] = 0.0
        for i in range(-a, a + 1):
            r, s = yy - b + i, i - b  # canvas (yy, xx) takes image (r, xx + s)
            if r < 0 or r >= h:
                continue
            lo, hi = max(0, -s), min(ww, w - s)
            tv, rv = t[lo:hi], x[q, r, lo + s : hi + s]
            for k in range(hi - lo):
                tv[k] += rv[k]
    for qy in prange(n * h):
        q, y = qy // h, qy % h
        o = out[q, y]
        o[:] = 0.0
        for j in range(-b, b + 1):
            off = b - j
            row = tmp[q, y + j + b, off : off + w]
            for k in range(w):
                o[k] += row[k]


@njit(inline="always")
def _mirror(i, n):
    """Index ``i`` reflected once about both ends of ``[0, n)`` (``x[-1] = x[1]``, ``x[n] = x[n - 2]``)."""
    i = abs(i)
    return 2 * n - 2 - i if i >= n else i


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _conv(src, dy, dx, wt, out):
    """True convolution with mirror borders, no padded copy:
    ``out[y, x] = Σ_t wt[t] · src[y − dy[t], x − dx[t]]`` (taps summed in order, as a padded sweep would)."""
    n, h, w = out.shape
    for qy in prange(n * h):
        q, y = qy // h, qy % h
        o = out[q, y]
        o[:] = 0.0
        for t in range(wt.shape[0]):
            row, k, d = src[q, _mirror(y - dy[t], h)], wt[t], dx[t]
            lo, hi = max(d, 0), w + min(d, 0)  # x − d inside the row for lo ≤ x < hi
            ov, rv = o[lo:hi], row[lo - d : hi - d]  # views: plain indices below (they vectorise)
            for x in range(hi - lo):
                ov[x] += k * rv[x]
            for x in range(lo):
                o[x] += k * row[_mirror(x - d, w)]
            for x in range(hi, w):
                o[x] += k * row[_mirror(x - d, w)]


def _taps(rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = np.asarray(rows, np.float64)
    ii, jj = np.nonzero(k)
    return (ii - k.shape[0] // 2).astype(np.int64), (jj - k.shape[1] // 2).astype(np.int64), k[ii, jj]


def conv(x: np.ndarray, taps, out: np.ndarray | None = None) -> np.ndarray:
    """True 2D convolution of ``(P, H, W)`` with mirror borders (``x[-1] = x[1]``, as the torch
    ``sparse_conv``; the taps reach less than a side), into ``out`` if given."""
    out = np.empty_like(x) if out is None else out
    _conv(x, *taps, out)
    return out


class _Buffers:
    """Scratch arrays reused across the iterations, one per name (re-made when its shape changes): a
    fresh array of this size is mapped anew and page-faults on first touch, which cost ~20% of the
    method's time when every iteration allocated its planes."""

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}

    def clear(self) -> None:
        """Drop them (between the stages, whose planes differ: the peak stays one stage's)."""
        self._arrays.clear()

    def __call__(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        a = self._arrays.get(name)
        if a is None or a.shape != tuple(shape):
            self._arrays.pop(name, None)
            a = self._arrays[name] = np.empty(shape)
        return a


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

    def box(self, x: np.ndarray, along: int, across: int, ws: _Buffers, name: str) -> np.ndarray:
        """Window sums of a stack ``(..., H, W)`` over the diagonal pass's rotated rectangles (the
        horizontal passes stream theirs inside :func:`_coefficients_hv`), in ``ws``'s ``name`` buffers."""
        shape, a, b = x.shape, along, across
        x = x.reshape(-1, *shape[-2:])
        n, h, w = x.shape
        out = ws(name + "_box", x.shape)
        _box_diag(x, a, b, ws(name + "_tmp", (n, h + 2 * b, w + 2 * b)), out)
        return out.reshape(shape)


class _Guide:
    """Each iteration's guide, as ``(stack, order)``: channel ``c``'s guide is ``stack[order[c]]`` — a
    fixed stack (the R/B passes: green), or the estimate itself in another order (the green pass: R's
    estimate guides G's, and G's guides R's; no copy)."""

    def __init__(self, fixed: np.ndarray | None = None, order: tuple[int, ...] = ()) -> None:
        self.fixed, self._lap = fixed, None
        self.order = np.arange(len(fixed)) if fixed is not None else np.asarray(order, np.int64)

    def of(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (p if self.fixed is None else self.fixed), self.order

    def lap(self, dp: np.ndarray, taps) -> np.ndarray:
        """The guide's Laplacian stack (same order), given the estimate's ``dp``: the fixed guide's,
        once; else ``dp`` itself (the convolution acts on each plane alone)."""
        if self.fixed is None:
            return dp
        if self._lap is None:
            self._lap = conv(self.fixed, taps)
        return self._lap


@njit(inline="always", error_model="numpy")
def _add_base(col, I, p, M, c, gc, y, sgn):
    """Add (``sgn`` = 1) or remove (−1) row ``y``'s guided-filter moments of channel ``c`` (its guide:
    plane ``gc`` of ``I``) to the column sums ``col[:6]``."""
    ir, pr, mr = I[gc, y], p[c, y], M[c, y]
    c0, c1, c2, c3, c4, c5 = col[0], col[1], col[2], col[3], col[4], col[5]
    for x in range(col.shape[1]):
        i, v, m = ir[x], pr[x], mr[x] * sgn
        c0[x] += m
        c1[x] += i * m
        c2[x] += v * m
        c3[x] += i * i * m
        c4[x] += v * v * m
        c5[x] += i * v * m


@njit(inline="always", error_model="numpy")
def _add_lap(col, k, di, dp, ml, c, gc, y, sgn):
    """The same for MLRI's Laplacian moments of channel ``c``, into ``col[k : k + 3]``."""
    ar, br, qr = di[gc, y], dp[c, y], ml[c, y]
    c6, c7, c8 = col[k], col[k + 1], col[k + 2]
    for x in range(col.shape[1]):
        a, b, q = ar[x], br[x], qr[x] * sgn
        c6[x] += a * b * q
        c7[x] += a * a * q
        c8[x] += q


@njit(inline="always", error_model="numpy")
def _add_row(col, I, p, M, di, dp, ml, gi, sampled, c, q, y, sgn, mlri):
    """Add (``sgn`` = 1) or remove (−1) row ``y``'s moments of channel ``c`` to the column sums ``col``
    ``(K, W)``, and those of its partner ``q`` (≥ 0): its six guided-filter moments are ``c``'s with
    guide and estimate swapped (the fit reads them in that order), its Laplacian ones its own
    (``col[9:12]``). Rows without samples add zeros and are skipped."""
    if sampled[c, y] or (q >= 0 and sampled[q, y]):
        _add_base(col, I, p, M, c, gi[c], y, sgn)
    if mlri:
        if sampled[c, y]:
            _add_lap(col, 6, di, dp, ml, c, gi[c], y, sgn)
        if q >= 0 and sampled[q, y]:
            _add_lap(col, 9, di, dp, ml, q, gi[q], y, sgn)


@njit(inline="always", error_model="numpy")
def _chains3(col, rx, ext, k):
    a, b, c = col[k], col[k + 1], col[k + 2]
    ea, eb, ec = ext[k], ext[k + 1], ext[k + 2]
    ra, rb, rc = 0.0, 0.0, 0.0
    w = col.shape[1]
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
def _chains6(col, rx, ext):
    a, b, c, d, e, f = col[0], col[1], col[2], col[3], col[4], col[5]
    ea, eb, ec, ed, ee, ef = ext[0], ext[1], ext[2], ext[3], ext[4], ext[5]
    ra, rb, rc, rd, re, rf = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    w = col.shape[1]
    for j in range(w):
        ra += a[j]
        rb += b[j]
        rc += c[j]
        rd += d[j]
        re += e[j]
        rf += f[j]
        ea[j + rx + 1] = ra
        eb[j + rx + 1] = rb
        ec[j + rx + 1] = rc
        ed[j + rx + 1] = rd
        ee[j + rx + 1] = re
        ef[j + rx + 1] = rf
    for j in range(w + rx + 1, w + 2 * rx + 1):
        ea[j] = ra
        eb[j] = rb
        ec[j] = rc
        ed[j] = rd
        ee[j] = re
        ef[j] = rf


@njit(inline="always", error_model="numpy")
def _prefix(col, rx, ext):
    """``ext[k, j]`` = Σ of ``col[k, :j − rx]`` (clamped at both ends), so the zero-padded window sum
    over ``[x − rx, x + rx]`` is ``ext[k, x + 2rx + 1] − ext[k, x]``."""
    k_ = col.shape[0]  # 3, 6, 9 or 12: independent running sums, six (then three) at a time
    for k in range(k_):
        for j in range(rx + 1):
            ext[k, j] = 0.0
    k0 = 0
    if k_ >= 6:
        _chains6(col, rx, ext)
        k0 = 6
    for k in range(k0, k_, 3):
        _chains3(col, rx, ext, k)


@njit(inline="always", error_model="numpy")
def _fit_row(ext, d, w, mlri, swap, lap, o0, o1, o2):
    """One row of window fits from the prefix sums ``ext`` (see :func:`_prefix`): rows 0–5 the
    count and the I, p, I², p², I·p sums (I's and p's exchanged if ``swap``), MLRI's three from row
    ``lap``. (Views offset by ``d`` keep every index a plain ``x``: the loops vectorise.)"""
    r1, r2, r3, r4 = (2, 1, 4, 3) if swap else (1, 2, 3, 4)
    n0, n1, n2, n3, n4, n5 = ext[0, :w], ext[r1, :w], ext[r2, :w], ext[r3, :w], ext[r4, :w], ext[5, :w]
    h0, h1, h2, h3, h4, h5 = ext[0, d:], ext[r1, d:], ext[r2, d:], ext[r3, d:], ext[r4, d:], ext[5, d:]
    for x in range(w):
        n = h0[x] - n0[x]
        n = n if n > 0.5 else 1.0
        inv = 1.0 / n
        m_i, m_p = (h1[x] - n1[x]) * inv, (h2[x] - n2[x]) * inv
        s_ii, s_ip = h3[x] - n3[x], h5[x] - n5[x]
        o1[x] = (s_ip * inv - m_i * m_p) / (s_ii * inv - m_i * m_i + _EPS)  # the RI slope; MLRI's below
        o0[x] = n
    if mlri:
        n6, n7, n8 = ext[lap, :w], ext[lap + 1, :w], ext[lap + 2, :w]
        h6, h7, h8 = ext[lap, d:], ext[lap + 1, d:], ext[lap + 2, d:]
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
def _coefficients_hv(I, p, M, di, dp, ml, gi, sampled, lead, partner, ry, rx, mlri, bands, out):
    """Moments, their ``(2ry+1) × (2rx+1)`` zero-padded window sums and each window's linear fit in
    one streamed sweep per (channel, band of rows): running column sums, prefix sums along the row.
    Channel ``c``'s guide is plane ``gi[c]`` of ``I`` (and of its Laplacian ``di``); rows where
    ``sampled`` ``(C, H)`` is false add nothing. The sweep runs for the ``lead`` channels; a lead's
    ``partner`` (≥ 0: guided by the lead's estimate, guiding it, with the same samples ``M``) shares
    its window sums. ``out`` ``(3, C, H, W)``: wt = 1 / RMS residual of the fit, a·wt, b·wt."""
    _, h, w = p.shape
    d = 2 * rx + 1
    for task in prange(lead.shape[0] * bands):
        c, band = lead[task // bands], task % bands
        q = partner[c]
        k_ = 6 + (3 if mlri else 0) * (2 if q >= 0 else 1)
        y0, y1 = band * h // bands, (band + 1) * h // bands
        col = np.zeros((k_, w))
        ext = np.empty((k_, w + d))
        for y in range(max(y0 - ry, 0), min(y0 + ry, h - 1) + 1):
            _add_row(col, I, p, M, di, dp, ml, gi, sampled, c, q, y, 1.0, mlri)
        for y in range(y0, y1):
            _prefix(col, rx, ext)
            _fit_row(ext, d, w, mlri, False, 6, out[0, c, y], out[1, c, y], out[2, c, y])
            if q >= 0:
                _fit_row(ext, d, w, mlri, True, 9, out[0, q, y], out[1, q, y], out[2, q, y])
            if y + 1 < y1:
                if y + ry + 1 < h:
                    _add_row(col, I, p, M, di, dp, ml, gi, sampled, c, q, y + ry + 1, 1.0, mlri)
                if y - ry >= 0:
                    _add_row(col, I, p, M, di, dp, ml, gi, sampled, c, q, y - ry, -1.0, mlri)


@njit(inline="always", error_model="numpy")
def _add_b(col, B, c, y, sgn):
    for k in range(3):
        src, dst = B[k, c, y], col[k]
        for x in range(dst.shape[0]):
            dst[x] += sgn * src[x]


@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def _tentative_hv(B, I, gi, used, ry, rx, bands, out):
    """Window sums of (wt, a·wt, b·wt), streamed as above → ``a̅·I + b̅`` (the weighted averages) on
    the rows where ``used`` ``(C, H)`` is true, 0 on the others; channel ``c``'s guide: ``I[gi[c]]``."""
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
            o, g = out[c, y], I[gi[c], y]
            if used[c, y]:
                _prefix(col, rx, ext)
                n0, n1, n2, h0, h1, h2 = ext[0, :w], ext[1, :w], ext[2, :w], ext[0, d:], ext[1, d:], ext[2, d:]
                for x in range(w):
                    inv = 1.0 / ((h0[x] - n0[x]) + 1e-4)
                    o[x] = (h1[x] - n1[x]) * inv * g[x] + (h2[x] - n2[x]) * inv
            else:
                o[:] = 0.0
            if y + 1 < y1:
                if y + ry + 1 < h:
                    _add_b(col, B, c, y + ry + 1, 1.0)
                if y - ry >= 0:
                    _add_b(col, B, c, y - ry, -1.0)


_BANDS = 8  # row bands per channel: the parallel tasks of the streamed sweeps


def _guided(I, gi, p, M, geo: _Geometry, along: int, across: int, mlri: bool, Ml, di, dp, rows, ws: _Buffers
            ) -> np.ndarray:
    """Masked guided filter of ``p`` (``(C, H, W)``) by ``I[gi]`` over samples ``M``, MLRI slope over
    ``Ml`` from the Laplacians ``di[gi]``, ``dp``; ``rows`` (from :func:`_pass`): per channel, the rows
    with samples and the rows whose output is used (the horizontal geometry skips the others), then the
    lead channels and each one's partner (-1: none) that share window sums."""
    B = ws("B", (3, *p.shape))
    out = ws("tent", p.shape)
    if not geo.diagonal:
        bands = max(1, min(_BANDS, p.shape[1] // 64))
        sampled, used, lead, partner = rows
        _coefficients_hv(I, p, M, di, dp, Ml, gi, sampled, lead, partner, across, along, mlri, bands, B)
        _tentative_hv(B, I, gi, used, across, along, bands, out)
        return out
    if not np.array_equal(gi, np.arange(len(gi))):
        raise ValueError("ari2017: the diagonal pass takes a fixed guide, one plane per channel")
    S = ws("S", (6, *I.shape))
    _moments(I, p, M, S)
    S = geo.box(S, along, across, ws, "S")
    if mlri:
        L = ws("L", (3, *I.shape))
        _lap_moments(di, dp, Ml, L)
        L = geo.box(L, along, across, ws, "L")
    else:
        L = S[:3]
    _coefficients(S, L, mlri, B)
    B = geo.box(B, along, across, ws, "B")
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
def _update(obs, tent, o, f, p, M, used, diagonal, p_new, sums):
    """One iteration's new estimate and criterion inputs, in one sweep (mirror borders):
    ``p_new = obs + (tent + interp((obs − tent)·o))·f``; with ``cri = (p − tent)·M``,
    ``sums[0] = Σ_c |cri|`` and ``sums[1] = Σ_c |grad(cri)|`` (the ±1 taps along the pass's direction:
    the same row for the horizontal pass, the main diagonal for the diagonal one). The horizontal
    pass's rows where ``used`` ``(C, H)`` is false (``o``, ``f`` and ``M`` zero) keep ``obs``."""
    c_, h, w = obs.shape
    for y in prange(h):
        ym = (1 if y == 0 else y - 1) if diagonal else y + 0
        yp = (h - 2 if y == h - 1 else y + 1) if diagonal else y + 0
        s0, s1 = sums[0, y], sums[1, y]
        s0[:] = 0.0
        s1[:] = 0.0
        for c in range(c_):
            if not (diagonal or used[c, y]):
                pn, ob = p_new[c, y], obs[c, y]
                for x in range(w):
                    pn[x] = ob[x]
                continue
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


def _smooth(x: np.ndarray, ws: _Buffers | None = None) -> np.ndarray:
    """The 5 × 5 Gaussian (σ = 2) of the criterion, as two 1D passes (into ``ws``'s buffers if given)."""
    t = conv(x, _GAUSS[0], None if ws is None else ws("smooth_h", x.shape))
    return conv(t, _GAUSS[1], None if ws is None else ws("smooth_v", x.shape))


def _pass(obs, o, f, M, p0, guide: _Guide, geo: _Geometry, iterations: int, region, ws: _Buffers):
    """One directional ARI pass for RI and for MLRI (Monno et al. 2017, Algorithm 1): per filter
    ``(best estimate (C, H, W), its criterion (H, W))``."""
    norm = np.maximum(_smooth(region), 1e-12)
    # rows where a channel has samples, and where its estimate is used (the update multiplies the
    # others' by zero: the horizontal geometry's neighbours are on the same row)
    sampled = (M != 0).any(-1) | (o != 0).any(-1)
    # channel pairs that guide each other with the same samples (the green pass: G and R on R rows, G
    # and B on B rows) share their window sums
    partner = np.full(len(p0), -1)
    for c, q in enumerate(guide.order):
        if guide.fixed is None and q != c and guide.order[q] == c and np.array_equal(M[c], M[q]):
            partner[c] = q
    lead = np.array([c for c in range(len(p0)) if partner[c] < 0 or c < partner[c]], np.int64)
    rows = (sampled, sampled | (f != 0).any(-1), lead, partner)
    out = []
    for use_lap, (along0, across0) in ((False, geo.ri), (True, geo.mlri)):
        p, best = p0, p0.copy()
        w_best = np.full(region.shape[-2:], np.inf)
        for k in range(iterations):
            along, across = along0 + k, across0 + k
            I, gi = guide.of(p)
            if use_lap:
                dp = conv(p, geo.lap, ws("dp", p.shape))
                di = guide.lap(dp, geo.lap)
            else:
                di, dp = I, p
            tent = _guided(I, gi, p, M, geo, along, across, use_lap, o, di, dp, rows, ws)
            p_new, sums = ws(f"p{k % 2}", obs.shape), ws("sums", (2, *obs.shape[-2:]))  # p: the other one
            _update(obs, tent, o, f, p, M, rows[1], geo.diagonal, p_new, sums)
            _keep_best(_smooth(sums, ws), norm, region, p_new, best, w_best)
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


def _green(x, rm, gm, bm, iterations, ws):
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
        for best, w in _pass(obs, o, f, M, p0, _Guide(order=(2, 3, 0, 1)), geo, iterations,
                             np.ones((1, *xx.shape)), ws):
            green = best[0] + best[1]
            cands.append(tuple(_t(green, w)) if vertical else (green, w))
    return _combine(cands)


def _rb_diagonal(x, rm, bm, green, iterations, ws):
    cands = []
    for flip in (False, True):
        xx, r, b, g = _flip(x, rm, bm, green) if flip else (x, rm, bm, green)
        rb = r + b
        o, f = np.stack([r, b]), np.stack([b, r])
        obs = xx * o
        geo = _Geometry(True, ri=(2, 2), mlri=(2, 0))
        p0 = obs + conv(obs, _taps([[0.5, 0, 0], [0, 0, 0], [0, 0, 0.5]])) * f
        guide = np.stack([g * rb, g * rb])
        for best, w in _pass(obs, o, f, np.stack([rb, rb]), p0, _Guide(guide), geo, iterations, rb[None], ws):
            cands.append(tuple(_flip(best, w)) if flip else (best, w))
    return _combine(cands)


def _rb_at_green(red, blue, rm, bm, green, iterations, ws):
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
        for best, w in _pass(obs, o, f, ones, p0, _Guide(guide), geo, iterations, ones[:1], ws):
            cands.append(tuple(_t(best, w)) if vertical else (best, w))
    return _combine(cands)


def _ari(x: np.ndarray, cidx: np.ndarray, y0: int, x0: int, iterations: int, ws: _Buffers) -> np.ndarray:
    """ARI of one scaled float64 mosaic ``(H, W)`` whose top-left pixel has CFA phase ``(y0, x0)`` → ``(3, H, W)``."""
    h, w = x.shape
    c = cidx[(np.arange(h)[:, None] + y0) % 2, (np.arange(w)[None, :] + x0) % 2]
    rm, gm, bm = ((c == k).astype(np.float64) for k in range(3))
    green = _green(x, rm, gm, bm, iterations, ws) * (1 - gm) + x * gm
    ws.clear()
    rb = _rb_diagonal(x, rm, bm, green, 2, ws)
    ws.clear()
    red = x * rm + rb[0] * bm
    blue = x * bm + rb[1] * rm
    rb = _rb_at_green(red, blue, rm, bm, green, 2, ws)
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
        out = _ari(x, cidx, 0, 0, iterations, _Buffers())
    else:
        out, ws = np.empty((3, h, w)), _Buffers()
        for y0 in range(0, h, t):
            for x0 in range(0, w, t):
                y1, x1 = min(y0 + t, h), min(x0 + t, w)
                a, b, c, d = max(y0 - mg, 0), min(y1 + mg, h), max(x0 - mg, 0), min(x1 + mg, w)
                res = _ari(np.ascontiguousarray(x[a:b, c:d]), cidx, a, c, iterations, ws)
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
