"""Black/white level normalisation and the saturation mask.

After :func:`levels`, 0 is black and 1 is the white (saturation) level. Nothing is clamped: values
below 0 are noise around black, values above 1 are clipped sensor data and are flagged by
:func:`saturation_mask` (computed on the raw counts, before normalisation).
"""

from __future__ import annotations

import torch
from torch import nn

from rawfield.isp._util import ParamLike, check_image, compute_dtype, per_frame

_MIN_RANGE = 1e-6


def _as_level(v: ParamLike | torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Scalars and ``(B,)`` vectors become per-frame; full tensors broadcast as given."""
    if isinstance(v, torch.Tensor) and v.ndim >= 3:
        return v.to(device=x.device, dtype=compute_dtype(x))
    return per_frame(v, x, trailing=3)


def levels(x: torch.Tensor, black: ParamLike, white: ParamLike) -> torch.Tensor:
    """Normalise raw counts: ``(x - black) / (white - black)``.

    Args:
        x: raw counts, float ``(..., C, H, W)``.
        black, white: scalars, per-frame ``(B,)`` tensors, or maps broadcastable to ``x``
            (e.g. the per-pixel black level ``(1, H, W)`` of :class:`rawfield.capture.RawImage`).
    Returns:
        float tensor of ``x``'s shape; 0 = black, 1 = white, unclamped. A white level at or below
        the black level is guarded (range >= 1e-6) instead of dividing by zero.
    """
    check_image(x, "levels")
    xf = x.to(compute_dtype(x))
    b, w = _as_level(black, xf), _as_level(white, xf)
    return (xf - b) / (w - b).clamp_min(_MIN_RANGE)


def saturation_mask(x: torch.Tensor, white: ParamLike, margin: float = 0.0) -> torch.Tensor:
    """Bool mask of pixels at or above ``white - margin`` (raw counts; same broadcasting as levels)."""
    check_image(x, "saturation_mask")
    return x.to(compute_dtype(x)) >= _as_level(white, x) - margin


class Levels(nn.Module):
    """Module twin of :func:`levels` with fixed black and white levels."""

    def __init__(self, black: ParamLike, white: ParamLike) -> None:
        super().__init__()
        self.black, self.white = black, white

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return levels(x, self.black, self.white)
