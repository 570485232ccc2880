"""Bayer demosaicing: ``demosaic(mosaic, cfa, method=...)``, ``(..., 1, H, W)`` → ``(..., 3, H, W)``.

Methods (registry :data:`DEMOSAIC_METHODS`):

- ``bilinear``: normalised bilinear interpolation of each colour plane.
- ``malvar2004``: Malvar, He & Cutler 2004, "High-quality linear interpolation for demosaicing of
  Bayer-patterned color images" (ICASSP), gradient-corrected 5x5 filters.
- ``menon2007``: Menon, Andriani & Calvagno 2007, "Demosaicing with directional filtering and a
  posteriori decision" (IEEE TIP 16(1)), DDFAPD with the refining step (``refining=True``).
- ``mlri2016``: Kiku et al. 2014/2016 minimised-Laplacian residual interpolation
  (:mod:`rawfield.isp.demosaic_residual`).
- ``ari2017``: Monno et al. 2017 adaptive residual interpolation (:mod:`rawfield.isp.demosaic_residual`).
- ``gharbi2016``: Gharbi et al. 2016's trained network through ``demosaicnet``, the ``learned`` extra
  (:mod:`rawfield.isp.demosaic_learned`).

All are pure torch (differentiable; ``menon2007``'s and ``ari2017``'s per-pixel horizontal/vertical decision is a hard
choice, so gradients flow through the chosen direction / iteration only). Borders use mirror padding
(``x[-1] = x[1]``), which keeps the CFA phase: no wrap-around. Any Bayer layout is handled by the
R/G/B masks; values are not clamped.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from rawfield.errors import unknown_method
from rawfield.isp._filters import mirror_pad as _pad
from rawfield.isp._filters import sparse_conv as _conv
from rawfield.isp._util import check_image, compute_dtype
from rawfield.isp.cfa import cfa_masks, check_cfa


def _k(rows) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float64)


def _conv_h(x: torch.Tensor, k1: list[float]) -> torch.Tensor:
    return _conv(x, _k([k1]))


def _conv_v(x: torch.Tensor, k1: list[float]) -> torch.Tensor:
    return _conv(x, _k([k1]).T)


def _prepare(mosaic: torch.Tensor, cfa: str):
    check_image(mosaic, "demosaic", channels=1)
    check_cfa(cfa)
    lead = mosaic.shape[:-3]
    h, w = mosaic.shape[-2:]
    x = mosaic.to(compute_dtype(mosaic)).reshape(-1, 1, h, w)
    m = cfa_masks(cfa, h, w, x.device, x.dtype)[:, None]  # (3, 1, H, W)
    return x, m[0], m[1], m[2], lead


def _finish(r, g, b, lead, dtype) -> torch.Tensor:
    out = torch.cat([r, g, b], dim=1)
    return out.reshape(*lead, 3, *out.shape[-2:]).to(dtype)


def bilinear(mosaic: torch.Tensor, cfa: str) -> torch.Tensor:
    """Bilinear demosaic (see module doc). ``mosaic (..., 1, H, W)`` → ``(..., 3, H, W)``."""
    x, rm, gm, bm, lead = _prepare(mosaic, cfa)
    k_g = _k([[0, 1, 0], [1, 4, 1], [0, 1, 0]]) / 4
    k_rb = _k([[1, 2, 1], [2, 4, 2], [1, 2, 1]]) / 4
    return _finish(_conv(x * rm, k_rb), _conv(x * gm, k_g), _conv(x * bm, k_rb), lead, mosaic.dtype)


def malvar2004(mosaic: torch.Tensor, cfa: str) -> torch.Tensor:
    """Malvar-He-Cutler 2004 gradient-corrected linear demosaic (their Fig. 2 filters)."""
    x, rm, gm, bm, lead = _prepare(mosaic, cfa)
    g_at_rb = _k([[0, 0, -1, 0, 0], [0, 0, 2, 0, 0], [-1, 2, 4, 2, -1], [0, 0, 2, 0, 0], [0, 0, -1, 0, 0]]) / 8
    rb_at_g_row = _k([[0, 0, 0.5, 0, 0], [0, -1, 0, -1, 0], [-1, 4, 5, 4, -1],
                      [0, -1, 0, -1, 0], [0, 0, 0.5, 0, 0]]) / 8
    rb_at_g_col = rb_at_g_row.T.contiguous()
    rb_at_br = _k([[0, 0, -1.5, 0, 0], [0, 2, 0, 2, 0], [-1.5, 0, 6, 0, -1.5],
                   [0, 2, 0, 2, 0], [0, 0, -1.5, 0, 0]]) / 8
    r_row = rm.amax(-1, keepdim=True).expand_as(rm)  # rows holding red
    r_col = rm.amax(-2, keepdim=True).expand_as(rm)
    b_row = bm.amax(-1, keepdim=True).expand_as(bm)
    b_col = bm.amax(-2, keepdim=True).expand_as(bm)
    g = torch.where((rm + bm) > 0, _conv(x, g_at_rb), x * gm)
    f_row, f_col, f_diag = _conv(x, rb_at_g_row), _conv(x, rb_at_g_col), _conv(x, rb_at_br)
    r = x * rm
    b = x * bm
    r = torch.where((r_row * b_col) > 0, f_row, r)  # G in a red row: red left/right
    r = torch.where((b_row * r_col) > 0, f_col, r)  # G in a blue row: red above/below
    b = torch.where((b_row * r_col) > 0, f_row, b)
    b = torch.where((r_row * b_col) > 0, f_col, b)
    r = torch.where((b_row * b_col) > 0, f_diag, r)
    b = torch.where((r_row * r_col) > 0, f_diag, b)
    return _finish(r, g, b, lead, mosaic.dtype)


def menon2007(mosaic: torch.Tensor, cfa: str, refining: bool = True) -> torch.Tensor:
    """Menon et al. 2007 DDFAPD: directional green interpolation, a posteriori H/V decision by
    chrominance-gradient classifiers, chrominance-based R/B interpolation, optional refining (§III-D)."""
    x, rm, gm, bm, lead = _prepare(mosaic, cfa)
    h0, h1 = [0.0, 0.5, 0.0, 0.5, 0.0], [-0.25, 0.0, 0.5, 0.0, -0.25]
    r, g, b = x * rm, x * gm, x * bm
    is_g = gm > 0
    g_h = torch.where(is_g, g, _conv_h(x, h0) + _conv_h(x, h1))
    g_v = torch.where(is_g, g, _conv_v(x, h0) + _conv_v(x, h1))
    c_h = torch.where(rm > 0, r - g_h, torch.where(bm > 0, b - g_h, torch.zeros_like(x)))
    c_v = torch.where(rm > 0, r - g_v, torch.where(bm > 0, b - g_v, torch.zeros_like(x)))
    # chrominance gradients two pixels apart (mirror border on the far side only)
    d_h = (c_h - _pad(c_h, 0, 2)[..., :, 4:]).abs() if c_h.shape[-1] > 2 else torch.zeros_like(c_h)
    d_v = (c_v - _pad(c_v, 2, 0)[..., 4:, :]).abs() if c_v.shape[-2] > 2 else torch.zeros_like(c_v)
    k = _k([[0, 0, 1, 0, 1], [0, 0, 0, 1, 0], [0, 0, 3, 0, 3], [0, 0, 0, 1, 0], [0, 0, 1, 0, 1]])
    horizontal = _conv(d_v, k.T.contiguous()) >= _conv(d_h, k)
    g = torch.where(horizontal, g_h, g_v)

    kb = [0.5, 0.0, 0.5]
    r_row = rm.amax(-1, keepdim=True).expand_as(rm) > 0
    b_row = bm.amax(-1, keepdim=True).expand_as(bm) > 0
    r_col = rm.amax(-2, keepdim=True).expand_as(rm) > 0
    b_col = bm.amax(-2, keepdim=True).expand_as(bm) > 0
    is_r, is_b = rm > 0, bm > 0
    r = torch.where(is_g & r_row, g + _conv_h(r, kb) - _conv_h(g, kb), r)
    r = torch.where(is_g & b_row, g + _conv_v(r, kb) - _conv_v(g, kb), r)
    b = torch.where(is_g & b_row, g + _conv_h(b, kb) - _conv_h(g, kb), b)
    b = torch.where(is_g & r_row, g + _conv_v(b, kb) - _conv_v(g, kb), b)
    r = torch.where(is_b, torch.where(horizontal, b + _conv_h(r, kb) - _conv_h(b, kb),
                                      b + _conv_v(r, kb) - _conv_v(b, kb)), r)
    b = torch.where(is_r, torch.where(horizontal, r + _conv_h(b, kb) - _conv_h(r, kb),
                                      r + _conv_v(b, kb) - _conv_v(r, kb)), b)
    if refining:
        r, g, b = _menon_refining(r, g, b, is_r, is_g, is_b, r_row, b_row, r_col, b_col, horizontal)
    return _finish(r, g, b, lead, mosaic.dtype)


def _menon_refining(r, g, b, is_r, is_g, is_b, r_row, b_row, r_col, b_col, horizontal):
    """Menon 2007 §III-D: re-estimate G from the colour differences along the chosen direction,
    then R and B at green sites and R/B at B/R sites from the refined differences."""
    fir = [1 / 3, 1 / 3, 1 / 3]
    kb = [0.5, 0.0, 0.5]

    def along(v):
        return torch.where(horizontal, _conv_h(v, fir), _conv_v(v, fir))

    g = torch.where(is_b, b - along(b - g), g)
    g = torch.where(is_r, r - along(r - g), g)
    r_g, b_g = r - g, b - g
    r = torch.where(is_g & b_row, g + _conv_v(r_g, kb), r)
    r = torch.where(is_g & b_col, g + _conv_h(r_g, kb), r)
    b = torch.where(is_g & r_row, g + _conv_v(b_g, kb), b)
    b = torch.where(is_g & r_col, g + _conv_h(b_g, kb), b)
    r_b = r - b
    r = torch.where(is_b, b + along(r_b), r)
    b = torch.where(is_r, r - along(r_b), b)
    return r, g, b


def ari2017(mosaic: torch.Tensor, cfa: str, iterations: int = 11, peak: float = 1.0, tile: int = 512,
            margin: int = 64) -> torch.Tensor:
    """Adaptive residual interpolation, Monno et al. 2017: :func:`rawfield.isp.demosaic_residual.ari2017`."""
    from rawfield.isp.demosaic_residual import ari2017 as fn

    return fn(mosaic, cfa, iterations=iterations, peak=peak, tile=tile, margin=margin)


def mlri2016(mosaic: torch.Tensor, cfa: str, weighted: bool = True, sigma: float = 1.0, peak: float = 1.0,
             tile: int = 512, margin: int = 64) -> torch.Tensor:
    """Minimised-Laplacian residual interpolation, Kiku et al. 2014/2016:
    :func:`rawfield.isp.demosaic_residual.mlri2016`."""
    from rawfield.isp.demosaic_residual import mlri2016 as fn

    return fn(mosaic, cfa, weighted=weighted, sigma=sigma, peak=peak, tile=tile, margin=margin)


def gharbi2016(mosaic: torch.Tensor, cfa: str, tile: int = 512, device: str | torch.device | None = None
               ) -> torch.Tensor:
    """Gharbi et al. 2016's network (the ``learned`` extra): :func:`rawfield.isp.demosaic_learned.gharbi2016`."""
    from rawfield.isp.demosaic_learned import gharbi2016 as fn

    return fn(mosaic, cfa, tile=tile, device=device)


DEMOSAIC_METHODS: dict[str, Callable[..., torch.Tensor]] = {
    "bilinear": bilinear,
    "malvar2004": malvar2004,
    "menon2007": menon2007,
    "mlri2016": mlri2016,
    "ari2017": ari2017,
    "gharbi2016": gharbi2016,
}


def demosaic(mosaic: torch.Tensor, cfa: str, method: str = "menon2007", **kwargs) -> torch.Tensor:
    """Dispatch to a method of :data:`DEMOSAIC_METHODS` (unknown names raise, listing the valid ones).

    Args:
        mosaic: Bayer mosaic ``(..., 1, H, W)``, float, any range (linear or encoded).
        cfa: ``"RGGB"``, ``"BGGR"``, ``"GRBG"`` or ``"GBRG"``.
        method: registry name; extra keyword arguments go to the method (``refining=`` for menon2007,
            ``iterations=`` for ari2017, ``tile=``/``device=`` for gharbi2016).
    Returns:
        ``(..., 3, H, W)`` in the mosaic's dtype. Measured samples are kept, except that
        menon2007's refining re-estimates green at R/B sites (never the measured G samples) and
        gharbi2016 re-estimates every sample.
    """
    try:
        fn = DEMOSAIC_METHODS[method]
    except KeyError:
        raise unknown_method("demosaic method", method, list(DEMOSAIC_METHODS)) from None
    return fn(mosaic, cfa, **kwargs)


class Demosaic(nn.Module):
    """Module twin of :func:`demosaic`."""

    def __init__(self, cfa: str, method: str = "menon2007", **kwargs) -> None:
        super().__init__()
        self.cfa, self.method, self.kwargs = check_cfa(cfa), method, kwargs

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return demosaic(x, self.cfa, self.method, **self.kwargs)
