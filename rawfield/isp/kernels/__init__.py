"""Fused numba kernels of the default develop, picked from a registry by demosaic method.

:data:`KERNELS` maps a demosaic name to its fused develop (``bilinear`` → :func:`.bilinear.fused_bilinear`,
``menon2007`` → :func:`.menon.fused_menon`); :func:`can_fuse` says when the fused path reproduces
the staged, differentiable :class:`~rawfield.isp.Pipeline` (a registered demosaic, a tone curve in
:data:`.tone.FAST_TONEMAPS`, no defect repair, no denoising) — within one code value, tests check it. Every
kernel is compiled with ``cache=True``.
"""

from __future__ import annotations

from rawfield.isp.kernels.bilinear import fused_bilinear
from rawfield.isp.kernels.menon import fused_menon, menon_planes
from rawfield.isp.kernels.tone import FAST_TONEMAPS, tone_lut

KERNELS = {"bilinear": fused_bilinear, "menon2007": fused_menon}
"""Demosaic method → fused develop ``f(counts, cfa, black2x2, white2x2, gains, matrix, ev, clip, *, tonemap_name,
encoding, bits) -> (H, W, 3)``."""


def can_fuse(config) -> bool:
    """True when a fused kernel reproduces the staged pipeline for ``config`` (a ``PipelineConfig``)."""
    return (config.demosaic in KERNELS and config.tonemap in (*FAST_TONEMAPS, "auto") and not config.defects
            and getattr(config, "denoise", "none") == "none")


__all__ = ["FAST_TONEMAPS", "KERNELS", "can_fuse", "fused_bilinear", "fused_menon", "menon_planes", "tone_lut"]
