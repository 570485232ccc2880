"""Quantised 1D tone/encoding LUTs shared by the fused kernels."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

from rawfield.isp.encode import encode
from rawfield.isp.tonemap import tonemap

FAST_TONEMAPS = ("none", "hable", "aces_narkowicz2015")
"""Tone curves the fused kernels apply per channel through the LUT (others run the staged pipeline)."""


@lru_cache(maxsize=16)
def tone_lut(tonemap_name: str, encoding: str, bits: int) -> tuple[np.ndarray, float]:
    """Quantised 1D LUT of ``quantise(encode(tonemap(v)))`` sampled on ``[0, lut_max]`` (nearest entry):
    2^16 entries on [0, 1] without a tone curve, 2^18 on [0, 64] with one. Returns (lut, lut_max)."""
    lut_max, size = (1.0, 1 << 16) if tonemap_name == "none" else (64.0, 1 << 18)
    v = torch.linspace(0.0, lut_max, size, dtype=torch.float64)
    x = v.reshape(1, 1, -1).expand(3, 1, -1)
    y = x.clamp(0, 1) if tonemap_name == "none" else tonemap(x, tonemap_name)
    q = torch.round(encode(y, encoding)[0, 0].clamp(0, 1) * (2**bits - 1))
    return q.numpy().astype(np.uint8 if bits == 8 else np.uint16), lut_max
