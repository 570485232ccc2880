"""EXIF orientation (1–8, TIFF/EP tag 274) applied to images: :func:`orient` on tensors ``(..., C, H, W)``,
:func:`orient_array` on numpy ``(H, W, C)``."""

from __future__ import annotations

import numpy as np


def orient(x, orientation: int):
    """Apply EXIF orientation (1–8) to a tensor ``(..., C, H, W)`` (1 and unknown values: unchanged)."""
    import torch

    ops = {2: lambda t: t.flip(-1), 3: lambda t: t.flip(-1, -2), 4: lambda t: t.flip(-2),
           5: lambda t: t.transpose(-1, -2), 6: lambda t: torch.rot90(t, -1, (-2, -1)),
           7: lambda t: torch.rot90(t, 1, (-2, -1)).flip(-2), 8: lambda t: torch.rot90(t, 1, (-2, -1))}
    return ops.get(int(orientation), lambda t: t)(x)


def orient_array(a: np.ndarray, orientation: int) -> np.ndarray:
    """EXIF orientation (1–8) on ``(H, W, C)`` numpy (as :func:`orient` on tensors)."""
    ops = {2: lambda t: t[:, ::-1], 3: lambda t: t[::-1, ::-1], 4: lambda t: t[::-1], 5: lambda t: t.transpose(1, 0, 2),
           6: lambda t: np.rot90(t, -1), 7: lambda t: np.rot90(t, 1)[::-1], 8: lambda t: np.rot90(t, 1)}
    return np.ascontiguousarray(ops.get(int(orientation), lambda t: t)(a))
