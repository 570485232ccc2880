"""The inverse direction (Brooks et al. 2019, "Unprocessing images for learned raw denoising", §3.1):
display or linear RGB → the raw a camera would record.

Steps, each the inverse of a develop stage: inverse tone curve (Brooks' smoothstep) → decode the
display encoding (sRGB/Rec.709) → exposure → working space → white-balanced camera RGB (inverse
colour matrix) → inverse white balance, optionally with Brooks' highlight protection → mosaic.
Levels, bit depth and noise are applied by the capture simulator (:mod:`rawfield.sim.sensor`).
Images are ``(..., 3, H, W)``.
"""

from __future__ import annotations

import numpy as np
import torch

from rawfield.errors import unknown_method
from rawfield.isp.cfa import mosaic
from rawfield.isp.colour import WORKING_SPACES, apply_matrix
from rawfield.isp.encode import decode


def inverse_smoothstep(y: torch.Tensor) -> torch.Tensor:
    """Inverse of ``3x² − 2x³`` on [0, 1]: ``0.5 − sin(asin(1 − 2y) / 3)`` (Brooks 2019 eq. 2)."""
    y = y.clamp(0.0, 1.0)
    return 0.5 - torch.sin(torch.asin(1.0 - 2.0 * y) / 3.0)


def working_to_camera_matrix(xyz_to_camera: np.ndarray, space: str = "srgb") -> np.ndarray:
    """``(3, 3)``: linear ``space`` RGB → raw camera RGB for a scene lit by the space's white.

    RGB goes to XYZ under the space's own white (no adaptation: the scene light *is* that white),
    then through the XYZ→camera matrix (a DNG ColorMatrix calibrated for that light, e.g.
    illuminant 21 = D65 for sRGB). The camera neutral of the white is ``M @ (1, 1, 1)``.
    """
    if space not in WORKING_SPACES or WORKING_SPACES[space] is None:
        raise unknown_method("working space", space, [k for k, v in WORKING_SPACES.items() if v])
    from rawfield.isp.colorimetry import rgb_to_xyz_matrix

    rgb_to_xyz = rgb_to_xyz_matrix(WORKING_SPACES[space])
    return np.asarray(xyz_to_camera, dtype=np.float64) @ rgb_to_xyz


def protect_highlights(wb_balanced: torch.Tensor, inverse_gains: torch.Tensor, inflection: float = 0.9) -> torch.Tensor:
    """Brooks 2019 "safe" inverse white balance: near white, blend the inverse gains towards 1 so
    that re-applying the gains cannot push a channel past the white level. ``inverse_gains (3,)``."""
    gray = wb_balanced.mean(dim=-3, keepdim=True)
    mask = ((gray - inflection).clamp_min(0.0) / (1.0 - inflection)) ** 2
    g = inverse_gains[:, None, None]
    safe = torch.maximum(mask + (1.0 - mask) * g, g)
    return wb_balanced * safe


def unprocess(image: torch.Tensor, *, xyz_to_camera: np.ndarray, cfa: str | None = "RGGB",
              encoding: str = "linear", space: str = "srgb", ev: float = 0.0, tone: str = "none",
              highlights: bool = False) -> tuple[torch.Tensor, np.ndarray]:
    """Image ``(..., 3, H, W)`` → normalised raw (0 = black, 1 = white level) and the camera neutral.

    Args:
        image: display-encoded (``encoding``) or linear RGB in ``space``.
        xyz_to_camera: the camera's D65 ColorMatrix (XYZ → camera).
        cfa: Bayer layout, or None to keep 3 channels (LinearRaw).
        ev: exposure change applied in linear light before the camera.
        tone: ``"smoothstep"`` to undo Brooks' global tone curve first, or ``"none"``.
        highlights: apply Brooks' highlight-protected inverse white balance.
    Returns:
        ``(raw (..., 1|3, H, W), neutral (3,) with G = 1)``, unclamped (the simulator clips).
    """
    if tone not in ("none", "smoothstep"):
        raise unknown_method("inverse tone curve", tone, ["none", "smoothstep"])
    x = inverse_smoothstep(image) if tone == "smoothstep" else image
    lin = decode(x, encoding) * (2.0**ev)
    m = working_to_camera_matrix(xyz_to_camera, space)
    neutral = m @ np.ones(3)
    balanced = apply_matrix(lin, m / neutral[:, None])  # white-balanced camera RGB: white → (1, 1, 1)
    inv = torch.as_tensor(neutral, dtype=balanced.dtype)
    cam = protect_highlights(balanced, inv) if highlights else balanced * inv[:, None, None]
    out = mosaic(cam, cfa) if cfa is not None else cam
    return out, neutral / neutral[1]
