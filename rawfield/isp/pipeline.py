"""The ISP as one configurable pipeline, and :func:`develop`, the library call behind ``rawfield develop``
(settings and presets: :mod:`rawfield.isp.config`; fused fast paths: :mod:`rawfield.isp.kernels`).

Order of stages: levels → defective pixels (optional) → white balance → highlight clip (optional)
→ demosaic (Bayer only) → camera → working-space matrix → exposure (EV, plus the DNG
BaselineExposure) → tonemap → display encoding → quantise. Everything before quantise is torch
and differentiable with respect to the image and to the (tensor) gains/matrix/EV of
:meth:`Pipeline.render`; white-balance *estimation* (grey-world, white-patch percentiles) and
quantisation are not.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from rawfield.isp.colour import apply_matrix, camera_to_working_matrix
from rawfield.isp.config import PipelineConfig, get_preset, is_kelvin
from rawfield.isp.defects import repair_defects
from rawfield.isp.demosaic import demosaic
from rawfield.isp.encode import encode, quantise
from rawfield.isp.exposure import exposure
from rawfield.isp.tonemap import tonemap
from rawfield.isp.white_balance import apply_white_balance, estimate_white_balance


@dataclass
class DevelopParams:
    """Per-image parameters a :class:`Pipeline` resolved from the metadata (for sidecars/reproduction)."""

    wb_gains: np.ndarray
    matrix: np.ndarray
    ev: float
    colour_managed: bool
    notes: list[str] = field(default_factory=list)


def _orient(x: torch.Tensor, orientation: int) -> torch.Tensor:
    """Apply EXIF orientation (1–8) to ``(..., C, H, W)``."""
    ops = {2: lambda t: t.flip(-1), 3: lambda t: t.flip(-1, -2), 4: lambda t: t.flip(-2),
           5: lambda t: t.transpose(-1, -2), 6: lambda t: torch.rot90(t, -1, (-2, -1)),
           7: lambda t: torch.rot90(t, 1, (-2, -1)).flip(-2), 8: lambda t: torch.rot90(t, 1, (-2, -1))}
    return ops.get(int(orientation), lambda t: t)(x)


class Pipeline(nn.Module):
    """The configured ISP. ``forward(raw)`` → display-encoded float ``(3, H, W)`` (differentiable)."""

    def __init__(self, config: PipelineConfig | None = None, **settings: Any) -> None:
        super().__init__()
        self.config = (config or get_preset("default")).replace(**settings)

    def resolve(self, raw, x: torch.Tensor | None = None) -> DevelopParams:
        """White-balance gains, camera→working matrix and EV for ``raw`` (a :class:`RawImage`)."""
        cfg, md = self.config, raw.metadata
        notes: list[str] = []
        if cfg.wb in ("grey-world", "white-patch") or (cfg.wb == "as-shot" and md.as_shot_wb is None):
            x = raw.normalised() if x is None else x
            valid = ~raw.saturated
        else:
            valid = None  # not needed: no full-image pass
        if is_kelvin(cfg.wb):
            gains = estimate_white_balance("kelvin", calibration=md.calibration, kelvin=float(cfg.wb))
        else:
            as_shot = md.as_shot_wb
            if cfg.wb == "as-shot" and as_shot is None:
                notes.append("no as-shot white balance in the file: used grey-world")
                gains = estimate_white_balance("grey-world", x, raw.cfa, valid=valid)
            else:
                gains = estimate_white_balance(cfg.wb, x, raw.cfa, as_shot=as_shot, gains=cfg.wb_gains, valid=valid)
        if cfg.ccm is not None:
            matrix = camera_to_working_matrix(np.asarray(cfg.ccm, dtype=np.float64), cfg.space, cfg.cat)
            managed = True
        elif md.calibration is not None:
            matrix = camera_to_working_matrix(md.calibration.camera_to_xyz_d50(1.0 / gains), cfg.space, cfg.cat)
            managed = True
        else:
            matrix = np.eye(3)
            managed = False
            notes.append("no colour matrix for this camera: output is in camera RGB")
        ev = cfg.ev + ((md.baseline_exposure or 0.0) if cfg.baseline_exposure else 0.0)
        return DevelopParams(np.asarray(gains, dtype=np.float64), matrix, float(ev), managed, notes)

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
        if cfg.tonemap != "none":
            x = tonemap(x, cfg.tonemap)
        return encode(x, cfg.encoding)

    def forward(self, raw) -> torch.Tensor:
        x = raw.normalised()
        p = self.resolve(raw, x)
        out = self.render(x, raw.cfa, p.wb_gains, p.matrix, p.ev)
        return _orient(out, raw.metadata.orientation) if self.config.orient else out


def _orient_np(a: np.ndarray, orientation: int) -> np.ndarray:
    """EXIF orientation on ``(H, W, C)`` numpy (same as :func:`_orient`)."""
    ops = {2: lambda t: t[:, ::-1], 3: lambda t: t[::-1, ::-1], 4: lambda t: t[::-1], 5: lambda t: t.transpose(1, 0, 2),
           6: lambda t: np.rot90(t, -1), 7: lambda t: np.rot90(t, 1)[::-1], 8: lambda t: np.rot90(t, 1)}
    return np.ascontiguousarray(ops.get(int(orientation), lambda t: t)(a))


def develop(raw, config: PipelineConfig | None = None, *, fast: bool = True, params: DevelopParams | None = None,
            **settings: Any) -> np.ndarray:
    """Develop a :class:`~rawfield.capture.RawImage` to an image array.

    Args:
        raw: the decoded raw frame.
        config: base settings (default preset when None); ``settings`` override single fields
            (``demosaic=``, ``wb=``, ``ev=``, ``tonemap=``, ``encoding=``, ``bits=`` ...).
        fast: use a fused numba kernel (:data:`rawfield.isp.kernels.KERNELS`) when the settings allow it;
            its output equals the staged pipeline's within one 8-bit code value.
        params: white balance, matrix and EV already resolved by :meth:`Pipeline.resolve` for these
            settings (e.g. to record them in a sidecar); resolved here when None.
    Returns:
        ``(H, W, 3)`` numpy array: uint8 / uint16 for ``bits`` 8 / 16, float32 (unclipped) for 32.
    """
    from rawfield.isp import kernels

    pipe = Pipeline(config, **settings)
    cfg = pipe.config
    if cfg.view is not None:  # scene-linear develop, then the OCIO display view
        from rawfield.isp.display import apply_view

        lin = develop(raw, cfg.replace(view=None, encoding="linear", bits=32), fast=fast, params=params)
        return apply_view(lin, cfg.view, cfg.display, cfg.space, bits=cfg.bits, exact=cfg.view_exact)
    fusable = raw.cfa is not None and raw.black_periodic and min(raw.height, raw.width) >= 4
    if fast and fusable and kernels.can_fuse(cfg):
        p = params or pipe.resolve(raw)
        out = kernels.KERNELS[cfg.demosaic](raw.data[0].numpy(), raw.cfa, np.reshape(raw.black_level_2x2(), (2, 2)),
                                   np.reshape(raw.white_level_2x2(), (2, 2)), p.wb_gains, p.matrix, p.ev,
                                   cfg.clip_highlights, tonemap_name=cfg.tonemap, encoding=cfg.encoding,
                                   bits=cfg.bits)
        return _orient_np(out, raw.metadata.orientation) if cfg.orient else out
    with torch.no_grad():
        x = raw.normalised()
        p = params or pipe.resolve(raw, x)
        out = pipe.render(x, raw.cfa, p.wb_gains, p.matrix, p.ev)
        out = _orient(out, raw.metadata.orientation) if cfg.orient else out
    if cfg.bits == 32:
        return np.ascontiguousarray(out.to(torch.float32).permute(1, 2, 0).cpu().numpy())
    return np.ascontiguousarray(quantise(out, cfg.bits).transpose(1, 2, 0))
