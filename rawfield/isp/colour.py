"""Colour: camera RGB → XYZ → working space, with chromatic adaptation (:mod:`.colorimetry`,
checked against colour-science).

Working spaces (registry :data:`WORKING_SPACES`): ``srgb``/``rec709`` (linear BT.709 primaries,
D65), ``rec2020`` (BT.2020, D65), ``display-p3`` (P3, D65), ``acescg`` (AP1, ACES white ≈ D60),
``xyz-d50``. Chromatic adaptation transforms (:data:`CAT_METHODS`): ``bradford`` (Lam 1985),
``cat16`` (Li et al. 2017), ``cat02``, ``von-kries``. Images are linear ``(..., 3, H, W)``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from rawfield.errors import InvalidInputError
from rawfield.isp._util import check_image, compute_dtype
from rawfield.isp.colorimetry import (  # noqa: F401 (the colour API in one place)
    CAT_METHODS,
    WORKING_SPACES,
    camera_to_working_matrix,
    xyz_d50_to_working_matrix,
)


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
