"""Colour: camera RGB → XYZ → working space, with chromatic adaptation (colour-science matrices).

Working spaces (registry :data:`WORKING_SPACES`): ``srgb``/``rec709`` (linear BT.709 primaries,
D65), ``rec2020`` (BT.2020, D65), ``display-p3`` (P3, D65), ``acescg`` (AP1, ACES white ≈ D60),
``xyz-d50``. Chromatic adaptation transforms (:data:`CAT_METHODS`): ``bradford`` (Lam 1985),
``cat16`` (Li et al. 2017), ``cat02``, ``von-kries``. Images are linear ``(..., 3, H, W)``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch
from torch import nn

from rawfield import _lazy
from rawfield.errors import InvalidInputError, unknown_method
from rawfield.isp._util import check_image, compute_dtype
from rawfield.isp.camera_colour import D50_XY, chromatic_adaptation

WORKING_SPACES: dict[str, str | None] = {
    "srgb": "sRGB",
    "rec709": "ITU-R BT.709",
    "rec2020": "ITU-R BT.2020",
    "display-p3": "Display P3",
    "acescg": "ACEScg",
    "xyz-d50": None,
}
CAT_METHODS: dict[str, str] = {"bradford": "Bradford", "cat16": "CAT16", "cat02": "CAT02", "von-kries": "Von Kries"}


@lru_cache(maxsize=64)
def _xyz_d50_to_working(space: str, cat: str) -> tuple[tuple[float, ...], ...]:
    if space not in WORKING_SPACES:
        raise unknown_method("working space", space, list(WORKING_SPACES))
    if cat not in CAT_METHODS:
        raise unknown_method("chromatic adaptation", cat, list(CAT_METHODS))
    name = WORKING_SPACES[space]
    if name is None:
        return tuple(map(tuple, np.eye(3)))
    colour = _lazy.colour()

    cs = colour.RGB_COLOURSPACES[name]
    m = np.asarray(cs.matrix_XYZ_to_RGB) @ chromatic_adaptation(D50_XY, np.asarray(cs.whitepoint), CAT_METHODS[cat])
    return tuple(map(tuple, m))


def xyz_d50_to_working_matrix(space: str = "srgb", cat: str = "bradford") -> np.ndarray:
    """``(3, 3)`` float64: XYZ (D50) → linear ``space`` RGB, adapting D50 to the space's white."""
    return np.array(_xyz_d50_to_working(space, cat))


def camera_to_working_matrix(camera_to_xyz_d50: np.ndarray, space: str = "srgb", cat: str = "bradford") -> np.ndarray:
    """``(3, 3)``: white-balanced camera RGB → working space (white (1,1,1) stays (1,1,1) up to the
    space's normalisation)."""
    return xyz_d50_to_working_matrix(space, cat) @ np.asarray(camera_to_xyz_d50, dtype=np.float64)


def apply_matrix(x: torch.Tensor, matrix: np.ndarray | torch.Tensor) -> torch.Tensor:
    """Per-pixel ``M @ rgb`` for ``x (..., 3, H, W)`` and ``M (3, 3)`` or per-frame ``(B, 3, 3)``."""
    check_image(x, "colour matrix", channels=3)
    xf = x.to(compute_dtype(x))
    m = torch.as_tensor(matrix, dtype=xf.dtype, device=x.device)
    if m.shape[-2:] != (3, 3) or not bool(torch.isfinite(m).all()):
        raise InvalidInputError(f"colour matrix must be finite (..., 3, 3), got {tuple(m.shape)}")
    return torch.einsum("...ij,...jhw->...ihw", m, xf)


class ColourMatrix(nn.Module):
    """Module twin of :func:`apply_matrix` (``learnable=True`` for CCM fitting by gradient)."""

    def __init__(self, matrix: np.ndarray | torch.Tensor, learnable: bool = False) -> None:
        super().__init__()
        self.matrix = nn.Parameter(torch.as_tensor(np.asarray(matrix), dtype=torch.float32), requires_grad=learnable)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return apply_matrix(x, self.matrix)
