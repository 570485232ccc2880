"""The camera pipeline as differentiable stages (pure torch functions plus ``nn.Module`` twins).

Images are float tensors ``(..., C, H, W)``, linear and unclamped until the display encoding;
Bayer mosaics are ``(..., 1, H, W)`` with a CFA name. See each module for the maths and sources.

Names load on first use (PEP 562), so ``import rawfield.isp.config`` or the fused develop path
never imports torch; ``from rawfield.isp import demosaic`` works as before.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

_EXPORTS = {
    "camera_colour": ["ColourCalibration"],
    "cfa": ["BAYER_PATTERNS", "cfa_masks", "mosaic"],
    "colour": ["ColourMatrix", "apply_matrix", "camera_to_working_matrix", "xyz_d50_to_working_matrix"],
    "colorimetry": ["CAT_METHODS", "WORKING_SPACES"],
    "config": ["PRESETS", "PipelineConfig", "get_preset"],
    "defects": ["DefectRepair", "detect_defects", "repair_defects"],
    "demosaic": ["DEMOSAIC_METHODS", "Demosaic", "demosaic"],
    "process": ["develop"],
    "params": ["DevelopParams", "resolve"],
    "encode": ["ENCODINGS", "Encode", "decode", "encode", "quantise"],
    "exposure": ["Exposure", "exposure"],
    "levels": ["Levels", "levels", "saturation_mask"],
    "pipeline": ["Pipeline"],
    "shading": ["LensShading", "lens_shading"],
    "tonemap": ["TONEMAPS", "Tonemap", "tonemap"],
    "white_balance": ["WB_METHODS", "WhiteBalance", "apply_white_balance", "estimate_white_balance", "grey_world",
                      "white_patch"],
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'rawfield.isp' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"rawfield.isp.{_WHERE[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__


class _Package(types.ModuleType):
    """Keeps an export (the function ``tonemap``) when its same-named submodule (``isp/tonemap.py``)
    is imported: the import system would otherwise bind the module over it."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _WHERE and isinstance(value, types.ModuleType) and value.__name__ == f"{__name__}.{name}":
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
