"""Developing one raw frame: :func:`resolve` (white balance, colour matrix and EV from the file and
the settings) and :func:`develop` (a fused numba or numpy kernel of :mod:`rawfield.isp.kernels` when the
settings allow it, else the staged, differentiable :class:`rawfield.isp.pipeline.Pipeline`).

The common case — as-shot or manual white balance, a fused demosaic and tone curve — runs without
importing torch (about 1.5 s of start-up saved per process); anything else imports it when needed.
Output arrays are ``(H, W, 3)`` numpy, the layout image files take.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rawfield.isp.config import PipelineConfig, effective_tonemap, get_preset
from rawfield.isp.orientation import orient, orient_array
from rawfield.isp.params import DevelopParams, resolve


def _dng_noise(raw):
    from rawfield.errors import InvalidInputError
    from rawfield.isp.noise import NoiseModel

    if not raw.metadata.noise_profile:
        raise InvalidInputError("denoise needs the frame's noise: the file has no DNG NoiseProfile", path=raw.path,
                                hint="pass noise= (e.g. rawfield.calibration.noise.frame_noise), or use "
                                     "`rawfield develop --denoise bm3d [--profile P]`, which estimates it")
    return NoiseModel.from_dng(raw.metadata.noise_profile)


def _tone_and_encode(lin: np.ndarray, tone: str, tone_kw: dict, cfg: PipelineConfig, jit: bool) -> np.ndarray:
    """A fused kernel's linear ``(H, W, 3)`` float32 output through a tone operator that is not per-pixel
    (``local``: :func:`rawfield.isp.kernels.local.local_encode`, numba or numpy), then ``cfg``'s encoding and
    quantisation."""
    from rawfield.isp.kernels.local import local_encode

    if tone != "local" or tone_kw:
        raise ValueError(f"no fused second pass for tone operator {tone!r}")
    return local_encode(lin, cfg.encoding, cfg.bits, jit)


def develop(raw, config: PipelineConfig | None = None, *, fast: bool = True, params: DevelopParams | None = None,
            noise=None, jit: bool | None = None, **settings: Any) -> np.ndarray:
    """Develop a :class:`~rawfield.capture.RawImage` to an image array.

    Args:
        raw: the decoded raw frame.
        config: base settings (default preset when None); ``settings`` override single fields
            (``demosaic=``, ``wb=``, ``ev=``, ``tonemap=``, ``encoding=``, ``bits=`` ...).
        fast: use a fused kernel (:data:`rawfield.isp.kernels.KERNELS`) when the settings allow it;
            its output equals the staged pipeline's within one 8-bit code value.
        params: white balance, matrix and EV already resolved by :func:`resolve` for these
            settings (e.g. to record them in a sidecar); resolved here when None.
        noise: the frame's :class:`~rawfield.isp.noise.NoiseModel` for ``denoise`` (normalised units);
            default its DNG NoiseProfile (:func:`rawfield.calibration.noise.frame_noise` also reads a
            profile or estimates it).
        jit: the fused kernel in numba (True) or numpy (False); None picks
            (:func:`rawfield.isp.kernels.use_jit`: numpy for one small frame in a process without numba).
    Returns:
        ``(H, W, 3)`` numpy array: uint8 / uint16 for ``bits`` 8 / 16, float32 (unclipped) for 32.
    """
    cfg = (config or get_preset("default")).replace(**settings)
    if cfg.view is not None:  # scene-linear develop, then the OCIO display view
        from rawfield.isp.display import apply_view

        lin = develop(raw, cfg.replace(view=None, encoding="linear", bits=32), fast=fast, params=params)
        return apply_view(lin, cfg.view, cfg.display, cfg.space, bits=cfg.bits, exact=cfg.view_exact)
    fusable = raw.cfa is not None and raw.black_periodic and min(raw.height, raw.width) >= 4
    if fast and fusable:
        from rawfield.isp import kernels

        if kernels.can_fuse(cfg):
            p = params or resolve(raw, cfg)
            tone, tone_kw = effective_tonemap(cfg, p.ev)
            two_pass = tone not in kernels.FAST_TONEMAPS  # local: the fused demosaic to linear, then the operator
            jit = kernels.use_jit(raw.height * raw.width) if jit is None else jit
            out = kernels.KERNELS[cfg.demosaic](raw.array[0], raw.cfa, np.reshape(raw.black_level_2x2(), (2, 2)),
                                                np.reshape(raw.white_level_2x2(), (2, 2)), p.wb_gains, p.matrix, p.ev,
                                                cfg.clip_highlights, tonemap_name="none" if two_pass else tone,
                                                tonemap_white=tone_kw.get("white"),
                                                encoding="linear" if two_pass else cfg.encoding,
                                                bits=32 if two_pass else cfg.bits, jit=jit)
            if two_pass:
                out = _tone_and_encode(out, tone, tone_kw, cfg, jit)
            return orient_array(out, raw.metadata.orientation) if cfg.orient else out
    import torch

    from rawfield.isp.encode import quantise
    from rawfield.isp.pipeline import Pipeline

    pipe = Pipeline(cfg)
    with torch.no_grad():
        x = raw.normalised()
        if cfg.denoise != "none" and raw.cfa is not None:
            from rawfield.isp.denoise import denoise_bm3d

            x = denoise_bm3d(x, raw.cfa, noise if noise is not None else _dng_noise(raw))
        p = params or resolve(raw, cfg, x)
        out = pipe.render(x, raw.cfa, p.wb_gains, p.matrix, p.ev)
        out = orient(out, raw.metadata.orientation) if cfg.orient else out
    if cfg.bits == 32:
        return np.ascontiguousarray(out.to(torch.float32).permute(1, 2, 0).cpu().numpy())
    return np.ascontiguousarray(quantise(out, cfg.bits).transpose(1, 2, 0))
