"""Residual-interpolation demosaicing: ``ari2017`` (adaptive residual interpolation) and ``mlri2016``
(minimised-Laplacian residual interpolation), pure torch.

- Kiku, Monno, Tanaka & Okutomi 2016, "Beyond color difference: residual interpolation for color
  image demosaicking" (IEEE TIP 25(3)): each missing colour is a guided-filter upsampling of the
  observed samples from a guide colour ("tentative estimate") plus the linearly interpolated residual
  (observed − tentative), instead of a colour difference. Their minimised-Laplacian variant (MLRI,
  ICIP 2014) fits the guided filter's slope on Laplacians of guide and input instead of their values.
- Monno, Kiku, Tanaka & Okutomi 2017, "Adaptive residual interpolation for color and multispectral
  image demosaicking" (Sensors 17(12), 2787), the method here: RI and MLRI are iterated, each
  iteration using the previous estimate as the guide and a window one pixel larger; per pixel the
  iteration with the smallest criterion (smoothed residual of the guide² × its directional gradient)
  is kept, and the two filters × two directions are combined with weights 1 / criterion. Green first
  (horizontal and vertical, 11 iterations), then R at B / B at R along the diagonals with green as
  the guide (2 iterations), then R and B at green sites horizontally and vertically (2 iterations).

``mlri2016`` is Kiku et al.'s MLRI (ICIP 2014; weighted as in TIP 2016, the one-pass method ARI iterates):
green from horizontal and vertical MLRI tentative estimates (7×7 windows, slope from 1D Laplacians,
eps = 0, the 1e-5·255² variance floor), residuals interpolated linearly, the two colour differences
merged with GBTF's directional weights (Pekkucuksen & Altunbasak 2010: inverse squared gradient sums,
one-sided 9-tap Gaussians, σ = 1); then R and B by MLRI guided by green (11×11, 2D Laplacian) plus
the bilinearly interpolated residual. The formulas, windows and constants are those of the IPOL
reference implementation (Jin, Guo, Facciolo & Morel 2021, "A mathematical analysis and
implementation of residual interpolation demosaicking algorithms", IPOL 11), except that nothing is
clipped to [0, 255] along the way and the small filters mirror the border (they replicate it).

Differences of ``ari2017`` from the authors' MATLAB code, chosen on purpose: window sums are zero-padded (counts
normalise them) and the small filters mirror the border (keeps the CFA phase); the diagonal windows
are centred rotated rectangles on the R/B lattice; the R/B criterion sums the R and B terms
symmetrically; the output is not clipped (the module convention). Internally the data are scaled by
``255 / peak`` (``peak`` = the nominal white of the input, 1 for [0, 1] data) so the authors'
constants (ε = 1e-10, the 1e-3 residual floor) keep their meaning, and computed in float64 (the
window sums are running sums). Differentiable: the per-pixel iteration choice is a hard selection,
so gradients flow through the chosen iteration.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from rawfield.isp._filters import sparse_conv as _conv
from rawfield.isp._util import check_image
from rawfield.isp.cfa import cfa_masks, check_cfa

_EPS = 1e-10  # guided-filter regularisation on the 0..255 scale (Monno et al.)
_DTYPE = torch.float64

Box = Callable[[torch.Tensor], torch.Tensor]


def _cum_box(x: torch.Tensor, r: int, dim: int) -> torch.Tensor:
    """Zero-padded sum over ``2r+1`` neighbours along ``dim`` (-1 or -2), by a running sum."""
    if r == 0:
        return x
    n = x.shape[dim]
    pad = (r + 1, r, 0, 0) if dim == -1 else (0, 0, r + 1, r)
    c = torch.cumsum(torch.nn.functional.pad(x, pad), dim)
    return c.narrow(dim, 2 * r + 1, n) - c.narrow(dim, 0, n)


def box_hv(ry: int, rx: int) -> Box:
    """Window sum over ``(2ry+1) × (2rx+1)`` pixels (zero outside the image)."""
    return lambda x: _cum_box(_cum_box(x, ry, -2), rx, -1)


def box_diag(a: int, b: int) -> Box:
    """Window sum over the rotated rectangle ``{(i+j, i-j): |i| ≤ a, |j| ≤ b}`` — ``2a+1`` samples
    along the main diagonal by ``2b+1`` along the anti-diagonal, all on the pixel's own checkerboard
    lattice (zero outside the image). Two separable diagonal line sums on a zero-padded canvas."""
    def f(x: torch.Tensor) -> torch.Tensor:
        p = a + b
        h, w = x.shape[-2:]
        y = torch.nn.functional.pad(x, (2 * p, 2 * p, 2 * p, 2 * p))
        hh, ww = h + 2 * p, w + 2 * p

        def line(t: torch.Tensor, r: int, sign: int) -> torch.Tensor:
            out = t[..., p : p + hh, p : p + ww]
            for i in range(1, r + 1):
                out = (out + t[..., p + i : p + i + hh, p + sign * i : p + sign * i + ww]
                       + t[..., p - i : p - i + hh, p - sign * i : p - sign * i + ww])
            return torch.nn.functional.pad(out, (p, p, p, p))

        y = line(line(y, a, 1), b, -1)
        return y[..., 2 * p : 2 * p + h, 2 * p : 2 * p + w]
    return f


def _guided(I: torch.Tensor, p: torch.Tensor, M: torch.Tensor, box: Box,
            lap: list[list[float]] | None = None, M_lap: torch.Tensor | None = None) -> torch.Tensor:
    """Masked guided filter (He et al. 2013) of input ``p`` by guide ``I`` over the samples ``M``,
    with the residual-weighted coefficient averaging of Kiku et al. With ``lap`` the slope minimises
    the Laplacian energy over the samples ``M_lap`` (MLRI). All ``(N, C, H, W)``; returns ``a·I + b``."""
    n = box(M)
    n = torch.where(n > 0.5, n, torch.ones_like(n))
    s_i, s_p, s_ii, s_pp, s_ip = box(I * M), box(p * M), box(I * I * M), box(p * p * M), box(I * p * M)
    m_i, m_p = s_i / n, s_p / n
    if lap is None:
        a = (s_ip / n - m_i * m_p) / (s_ii / n - m_i * m_i + _EPS)
    else:
        d_i, d_p = _conv(I, _k(lap)), _conv(p, _k(lap))
        a = box(d_i * d_p * M_lap) / (box(d_i * d_i * M_lap) + _EPS * box(M_lap).clamp_min(1.0))
    b = m_p - a * m_i
    # RMS residual of each window's own linear fit: the window's weight in the averaging
    dif = (s_ii * a * a + b * b * n + s_pp + 2 * a * b * s_i - 2 * b * s_p - 2 * a * s_ip) / n
    wt = 1.0 / torch.sqrt(dif.clamp_min(1e-6))
    w_sum = box(wt) + 1e-4
    return box(a * wt) / w_sum * I + box(b * wt) / w_sum


def _k(rows) -> torch.Tensor:
    return torch.tensor(rows, dtype=_DTYPE)


def _gauss5() -> list[list[float]]:
    g = [math.exp(-(i * i) / 8.0) for i in range(-2, 3)]  # sigma = 2
    s = sum(g)
    return [[gi * gj / (s * s) for gj in g] for gi in g]


class _Geometry:
    """The direction-specific pieces of one pass: window sums, Laplacian, residual interpolation
    and criterion gradient kernels."""

    def __init__(self, diagonal: bool, ri: tuple[int, int], mlri: tuple[int, int]) -> None:
        self.diagonal, self.ri, self.mlri = diagonal, ri, mlri
        if diagonal:
            self.lap = [[1, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, -2, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 1]]
            self.interp = [[0.5, 0, 0], [0, 1, 0], [0, 0, 0.5]]
            self.grad = [[1, 0, 0], [0, 0, 0], [0, 0, -1]]
        else:
            self.lap, self.interp, self.grad = [[1, 0, -2, 0, 1]], [[0.5, 1, 0.5]], [[-1, 0, 1]]

    def box(self, along: int, across: int) -> Box:
        return box_diag(along, across) if self.diagonal else box_hv(across, along)


def _pass(obs: torch.Tensor, o: torch.Tensor, f: torch.Tensor, M: torch.Tensor, p0: torch.Tensor,
          guide: Callable[[torch.Tensor], torch.Tensor], geo: _Geometry, iterations: int,
          region: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """One directional ARI pass for RI and for MLRI (Monno et al. 2017, Algorithm 1).

    ``obs``: observed samples per channel ``(N, C, H, W)`` (zero elsewhere); ``o`` their masks; ``f``
    the sites each channel is interpolated to; ``M`` each channel's sample region for the filter;
    ``p0`` the initial estimate (observed + linear interpolation); ``guide(p)`` the guide for the
    current estimate. Returns per filter ``(best estimate, its criterion (N, 1, H, W))``."""
    out = []
    norm = _conv(region, _k(_gauss5())).clamp_min(1e-12)
    for use_lap, (along0, across0) in ((False, geo.ri), (True, geo.mlri)):
        p, best = p0, p0
        w_best = torch.full_like(region.expand_as(obs[:, :1]), float("inf"))
        for k in range(iterations):
            box = geo.box(along0 + k, across0 + k)
            guide_img = guide(p)
            tent = _guided(guide_img, p, M, box, geo.lap if use_lap else None, o if use_lap else None)
            est = (tent + _conv((obs - tent) * o, _k(geo.interp))) * f
            cri = (p - tent) * M
            grad = _conv(cri, _k(geo.grad)).abs().sum(1, keepdim=True)
            c = cri.abs().sum(1, keepdim=True)
            c = _conv(c, _k(_gauss5())) / norm * region
            grad = _conv(grad, _k(_gauss5())) / norm * region
            w = c * c * grad
            p = obs + est
            better = w < w_best
            best = torch.where(better, p, best)
            w_best = torch.where(better, w, w_best)
        out.append((best, w_best))
    return out


def _combine(cands: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    """Weighted mean of the candidates with weights ``1 / (criterion + 1e-10)``."""
    ws = [1.0 / (w + 1e-10) for _, w in cands]
    return sum(w * v for w, (v, _) in zip(ws, cands, strict=True)) / sum(ws)


def _transpose(*ts: torch.Tensor) -> list[torch.Tensor]:
    return [t.transpose(-1, -2) for t in ts]


def _green(x: torch.Tensor, rm: torch.Tensor, gm: torch.Tensor, bm: torch.Tensor, iterations: int) -> torch.Tensor:
    cands = []
    for vertical in (False, True):
        xx, r, g, b = _transpose(x, rm, gm, bm) if vertical else (x, rm, gm, bm)
        r_row, b_row = r.amax(-1, keepdim=True).expand_as(r), b.amax(-1, keepdim=True).expand_as(b)
        g_r, g_b = g * r_row, g * b_row
        o = torch.cat([g_r, g_b, r, b], 1)  # channels: G in R rows, G in B rows, R, B
        f = torch.cat([r, b, g_r, g_b], 1)
        M = torch.cat([r_row, b_row, r_row, b_row], 1)
        obs = xx * o
        p0 = obs + _conv(xx, _k([[0.5, 0, 0.5]])) * f
        geo = _Geometry(False, ri=(2, 1), mlri=(4, 0))
        for best, w in _pass(obs, o, f, M, p0, lambda p: p[:, [2, 3, 0, 1]], geo, iterations,
                             torch.ones_like(r)):
            green = best[:, :1] + best[:, 1:2]  # the two row types are disjoint
            cands.append(tuple(_transpose(green, w)) if vertical else (green, w))
    return _combine(cands)


def _rb_diagonal(x, rm, bm, green, iterations):
    """R at B sites and B at R sites, along both diagonals, guided by green."""
    cands = []
    for flip in (False, True):
        xx, r, b, g = (t.flip(-1) for t in (x, rm, bm, green)) if flip else (x, rm, bm, green)
        rb = r + b
        o, f = torch.cat([r, b], 1), torch.cat([b, r], 1)
        obs = xx * o
        geo = _Geometry(True, ri=(2, 2), mlri=(2, 0))
        p0 = obs + _conv(obs, _k([[0.5, 0, 0], [0, 0, 0], [0, 0, 0.5]])) * f
        guide = torch.cat([g * rb, g * rb], 1)
        for best, w in _pass(obs, o, f, torch.cat([rb, rb], 1), p0, lambda p, gd=guide: gd, geo, iterations, rb):
            cands.append((best.flip(-1), w.flip(-1)) if flip else (best, w))
    return _combine(cands)


def _rb_at_green(red, blue, rm, bm, green, iterations):
    """R and B at green sites, horizontally and vertically, guided by green."""
    cands = []
    for vertical in (False, True):
        rr, bb, r, b, g = _transpose(red, blue, rm, bm, green) if vertical else (red, blue, rm, bm, green)
        rb = r + b
        o, f = torch.cat([rb, rb], 1), torch.cat([1 - rb, 1 - rb], 1)
        obs = torch.cat([rr, bb], 1) * o
        p0 = obs + _conv(obs, _k([[0.5, 0, 0.5]])) * f
        geo = _Geometry(False, ri=(2, 2), mlri=(2, 0))
        ones = torch.ones_like(o)
        guide = torch.cat([g, g], 1)
        for best, w in _pass(obs, o, f, ones, p0, lambda p, gd=guide: gd, geo, iterations, ones[:, :1]):
            cands.append(tuple(_transpose(best, w)) if vertical else (best, w))
    return _combine(cands)


def _ari(x: torch.Tensor, cfa: str, iterations: int) -> torch.Tensor:
    """ARI of ``(N, 1, H, W)`` scaled float64 mosaics → ``(N, 3, H, W)`` (same scale)."""
    h, w = x.shape[-2:]
    m = cfa_masks(cfa, h, w, x.device, x.dtype)[:, None]
    rm, gm, bm = m[0:1], m[1:2], m[2:3]
    green = _green(x, rm, gm, bm, iterations) * (1 - gm) + x * gm
    rb = _rb_diagonal(x, rm, bm, green, 2)
    red = (x * rm + rb[:, :1] * bm)
    blue = (x * bm + rb[:, 1:] * rm)
    rb = _rb_at_green(red, blue, rm, bm, green, 2)
    return torch.cat([red + rb[:, :1] * gm, green, blue + rb[:, 1:] * gm], 1)


def _tiled(fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, tile: int, margin: int) -> torch.Tensor:
    """``fn`` over ``(N, 1, H, W)`` → ``(N, 3, H, W)`` in ``tile``-px tiles each computed with ``margin``
    px of context (both rounded to even: the CFA phase stays), or whole when small or ``tile <= 0``."""
    h, w = x.shape[-2:]
    t, mg = tile + tile % 2, margin + margin % 2
    if t <= 0 or (h <= t + 2 * mg and w <= t + 2 * mg):
        return fn(x)
    out = x.new_empty(x.shape[0], 3, h, w)
    for y0 in range(0, h, t):
        for x0 in range(0, w, t):
            y1, x1 = min(y0 + t, h), min(x0 + t, w)
            a, b, c, d = max(y0 - mg, 0), min(y1 + mg, h), max(x0 - mg, 0), min(x1 + mg, w)
            out[..., y0:y1, x0:x1] = fn(x[..., a:b, c:d])[..., y0 - a : y1 - a, x0 - c : x1 - c]
    return out


# -- mlri2016 -------------------------------------------------------------------------------------
_TH = 1e-5 * 255.0 * 255.0  # the floor on the Laplacian energy (0..255 scale), as the IPOL code


def _corr(x: torch.Tensor, rows) -> torch.Tensor:
    """Correlation (the kernel not flipped: ``[1, 0, 0]`` reads the left neighbour), mirror borders."""
    return _conv(x, torch.flip(_k(rows), (0, 1)))


def _mlri_filter(I: torch.Tensor, p: torch.Tensor, M: torch.Tensor, box: Box, lap, weighted: bool) -> torch.Tensor:
    """Minimised-Laplacian guided filter of ``p`` by ``I`` over the samples ``M`` (Kiku et al. 2014):
    slope from the Laplacians of the masked guide and of the input, intercept from the masked means;
    the window coefficients averaged plainly or (``weighted``, TIP 2016) with weights 1 / the window's
    mean squared fit residual. All ``(N, C, H, W)``; returns ``a·I + b``."""
    n = box(M)
    n = torch.where(n > 0.5, n, torch.ones_like(n))
    s_i, s_p = box(I * M), box(p * M)
    d_i, d_p = _corr(I * M, lap), _corr(p, lap)
    a = (box(d_i * d_p * M) / n) / (box(d_i * d_i * M) / n).clamp_min(_TH)
    b = (s_p - a * s_i) / n
    if weighted:
        dif = (box(I * I * M) * a * a + b * b * n + box(p * p * M) + 2 * a * b * s_i - 2 * b * s_p
               - 2 * a * box(I * p * M)) / n
        wt = 1.0 / dif.clamp_min(1e-3)
        w_sum = box(wt).clamp_min(1e-3)
        return box(a * wt) / w_sum * I + box(b * wt) / w_sum
    n_all = box(torch.ones_like(a))
    return box(a) / n_all * I + box(b) / n_all


def _one_sided(sigma: float) -> list[float]:
    """Taps 0..4 of a 9-tap Gaussian (σ in px), renormalised: GBTF's directional smoothing."""
    g = [math.exp(-(i * i) / (2 * sigma * sigma)) for i in range(5)]
    return [v / sum(g) for v in g]


def _mlri_green(x: torch.Tensor, rm: torch.Tensor, gm: torch.Tensor, bm: torch.Tensor, weighted: bool,
                sigma: float) -> torch.Tensor:
    """Green at R and B sites: horizontal and vertical MLRI colour differences merged by GBTF's weights."""
    lap, half = [[-1, 0, 2, 0, -1]], [[0.5, 0, 0.5]]
    box = box_hv(3, 3)
    ks = _one_sided(sigma)
    g5 = _gauss5()
    parts = []  # per direction: (the weights of its two sides, the difference smoothed from each side)
    for vertical in (False, True):
        xx, r, g, b = _transpose(x, rm, gm, bm) if vertical else (x, rm, gm, bm)
        r_row, b_row = r.amax(-1, keepdim=True).expand_as(r), b.amax(-1, keepdim=True).expand_as(b)
        g_r, g_b = g * r_row, g * b_row
        R, G, B = xx * r, xx * g, xx * b
        raw = _corr(xx, half)
        guide_g, guide_r, guide_b = G + raw * (r + b), R + raw * g_r, B + raw * g_b

        def est(guide, obs, sites, target):
            t = _mlri_filter(guide, obs, sites, box, lap, weighted)
            return (t + _corr((obs - t) * sites, half)) * target

        dif = (G + est(guide_r, G * g_r, g_r, r) + est(guide_b, G * g_b, g_b, b) - R - B
               - est(guide_g, R, r, g_r) - est(guide_g, B, b, g_b))
        grad = _corr(_corr(dif, [[1, 0, -1]]).abs(), [[1] * 3] * 3 if not weighted else g5)
        side = [1.0 / (_corr(grad, k) ** 2 + 1e-32) for k in ([[1, 0, 0]], [[0, 0, 1]])]
        smooth = [_corr(dif, k) for k in ([ks[::-1] + [0.0] * 4], [[0.0] * 4 + ks])]
        if vertical:
            side, smooth = _transpose(*side), _transpose(*smooth)
        parts.append((side, smooth))
    num = sum(w * d for side, smooth in parts for w, d in zip(side, smooth, strict=True))
    den = sum(w for side, _ in parts for w in side)
    return x * gm + (x + num / den) * (1 - gm)


def _mlri(x: torch.Tensor, cfa: str, weighted: bool, sigma: float) -> torch.Tensor:
    """MLRI of ``(N, 1, H, W)`` scaled float64 mosaics → ``(N, 3, H, W)`` (same scale)."""
    h, w = x.shape[-2:]
    m = cfa_masks(cfa, h, w, x.device, x.dtype)[:, None]
    rm, gm, bm = m[0:1], m[1:2], m[2:3]
    green = _mlri_green(x, rm, gm, bm, weighted, sigma)
    lap = [[0, 0, -1, 0, 0], [0, 0, 0, 0, 0], [-1, 0, 4, 0, -1], [0, 0, 0, 0, 0], [0, 0, -1, 0, 0]]
    bil = [[0.25, 0.5, 0.25], [0.5, 1.0, 0.5], [0.25, 0.5, 0.25]]
    out = []
    for cm in (rm, bm):
        t = _mlri_filter(green, x * cm, cm, box_hv(5, 5), lap, weighted)
        out.append(x * cm + (t + _corr((x - t) * cm, bil)) * (1 - cm))
    return torch.cat([out[0], green, out[1]], 1)


def mlri2016(mosaic: torch.Tensor, cfa: str, weighted: bool = True, sigma: float = 1.0, peak: float = 1.0,
             tile: int = 512, margin: int = 64) -> torch.Tensor:
    """Minimised-Laplacian residual interpolation (Kiku et al. 2014/2016; see the module doc).

    Args:
        mosaic: Bayer mosaic ``(..., 1, H, W)``, float, nominal range [0, ``peak``].
        cfa: any Bayer order.
        weighted: TIP 2016's weighted coefficient averaging and 5×5 Gaussian gradient sums (the
            IPOL code's ``WMLRI``); ``False``: the ICIP 2014 MLRI (plain averages, 3×3 sums).
        sigma: the directional smoothing's Gaussian σ in px (the IPOL demo's 1).
        peak: the input's nominal white (sets the scale of the authors' constants).
        tile, margin: as :func:`ari2017` (no per-pixel choice here, so tiles equal an untiled run to
            rounding).
    Returns:
        ``(..., 3, H, W)`` in the mosaic's dtype, not clipped; measured samples are kept exactly.
    """
    check_image(mosaic, "demosaic", channels=1)
    check_cfa(cfa)
    if not sigma > 0:
        raise ValueError(f"mlri2016: sigma must be > 0 px, got {sigma}")
    lead, (h, w) = mosaic.shape[:-3], mosaic.shape[-2:]
    scale = 255.0 / peak
    x = mosaic.to(_DTYPE).reshape(-1, 1, h, w) * scale
    out = _tiled(lambda t: _mlri(t, cfa, weighted, sigma), x, tile, margin)
    return (out / scale).reshape(*lead, 3, h, w).to(mosaic.dtype)


def ari2017(mosaic: torch.Tensor, cfa: str, iterations: int = 11, peak: float = 1.0, tile: int = 512,
            margin: int = 64) -> torch.Tensor:
    """Adaptive residual interpolation (Monno et al. 2017; see the module doc).

    Args:
        mosaic: Bayer mosaic ``(..., 1, H, W)``, float, nominal range [0, ``peak``].
        cfa: any Bayer order.
        iterations: green-pass iterations (the paper's 11); fewer trade accuracy for time (the
            demosaic section of ``rawfield bench`` prices it). The R/B passes use 2, as the paper.
        peak: the input's nominal white (sets the scale of the authors' thresholds).
        tile, margin: images larger than ``tile + 2·margin`` are processed in ``tile``-px tiles each
            computed with ``margin`` px of context (both rounded to even, keeping the CFA phase), so
            memory stays bounded on 24 MP frames (float64 intermediates of a whole 24 MP frame would
            need tens of GB). With the default margin a tiled run differs from an untiled one by 5e-7
            of white on average; a few pixels differ by up to 2e-2 where the per-pixel iteration choice
            is a near tie that rounding (another summation order) flips — neither is more right
            (tested: mean < 1e-5, 99.9th percentile < 1e-3). ``tile=0``: never tile.
    Returns:
        ``(..., 3, H, W)`` in the mosaic's dtype; measured samples are kept exactly.
    """
    check_image(mosaic, "demosaic", channels=1)
    check_cfa(cfa)
    if iterations < 1:
        raise ValueError(f"ari2017: iterations must be ≥ 1, got {iterations}")
    lead, (h, w) = mosaic.shape[:-3], mosaic.shape[-2:]
    scale = 255.0 / peak
    x = mosaic.to(_DTYPE).reshape(-1, 1, h, w) * scale
    out = _tiled(lambda t: _ari(t, cfa, iterations), x, tile, margin)
    return (out / scale).reshape(*lead, 3, h, w).to(mosaic.dtype)
