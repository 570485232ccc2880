"""The inverse direction (Brooks et al. 2019, "Unprocessing images for learned raw denoising"):
display or linear RGB → the raw a camera would record.

This module holds the colour and level steps; noise models and capture simulation build on it.
Images are ``(..., 3, H, W)`` linear unless stated.
"""

from __future__ import annotations

import numpy as np
import torch

from rawfield import _lazy
from rawfield.errors import unknown_method
from rawfield.isp.cfa import mosaic
from rawfield.isp.colour import WORKING_SPACES, apply_matrix
from rawfield.isp.encode import decode


def working_to_camera_matrix(xyz_to_camera: np.ndarray, space: str = "srgb") -> np.ndarray:
    """``(3, 3)``: linear ``space`` RGB → raw camera RGB for a scene lit by the space's white.

    RGB goes to XYZ under the space's own white (no adaptation: the scene light *is* that white),
    then through the XYZ→camera matrix (a DNG ColorMatrix calibrated for that light, e.g.
    illuminant 21 = D65 for sRGB). The camera neutral of the white is ``M @ (1, 1, 1)``.
    """
    if space not in WORKING_SPACES or WORKING_SPACES[space] is None:
        raise unknown_method("working space", space, [k for k, v in WORKING_SPACES.items() if v])
    rgb_to_xyz = np.asarray(_lazy.colour().RGB_COLOURSPACES[WORKING_SPACES[space]].matrix_RGB_to_XYZ)
    return np.asarray(xyz_to_camera, dtype=np.float64) @ rgb_to_xyz


def unprocess(image: torch.Tensor, *, xyz_to_camera: np.ndarray, cfa: str | None = "RGGB",
              encoding: str = "linear", space: str = "srgb", ev: float = 0.0) -> tuple[torch.Tensor, np.ndarray]:
    """Image ``(..., 3, H, W)`` → normalised raw (0 = black, 1 = white level) and the camera neutral.

    Steps: decode the display encoding, scale by ``2**ev``, working space → camera RGB through
    :func:`working_to_camera_matrix` (this also applies the scene white's colour cast, i.e. the
    inverse white balance), then mosaic with ``cfa`` (None keeps 3 channels, as LinearRaw).
    Returns ``(raw (..., 1|3, H, W), neutral (3,) with G = 1)``. Unclamped: the caller clips at the
    white level when it quantises.
    """
    lin = decode(image, encoding) * (2.0 ** ev)
    m = working_to_camera_matrix(xyz_to_camera, space)
    cam = apply_matrix(lin, m)
    neutral = m @ np.ones(3)
    out = mosaic(cam, cfa) if cfa is not None else cam
    return out, neutral / neutral[1]
