"""Learned demosaicing: ``gharbi2016`` through the ``demosaicnet`` package (the ``learned`` extra).

Gharbi, Chaurasia, Paris & Durand 2016, "Deep joint demosaicking and denoising" (ACM TOG 35(6)):
a 15-layer convolutional network on the 2×2-packed mosaic plus a full-resolution refinement, trained
on hard patches of sRGB photographs. ``demosaicnet`` ships the authors' trained Bayer weights (the
released variant, not the noise-aware one: the package has no weights for it, so joint
denoising here is :func:`rawfield.isp.denoise.denoise_bm3d` before the network).

The network wants GRBG; any Bayer order is brought to it by a mirrored row/column at the top/left
(the mirror keeps the CFA phase). The network is unpadded (its 31 px border is computed from a
32 px mirror margin), so the image is processed in overlapping tiles whose centres are exactly what
an untiled run computes: memory stays bounded on 24 MP frames and there are no seams.
It was trained on display-referred (sRGB-encoded) data in [0, 1]: demosaic encoded mosaics for the
published quality; linear data work, less well.
"""

from __future__ import annotations

import warnings

import torch

from rawfield.errors import missing_extra
from rawfield.isp._filters import mirror
from rawfield.isp._util import check_image
from rawfield.isp.cfa import cfa_masks, check_cfa

_MARGIN = 32  # ≥ the network's 31 px border loss, even so tiles keep the GRBG phase
_MODELS: dict[str, torch.nn.Module] = {}


def _model(device: torch.device) -> torch.nn.Module:
    key = str(device)
    if key not in _MODELS:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # demosaicnet imports the deprecated pkg_resources
                import demosaicnet
        except ImportError:
            raise missing_extra("demosaic method 'gharbi2016'", "learned", "demosaicnet") from None
        net = demosaicnet.BayerDemosaick(pad=False)  # loads the shipped weights on the CPU
        _MODELS[key] = net.eval().requires_grad_(False).to(device)
    return _MODELS[key]


def _grbg_offset(cfa: str) -> tuple[int, int]:
    """(dy, dx) such that the ``cfa`` pattern read from (dy, dx) is GRBG."""
    for dy in (0, 1):
        for dx in (0, 1):
            if "".join(cfa[((dy + i) % 2) * 2 + (dx + j) % 2] for i in (0, 1) for j in (0, 1)) == "GRBG":
                return dy, dx
    raise ValueError(f"not a Bayer pattern: {cfa}")  # unreachable after check_cfa


def gharbi2016(mosaic: torch.Tensor, cfa: str, tile: int = 512, device: str | torch.device | None = None
               ) -> torch.Tensor:
    """Demosaic with the Gharbi et al. 2016 network (see the module doc).

    Args:
        mosaic: Bayer mosaic ``(..., 1, H, W)``, float, nominal [0, 1] (sRGB-encoded for best results).
        cfa: any of :data:`~rawfield.isp.cfa.BAYER_PATTERNS`.
        tile: output tile side in pixels (rounded up to even); peak memory is about
            ``(tile + 64)² × 64 × 4`` bytes × a few for the activations (≈ 0.4 GB at 512).
        device: where the network runs (default: the mosaic's device).
    Returns:
        ``(..., 3, H, W)`` on the mosaic's device and dtype. Measured samples are re-estimated by the
        network (it is not constrained to keep them). Differentiable with respect to the mosaic.
    Raises:
        MissingExtraError: ``demosaicnet`` is not installed (``pip install 'rawfield[learned]'``).
    """
    check_image(mosaic, "demosaic", channels=1)
    check_cfa(cfa)
    dev = torch.device(device) if device is not None else mosaic.device
    net = _model(dev)
    lead, (h, w) = mosaic.shape[:-3], mosaic.shape[-2:]
    x = mosaic.to(dev, torch.float32).reshape(-1, 1, h, w)
    dy, dx = _grbg_offset(cfa)
    # GRBG at the origin, even size, then the network margin: all by mirroring (keeps the phase)
    hh, ww = h + dy, w + dx
    eh, ew = hh % 2, ww % 2
    g = mirror(x, dy + _MARGIN, eh + _MARGIN, dx + _MARGIN, ew + _MARGIN)
    masks = cfa_masks("GRBG", g.shape[-2], g.shape[-1], dev, torch.float32)  # (3, H', W')
    g = g * masks  # (N, 3, H', W'): the network's 3-channel mosaic
    t = tile + tile % 2
    out = torch.empty(x.shape[0], 3, hh + eh, ww + ew, device=dev, dtype=torch.float32)
    for y0 in range(0, hh + eh, t):
        for x0 in range(0, ww + ew, t):
            y1, x1 = min(y0 + t, hh + eh), min(x0 + t, ww + ew)
            piece = net(g[..., y0 : y1 + 2 * _MARGIN, x0 : x1 + 2 * _MARGIN])
            out[..., y0:y1, x0:x1] = piece[..., 1 : 1 + y1 - y0, 1 : 1 + x1 - x0]
    out = out[..., dy : dy + h, dx : dx + w]
    return out.reshape(*lead, 3, h, w).to(mosaic.device, mosaic.dtype)

