"""The ISP as one configurable, differentiable pipeline (:class:`Pipeline`). Settings and presets:
:mod:`rawfield.isp.config`; :func:`rawfield.isp.process.develop` runs it (or a fused kernel of
:mod:`rawfield.isp.kernels`) on a raw file.

Order of stages: levels → defective pixels (optional) → white balance → highlight clip (optional)
→ demosaic (Bayer only) → camera → working-space matrix → exposure (EV, plus the DNG
BaselineExposure) → tonemap → display encoding → quantise. Everything before quantise is torch
and differentiable with respect to the image and to the (tensor) gains/matrix/EV of
:meth:`Pipeline.render`; white-balance *estimation* (grey-world, white-patch percentiles) and
quantisation are not.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from rawfield.isp.colour import apply_matrix
from rawfield.isp.config import PipelineConfig, effective_tonemap, get_preset
from rawfield.isp.defects import repair_defects
from rawfield.isp.demosaic import demosaic
from rawfield.isp.encode import encode
from rawfield.isp.exposure import exposure
from rawfield.isp.orientation import orient
from rawfield.isp.params import DevelopParams, resolve
from rawfield.isp.tonemap import tonemap
from rawfield.isp.white_balance import apply_white_balance


class Pipeline(nn.Module):
    """The configured ISP. ``forward(raw)`` → display-encoded float ``(3, H, W)`` (differentiable)."""

    def __init__(self, config: PipelineConfig | None = None, **settings: Any) -> None:
        super().__init__()
        self.config = (config or get_preset("default")).replace(**settings)

    def resolve(self, raw, x: torch.Tensor | None = None) -> DevelopParams:
        """White-balance gains, camera→working matrix and EV for ``raw`` (a :class:`RawImage`),
        see :func:`rawfield.isp.params.resolve`."""
        return resolve(raw, self.config, x)

    def render(self, x: torch.Tensor, cfa: str | None, gains, matrix, ev) -> torch.Tensor:
        """The tensor path on normalised data ``x`` (``(..., 1, H, W)`` Bayer or ``(..., 3, H, W)``);
        ``gains (3,)|(B, 3)``, ``matrix (3, 3)|(B, 3, 3)`` and ``ev`` scalar or ``(B,)`` may be tensors
        with gradients. Returns encoded float ``(..., 3, H, W)``, unquantised."""
        cfg = self.config
        if cfg.defects and cfa is not None:
            x = repair_defects(x)
        x = apply_white_balance(x, gains, cfa)
        if cfg.clip_highlights:
            x = x.clamp(max=1.0)
        if cfa is not None:
            x = demosaic(x, cfa, cfg.demosaic)
        x = apply_matrix(x, matrix)
        if isinstance(ev, torch.Tensor) or ev != 0.0:  # an effect that does nothing is not computed
            x = exposure(x, ev)
        name, kw = effective_tonemap(cfg, float(ev.detach().max()) if isinstance(ev, torch.Tensor) else float(ev))
        if name != "none":
            x = tonemap(x, name, **kw)
        return encode(x, cfg.encoding)

    def forward(self, raw) -> torch.Tensor:
        x = raw.normalised()
        p = self.resolve(raw, x)
        out = self.render(x, raw.cfa, p.wb_gains, p.matrix, p.ev)
        return orient(out, raw.metadata.orientation) if self.config.orient else out
