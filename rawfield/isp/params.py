"""Per-image develop parameters resolved from a raw file's metadata and the settings: white-balance gains,
the camera → working-space matrix and the EV (:func:`resolve`). Used by :func:`rawfield.isp.process.develop`
and :class:`rawfield.isp.pipeline.Pipeline` alike (imports run one way: params → pipeline → process)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rawfield.isp.colorimetry import camera_to_working_matrix
from rawfield.isp.config import PipelineConfig, is_kelvin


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
