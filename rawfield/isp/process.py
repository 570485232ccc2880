"""Developing one raw frame: :func:`resolve` (white balance, colour matrix and EV from the file and
the settings) and :func:`develop` (a fused numba or numpy kernel of :mod:`rawfield.isp.kernels` when the
settings allow it, else the staged, differentiable :class:`rawfield.isp.pipeline.Pipeline`).

The common case — as-shot or manual white balance, a fused demosaic and tone curve — runs without
importing torch (about 1.5 s of start-up saved per process); anything else imports it when needed.
Output arrays are ``(H, W, 3)`` numpy, the layout image files take.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rawfield.isp.colorimetry import camera_to_working_matrix
from rawfield.isp.config import PipelineConfig, effective_tonemap, get_preset, is_kelvin


@dataclass
class DevelopParams:
    """Per-image parameters resolved from the metadata (for sidecars/reproduction)."""

    wb_gains: np.ndarray
    matrix: np.ndarray
    ev: float
    colour_managed: bool
    notes: list[str] = field(default_factory=list)


def resolve(raw, config: PipelineConfig, x=None) -> DevelopParams:
    """White-balance gains ``(3,)`` (G = 1), the white-balanced camera → working-space matrix
    ``(3, 3)`` and the EV (``config.ev`` plus the DNG BaselineExposure when enabled) for ``raw``
    (a :class:`~rawfield.capture.RawImage`). ``x``: its normalised data when already computed
    (image-based white balance: grey-world, white-patch, or as-shot without an as-shot neutral)."""
    cfg, md = config, raw.metadata
    notes: list[str] = []
    if cfg.wb == "as-shot" and md.as_shot_wb is not None:
        g = np.asarray(md.as_shot_wb, dtype=np.float64)
        gains = g / g[1]
    elif cfg.wb == "manual" and cfg.wb_gains is not None:
        g = np.asarray(cfg.wb_gains, dtype=np.float64)
        gains = g / g[1]
    else:
        from rawfield.isp.white_balance import estimate_white_balance

        if is_kelvin(cfg.wb):
            gains = estimate_white_balance("kelvin", calibration=md.calibration, kelvin=float(cfg.wb))
        else:
            x = raw.normalised() if x is None else x
            method = cfg.wb
            if cfg.wb == "as-shot":
                notes.append("no as-shot white balance in the file: used grey-world")
                method = "grey-world"
            gains = estimate_white_balance(method, x, raw.cfa, gains=cfg.wb_gains, valid=~raw.saturated)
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


def orient_array(a: np.ndarray, orientation: int) -> np.ndarray:
    """EXIF orientation (1–8) on ``(H, W, C)`` numpy (as :func:`rawfield.isp.pipeline._orient` on tensors)."""
    ops = {2: lambda t: t[:, ::-1], 3: lambda t: t[::-1, ::-1], 4: lambda t: t[::-1], 5: lambda t: t.transpose(1, 0, 2),
           6: lambda t: np.rot90(t, -1), 7: lambda t: np.rot90(t, 1)[::-1], 8: lambda t: np.rot90(t, 1)}
    return np.ascontiguousarray(ops.get(int(orientation), lambda t: t)(a))


def _dng_noise(raw):
    from rawfield.errors import InvalidInputError
    from rawfield.isp.noise import NoiseModel

    if not raw.metadata.noise_profile:
        raise InvalidInputError("denoise needs the frame's noise: the file has no DNG NoiseProfile", path=raw.path,
                                hint="pass noise= (e.g. rawfield.calibration.noise.frame_noise), or use "
                                     "`rawfield develop --denoise bm3d [--profile P]`, which estimates it")
    return NoiseModel.from_dng(raw.metadata.noise_profile)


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
            out = kernels.KERNELS[cfg.demosaic](raw.array[0], raw.cfa, np.reshape(raw.black_level_2x2(), (2, 2)),
                                                np.reshape(raw.white_level_2x2(), (2, 2)), p.wb_gains, p.matrix, p.ev,
                                                cfg.clip_highlights, tonemap_name=tone,
                                                tonemap_white=tone_kw.get("white"), encoding=cfg.encoding,
                                                bits=cfg.bits,
                                                jit=kernels.use_jit(raw.height * raw.width) if jit is None else jit)
            return orient_array(out, raw.metadata.orientation) if cfg.orient else out
    import torch

    from rawfield.isp.encode import quantise
    from rawfield.isp.pipeline import Pipeline, _orient

    pipe = Pipeline(cfg)
    with torch.no_grad():
        x = raw.normalised()
        if cfg.denoise != "none" and raw.cfa is not None:
            from rawfield.isp.denoise import denoise_bm3d

            x = denoise_bm3d(x, raw.cfa, noise if noise is not None else _dng_noise(raw))
        p = params or resolve(raw, cfg, x)
        out = pipe.render(x, raw.cfa, p.wb_gains, p.matrix, p.ev)
        out = _orient(out, raw.metadata.orientation) if cfg.orient else out
    if cfg.bits == 32:
        return np.ascontiguousarray(out.to(torch.float32).permute(1, 2, 0).cpu().numpy())
    return np.ascontiguousarray(quantise(out, cfg.bits).transpose(1, 2, 0))
