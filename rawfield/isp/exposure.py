"""Exposure in EV stops: ``x · 2**ev`` on linear data (per-frame ``ev`` of shape ``(B,)``)."""

from __future__ import annotations

import torch
from torch import nn

from rawfield.isp._util import ParamLike, check_image, compute_dtype, per_frame


def exposure(x: torch.Tensor, ev: ParamLike) -> torch.Tensor:
    """Scale linear ``x (..., C, H, W)`` by ``2**ev``; +1 EV doubles every value. Unclamped."""
    check_image(x, "exposure")
    xf = x.to(compute_dtype(x))
    return xf * torch.exp2(per_frame(ev, xf, trailing=3))


class Exposure(nn.Module):
    """Module twin of :func:`exposure`; ``learnable=True`` makes ``ev`` a parameter."""

    def __init__(self, ev: float = 0.0, learnable: bool = False) -> None:
        super().__init__()
        self.ev = nn.Parameter(torch.tensor(float(ev)), requires_grad=learnable)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return exposure(x, self.ev)
