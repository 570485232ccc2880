"""Lens shading (vignetting and colour shading) correction by a per-channel gain map.

The gain map is a low-resolution grid ``(C, h, w)`` spanning the image corner to corner (as the
DNG GainMap opcode stores it), bilinearly interpolated to full resolution and multiplied in.
For a Bayer mosaic ``(..., 1, H, W)`` give ``C = 4`` maps for the 2x2 CFA positions in row-major
order, or ``C = 3`` for R, G, B (with ``cfa``); for RGB images ``C = 3``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from rawfield.errors import InvalidInputError
from rawfield.isp._util import check_image, compute_dtype
from rawfield.isp.cfa import cfa_masks


def _upsample(gain: torch.Tensor, h: int, w: int) -> torch.Tensor:
    return F.interpolate(gain[None], size=(h, w), mode="bilinear", align_corners=True)[0]


def lens_shading(x: torch.Tensor, gain_map: torch.Tensor, cfa: str | None = None) -> torch.Tensor:
    """Multiply ``x`` by the interpolated gain map (see module doc for shapes). Gains are >= 0."""
    check_image(x, "lens_shading")
    g = torch.as_tensor(gain_map, dtype=compute_dtype(x), device=x.device)
    if g.ndim != 3:
        raise InvalidInputError(f"lens_shading: gain map must be (C, h, w), got {tuple(g.shape)}")
    xf = x.to(compute_dtype(x))
    h, w = x.shape[-2:]
    if x.shape[-3] == 1:  # Bayer mosaic
        if g.shape[0] == 4:
            full = _upsample(g, h, w)
            pos = torch.arange(h, device=x.device)[:, None] % 2 * 2 + torch.arange(w, device=x.device) % 2
            gain = full.gather(0, pos[None]).reshape(1, h, w)
        elif g.shape[0] == 3 and cfa is not None:
            gain = (_upsample(g, h, w) * cfa_masks(cfa, h, w, x.device, g.dtype)).sum(0, keepdim=True)
        else:
            raise InvalidInputError("lens_shading: a mosaic needs a 4-plane map, or 3 planes and cfa=")
    elif g.shape[0] in (1, x.shape[-3]):
        gain = _upsample(g, h, w)
    else:
        raise InvalidInputError(f"lens_shading: {g.shape[0]} gain planes for {x.shape[-3]} channels")
    return xf * gain


class LensShading(nn.Module):
    """Module twin of :func:`lens_shading` with a fixed (or learnable) gain map."""

    def __init__(self, gain_map: torch.Tensor, cfa: str | None = None, learnable: bool = False) -> None:
        super().__init__()
        self.gain_map = nn.Parameter(torch.as_tensor(gain_map).float(), requires_grad=learnable)
        self.cfa = cfa

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return lens_shading(x, self.gain_map, self.cfa)
