"""Colour filter arrays: names, masks, mosaicking.

Convention: a CFA name is the top-left 2x2 read row by row (``"RGGB"`` means R at (0,0), G at (0,1)
and (1,0), B at (1,1)); rawpy and colour-demosaicing agree. OpenCV's ``BayerBG`` is our ``"RGGB"``.
Mosaics are ``(..., 1, H, W)``. The names and the numpy helpers import no torch (the fused develop
path runs without it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rawfield.errors import InvalidInputError

if TYPE_CHECKING:
    import torch

BAYER_PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")
_INDEX = {"R": 0, "G": 1, "B": 2}


def check_cfa(cfa: str) -> str:
    """Return the canonical upper-case name, or raise listing the valid ones."""
    name = str(cfa).upper()
    if name not in BAYER_PATTERNS:
        raise InvalidInputError(f"unknown Bayer pattern {cfa!r}", hint=f"use one of {', '.join(BAYER_PATTERNS)}")
    return name


def channel_index_np(cfa: str) -> np.ndarray:
    """``(2, 2)`` int64 array of colour indices (R=0, G=1, B=2) of the 2x2 tile."""
    name = check_cfa(cfa)
    return np.array([[_INDEX[name[0]], _INDEX[name[1]]], [_INDEX[name[2]], _INDEX[name[3]]]], dtype=np.int64)


def channel_index(cfa: str) -> torch.Tensor:
    """``(2, 2)`` long tensor of colour indices (R=0, G=1, B=2) of the 2x2 tile."""
    import torch

    return torch.from_numpy(channel_index_np(cfa))


def cfa_masks(cfa: str, height: int, width: int, device=None, dtype=None) -> torch.Tensor:
    """``(3, H, W)`` 0/1 masks of the R, G and B sites (``dtype`` default float32)."""
    import torch

    dtype = dtype or torch.float32
    idx = channel_index(cfa).to(device)
    tile = torch.zeros(3, 2, 2, dtype=dtype, device=device)
    tile.scatter_(0, idx[None], 1.0)
    reps = ((height + 1) // 2, (width + 1) // 2)
    return tile.repeat(1, *reps)[:, :height, :width]


def mosaic(rgb: torch.Tensor, cfa: str) -> torch.Tensor:
    """Sample an RGB image ``(..., 3, H, W)`` through a Bayer CFA → ``(..., 1, H, W)``."""
    if rgb.ndim < 3 or rgb.shape[-3] != 3:
        raise InvalidInputError(f"mosaic: expected (..., 3, H, W), got {tuple(rgb.shape)}")
    m = cfa_masks(cfa, rgb.shape[-2], rgb.shape[-1], rgb.device, rgb.dtype)
    return (rgb * m).sum(dim=-3, keepdim=True)


def tile_pattern(values, height: int, width: int):
    """Tile a ``(..., ph, pw)`` repeat pattern (e.g. 2x2 black levels; a tensor or a numpy array)
    to ``(..., H, W)`` of the same kind."""
    ph, pw = values.shape[-2:]
    reps = (1,) * (values.ndim - 2) + (-(-height // ph), -(-width // pw))
    tiled = np.tile(values, reps) if isinstance(values, np.ndarray) else values.repeat(*reps)
    return tiled[..., :height, :width]
