"""Menon 2007 (DDFAPD with refining) and the fused develop around it in plain numpy: the same
passes, decisions and mirror borders as the numba :mod:`.menon` (the oracle in the tests, to 1e-5),
without numba. A process that develops one file pays no JIT start-up this way (importing numba and
loading its cached kernels costs more than this whole demosaic of a 2 MP frame); batches and large
frames take the numba kernels (:func:`rawfield.isp.kernels.use_jit`).

Arrays are ``(H, W)`` float32 normalised mosaics, ``H, W >= 6``.
"""

from __future__ import annotations

import numpy as np

from rawfield.isp.kernels.tone import tone_lut


class _Taps:
    """Mirror-padded view of a plane: ``t(dy, dx)`` is the plane moved so that pixel ``(y, x)``
    reads ``a[refl(y + dy), refl(x + dx)]`` (``|dy|, |dx| <= 2``, the numba kernels' ``_refl``)."""

    def __init__(self, a: np.ndarray):
        self.h, self.w = a.shape
        self.p = np.pad(a, 2, mode="reflect")

    def __call__(self, dy: int, dx: int) -> np.ndarray:
        return self.p[2 + dy : 2 + dy + self.h, 2 + dx : 2 + dx + self.w]


def _site_maps(cidx: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Colour index per pixel ``(H, W)`` and, per pixel, whether its row's horizontal neighbours of a
    green site are red (``cidx[y & 1, (x + 1) & 1] == 0``)."""
    c = np.tile(cidx, ((h + 1) // 2, (w + 1) // 2))[:h, :w]
    red_row = np.tile(cidx[:, ::-1] == 0, ((h + 1) // 2, (w + 1) // 2))[:h, :w]
    return c, red_row


def _along(a: _Taps, o: _Taps, horiz: np.ndarray) -> np.ndarray:
    """Mean of ``a - o`` over 3 pixels along each pixel's chosen direction."""
    hz = ((a(0, -1) - o(0, -1)) + (a(0, 0) - o(0, 0))) + (a(0, 1) - o(0, 1))
    vt = ((a(-1, 0) - o(-1, 0)) + (a(0, 0) - o(0, 0))) + (a(1, 0) - o(1, 0))
    return np.where(horiz, hz, vt) / np.float32(3.0)


REACH = 12
"""Rows (and columns) of the mosaic one output pixel depends on, each side: the passes' ±2, +2, ±2,
then eight ±1 steps."""


def menon_planes_np(mosaic: np.ndarray, cfa: str, threads: int | None = None) -> tuple[np.ndarray, np.ndarray,
                                                                                      np.ndarray]:
    """Menon 2007 with refining on a normalised float32 mosaic ``(H, W)`` → R, G, B planes (as
    :func:`rawfield.isp.kernels.menon.menon_planes`). ``threads`` > 1 splits the rows into bands that
    overlap by more than :data:`REACH` (numpy releases the GIL in its loops); the bands' seams are exact.
    Default: one band per core (at most 8)."""
    import os

    threads = min(os.cpu_count() or 1, 8) if threads is None else threads
    m = np.ascontiguousarray(mosaic, dtype=np.float32)
    h = m.shape[0]
    band = -(-h // max(threads, 1) // 2) * 2  # even: every band starts on the CFA's phase
    if threads <= 1 or band < 8 * REACH:
        return _menon_planes_np(m, cfa)
    from concurrent.futures import ThreadPoolExecutor

    pad = REACH + REACH % 2 + 2  # even, > REACH
    spans = [(y0, min(y0 + band, h)) for y0 in range(0, h, band)]
    with ThreadPoolExecutor(len(spans)) as ex:
        parts = list(ex.map(lambda s: _menon_planes_np(m[max(s[0] - pad, 0) : min(s[1] + pad, h)], cfa), spans))
    out = tuple(np.empty_like(m) for _ in range(3))
    for (y0, y1), part in zip(spans, parts, strict=True):
        off = y0 - max(y0 - pad, 0)
        for o, p in zip(out, part, strict=True):
            o[y0:y1] = p[off : off + y1 - y0]
    return out


def _menon_planes_np(m: np.ndarray, cfa: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from rawfield.isp.cfa import channel_index_np

    h, w = m.shape
    c, red_row = _site_maps(channel_index_np(cfa), h, w)
    green, red, blue = c == 1, c == 0, c == 2
    t = _Taps(m)
    half, quarter = np.float32(0.5), np.float32(0.25)
    # directional green estimates and colour differences
    gh = np.where(green, m, (half * (t(0, -1) + t(0, 1)) + half * m) - quarter * (t(0, -2) + t(0, 2)))
    gv = np.where(green, m, (half * (t(-1, 0) + t(1, 0)) + half * m) - quarter * (t(-2, 0) + t(2, 0)))
    ch, cv = _Taps(m - gh), _Taps(m - gv)
    dh, dv = _Taps(np.abs(ch(0, 0) - ch(0, 2))), _Taps(np.abs(cv(0, 0) - cv(2, 0)))
    three = np.float32(3.0)
    s_h = (dh(2, 0) + dh(2, -2) + dh(1, -1) + three * dh(0, 0) + three * dh(0, -2) + dh(-1, -1) + dh(-2, 0)
           + dh(-2, -2))
    s_v = (dv(0, 2) + dv(-2, 2) + dv(-1, 1) + three * dv(0, 0) + three * dv(-2, 0) + dv(-1, -1) + dv(0, -2)
           + dv(-2, -2))
    horiz = s_v >= s_h
    g = np.where(horiz, gh, gv)
    del gh, gv, ch, cv, dh, dv, s_h, s_v
    # red and blue at the green sites, then at each other's sites along the decided direction
    gt = _Taps(g)
    dhz = half * (t(0, -1) + t(0, 1)) - half * (gt(0, -1) + gt(0, 1))
    dvt = half * (t(-1, 0) + t(1, 0)) - half * (gt(-1, 0) + gt(1, 0))
    r = np.where(red, m, np.where(green, g + np.where(red_row, dhz, dvt), 0.0)).astype(np.float32)
    b = np.where(blue, m, np.where(green, g + np.where(red_row, dvt, dhz), 0.0)).astype(np.float32)
    rt, bt = _Taps(r), _Taps(b)
    pick = lambda a: np.where(horiz, a(0, -1) + a(0, 1), a(-1, 0) + a(1, 0))  # noqa: E731
    r = np.where(blue, b + half * pick(rt) - half * pick(bt), r)
    rt = _Taps(r)
    b = np.where(red, r + half * pick(bt) - half * pick(rt), b)
    bt = _Taps(b)
    # refining (Menon 2007 §III-D)
    g2 = np.where(blue, b - _along(bt, gt, horiz), np.where(red, r - _along(rt, gt, horiz), g))
    g2t = _Taps(g2)
    rv = half * ((rt(-1, 0) - g2t(-1, 0)) + (rt(1, 0) - g2t(1, 0)))
    rh = half * ((rt(0, -1) - g2t(0, -1)) + (rt(0, 1) - g2t(0, 1)))
    bv = half * ((bt(-1, 0) - g2t(-1, 0)) + (bt(1, 0) - g2t(1, 0)))
    bh = half * ((bt(0, -1) - g2t(0, -1)) + (bt(0, 1) - g2t(0, 1)))
    r = np.where(green, g2 + np.where(red_row, rh, rv), r)
    b = np.where(green, g2 + np.where(red_row, bv, bh), b)
    rt, bt = _Taps(r), _Taps(b)
    r2 = np.where(blue, b + _along(rt, bt, horiz), r)
    b2 = np.where(red, r - _along(rt, bt, horiz), b)
    return r2.astype(np.float32), g2.astype(np.float32), b2.astype(np.float32)


def fused_menon_np(counts: np.ndarray, cfa: str, black2x2: np.ndarray, white2x2: np.ndarray, gains: np.ndarray,
                   matrix: np.ndarray, ev: float, clip_highlights: bool, *, tonemap_name: str = "none",
                   tonemap_white: float | None = None, encoding: str = "srgb", bits: int = 8) -> np.ndarray:
    """:func:`rawfield.isp.kernels.menon.fused_menon` in numpy: levels/WB/clip → Menon → matrix × 2^EV → LUT."""
    from rawfield.isp.cfa import channel_index_np

    raw = np.asarray(counts)
    h, w = raw.shape
    cidx = channel_index_np(cfa)
    gain_map = np.asarray(gains, np.float64)[cidx]
    scale = (gain_map / np.maximum(white2x2 - black2x2, 1e-6)).astype(np.float32)
    tile = lambda a: np.tile(np.asarray(a, np.float32), ((h + 1) // 2, (w + 1) // 2))[:h, :w]  # noqa: E731
    norm = (raw.astype(np.float32) - tile(black2x2)) * tile(scale)
    if clip_highlights:
        np.minimum(norm, np.float32(1.0), out=norm)
    planes = menon_planes_np(norm, cfa)
    del norm
    m = (np.asarray(matrix, np.float64) * 2.0**ev).astype(np.float32)
    if bits == 32:
        return np.stack([(m[c, 0] * planes[0] + m[c, 1] * planes[1]) + m[c, 2] * planes[2] for c in range(3)], -1)
    lut, lut_max = tone_lut(tonemap_name, encoding, bits, tonemap_white)
    n = lut.shape[0] - 1
    s = np.float32(n / lut_max)
    out = np.empty((h, w, 3), lut.dtype)
    for c in range(3):
        t = ((m[c, 0] * planes[0] + m[c, 1] * planes[1]) + m[c, 2] * planes[2]) * s + np.float32(0.5)
        np.clip(t, 0, n, out=t)
        out[..., c] = lut[t.astype(np.int64)]
    return out
