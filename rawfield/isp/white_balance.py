"""White balance: apply per-channel gains, and estimate them.

Gains are R, G, B multipliers normalised to G = 1, shape ``(3,)`` or per-frame ``(B, 3)``.
They apply to a Bayer mosaic ``(..., 1, H, W)`` (with its CFA) or an RGB image ``(..., 3, H, W)``.

Estimators (registry :data:`WB_METHODS`, dispatcher :func:`estimate_white_balance`):
``as-shot`` (the camera's AsShotNeutral), ``grey-world`` (Buchsbaum 1980: the scene averages to
grey), ``white-patch`` (Land 1977 retinex, made robust with a percentile), ``kelvin`` (a colour
temperature through the camera's colour matrices, DNG specification 1.6 ch. 6) and ``manual``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from rawfield.errors import InvalidInputError, unknown_method
from rawfield.isp._util import ParamLike, check_image, compute_dtype
from rawfield.isp.cfa import cfa_masks, check_cfa

if TYPE_CHECKING:
    from rawfield.isp.camera_colour import ColourCalibration

_EPS = 1e-8


def _gains(gains: ParamLike, x: torch.Tensor) -> torch.Tensor:
    g = torch.as_tensor(gains, dtype=compute_dtype(x), device=x.device)
    if g.shape[-1:] != (3,):
        raise InvalidInputError(f"white balance gains must end in 3 (R, G, B), got {tuple(g.shape)}")
    if not bool(torch.isfinite(g).all()) or bool((g <= 0).any()):
        raise InvalidInputError(f"white balance gains must be finite and > 0, got {g.tolist()}")
    return g


def apply_white_balance(x: torch.Tensor, gains: ParamLike, cfa: str | None = None) -> torch.Tensor:
    """Multiply each colour by its gain. ``x`` is ``(..., 1, H, W)`` with ``cfa`` or ``(..., 3, H, W)``;
    ``gains`` is ``(3,)`` or ``(B, 3)``. Linear in ``x``; unclamped."""
    check_image(x, "white_balance")
    xf = x.to(compute_dtype(x))
    g = _gains(gains, xf)
    if x.shape[-3] == 3:
        return xf * g[..., :, None, None]
    if x.shape[-3] != 1 or cfa is None:
        raise InvalidInputError("white_balance: a mosaic (..., 1, H, W) needs cfa=", hint="pass cfa='RGGB' etc.")
    m = cfa_masks(cfa, x.shape[-2], x.shape[-1], x.device, xf.dtype)  # (3, H, W)
    gain_map = torch.einsum("...c,chw->...hw", g, m)[..., None, :, :]
    return xf * gain_map


def _channel_stats(x: torch.Tensor, cfa: str | None, reduce: Callable[[torch.Tensor], torch.Tensor],
                   valid: torch.Tensor | None) -> np.ndarray:
    xf = x.detach().to(torch.float32)
    h, w = xf.shape[-2:]
    out = []
    for c in range(3):
        if xf.shape[-3] == 3:
            v = xf[..., c, :, :]
            ok = torch.ones_like(v, dtype=torch.bool)
        else:
            m = cfa_masks(check_cfa(cfa or ""), h, w, xf.device)[c] > 0
            v = xf[..., 0, :, :]
            ok = m.expand_as(v)
        if valid is not None:
            ok = ok & (valid[..., 0, :, :] if valid.shape[-3] == 1 else valid[..., c, :, :])
        sel = v[ok]
        out.append(float(reduce(sel)) if sel.numel() else float("nan"))
    return np.asarray(out)


def _normalise(level: np.ndarray, method: str) -> np.ndarray:
    if not np.all(np.isfinite(level)) or np.any(level <= _EPS):
        raise InvalidInputError(f"{method} white balance: a channel has no signal ({level.tolist()})",
                                hint="use --wb as-shot or manual gains for dark or single-colour frames")
    g = level[1] / level
    return g / g[1]


def grey_world(x: torch.Tensor, cfa: str | None = None, valid: torch.Tensor | None = None) -> np.ndarray:
    """Gains making the channel means equal (Buchsbaum 1980). ``valid``: bool mask of usable pixels
    (e.g. not saturated). Returns ``(3,)`` float gains with G = 1."""
    return _normalise(_channel_stats(x, cfa, torch.mean, valid), "grey-world")


def white_patch(x: torch.Tensor, cfa: str | None = None, percentile: float = 99.0,
                valid: torch.Tensor | None = None) -> np.ndarray:
    """Gains making each channel's ``percentile`` equal (robust white patch, Land 1977)."""
    q = percentile / 100.0

    def reduce(v: torch.Tensor) -> torch.Tensor:
        if v.numel() > 2_000_000:  # torch.quantile limit; a strided subsample is plenty
            v = v[:: v.numel() // 2_000_000 + 1]
        return torch.quantile(v, q)

    return _normalise(_channel_stats(x, cfa, reduce, valid), "white-patch")


def from_neutral(neutral: ParamLike) -> np.ndarray:
    """Gains ``1 / neutral`` (camera response to white, e.g. DNG AsShotNeutral), normalised to G = 1."""
    return _normalise(np.asarray(neutral, dtype=np.float64)[:3], "neutral")


def from_kelvin(calibration: ColourCalibration, kelvin: float, tint: float = 0.0) -> np.ndarray:
    """Gains for a Planckian illuminant of ``kelvin`` (1667–25000 K) through the camera matrices."""
    if not 1000.0 <= float(kelvin) <= 50000.0:
        raise InvalidInputError(f"colour temperature {kelvin} K is out of range", hint="use 1667–25000 K")
    return from_neutral(calibration.neutral_for_kelvin(float(kelvin)))


WB_METHODS: dict[str, str] = {
    "as-shot": "the camera's as-shot neutral (AsShotNeutral / AsShotWhiteXY)",
    "grey-world": "Buchsbaum 1980 grey world on unsaturated pixels",
    "white-patch": "Land 1977 white patch at the 99th percentile",
    "kelvin": "Planckian illuminant through the camera colour matrices",
    "manual": "explicit R, G, B gains",
}


def estimate_white_balance(method: str, x: torch.Tensor | None = None, cfa: str | None = None, *,
                           as_shot: ParamLike | None = None, calibration: ColourCalibration | None = None,
                           kelvin: float | None = None, gains: ParamLike | None = None,
                           valid: torch.Tensor | None = None) -> np.ndarray:
    """Dispatch to an estimator of :data:`WB_METHODS`; returns ``(3,)`` gains with G = 1."""
    if method == "as-shot":
        if as_shot is None:
            raise InvalidInputError("the file has no as-shot white balance", hint="use grey-world or a kelvin value")
        g = np.asarray(as_shot, dtype=np.float64)
        return g / g[1]
    if method == "grey-world":
        return grey_world(x, cfa, valid)
    if method == "white-patch":
        return white_patch(x, cfa, valid=valid)
    if method == "kelvin":
        if calibration is None or kelvin is None:
            raise InvalidInputError("kelvin white balance needs the camera's colour matrices and a temperature")
        return from_kelvin(calibration, kelvin)
    if method == "manual":
        g = np.asarray(gains, dtype=np.float64)
        return g / g[1]
    raise unknown_method("white balance", method, list(WB_METHODS))


class WhiteBalance(nn.Module):
    """Module twin of :func:`apply_white_balance`; ``learnable=True`` makes the gains a parameter."""

    def __init__(self, gains: ParamLike, cfa: str | None = None, learnable: bool = False) -> None:
        super().__init__()
        self.gains = nn.Parameter(torch.as_tensor(gains, dtype=torch.float32), requires_grad=learnable)
        self.cfa = cfa

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return apply_white_balance(x, self.gains, self.cfa)
