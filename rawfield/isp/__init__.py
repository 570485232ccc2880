"""The camera pipeline as differentiable stages (pure torch functions plus ``nn.Module`` twins).

Images are float tensors ``(..., C, H, W)``, linear and unclamped until the display encoding;
Bayer mosaics are ``(..., 1, H, W)`` with a CFA name. See each module for the maths and sources.
"""

from rawfield.isp.camera_colour import ColourCalibration
from rawfield.isp.cfa import BAYER_PATTERNS, cfa_masks, mosaic
from rawfield.isp.colour import (
    CAT_METHODS,
    WORKING_SPACES,
    ColourMatrix,
    apply_matrix,
    camera_to_working_matrix,
    xyz_d50_to_working_matrix,
)
from rawfield.isp.config import PRESETS, PipelineConfig, get_preset
from rawfield.isp.defects import DefectRepair, detect_defects, repair_defects
from rawfield.isp.demosaic import DEMOSAIC_METHODS, Demosaic, demosaic
from rawfield.isp.encode import ENCODINGS, Encode, decode, encode, quantise
from rawfield.isp.exposure import Exposure, exposure
from rawfield.isp.levels import Levels, levels, saturation_mask
from rawfield.isp.pipeline import Pipeline, develop
from rawfield.isp.shading import LensShading, lens_shading
from rawfield.isp.tonemap import TONEMAPS, Tonemap, tonemap
from rawfield.isp.white_balance import (
    WB_METHODS,
    WhiteBalance,
    apply_white_balance,
    estimate_white_balance,
    grey_world,
    white_patch,
)

__all__ = [
    "BAYER_PATTERNS", "CAT_METHODS", "DEMOSAIC_METHODS", "ENCODINGS", "PRESETS", "TONEMAPS", "WB_METHODS",
    "WORKING_SPACES", "ColourCalibration", "ColourMatrix", "DefectRepair", "Demosaic", "Encode", "Exposure",
    "LensShading", "Levels", "Pipeline", "PipelineConfig", "Tonemap", "WhiteBalance", "apply_matrix",
    "apply_white_balance", "camera_to_working_matrix", "cfa_masks", "decode", "demosaic", "detect_defects",
    "develop", "encode", "estimate_white_balance", "exposure", "get_preset", "grey_world", "lens_shading",
    "levels", "mosaic", "quantise", "repair_defects", "saturation_mask", "tonemap", "white_patch",
    "xyz_d50_to_working_matrix",
]
