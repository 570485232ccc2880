"""Quantised 1D tone/encoding LUTs shared by the fused kernels, cached on disk.

A LUT is computed once with the staged torch functions (:func:`rawfield.isp.tonemap.tonemap`,
:func:`rawfield.isp.encode.encode`) so the fused path equals the staged one, then stored under
:func:`cache_dir` keyed by a hash of the code that makes it; later processes load it with numpy and
never import torch.
"""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

FAST_TONEMAPS = ("none", "hable", "aces_narkowicz2015", "shoulder")
"""Tone curves the fused kernels apply per channel through the LUT (others run the staged pipeline)."""


def cache_dir() -> Path:
    """``$RAWFIELD_CACHE``, else ``$XDG_CACHE_HOME/rawfield``, else ``~/.cache/rawfield``."""
    if os.environ.get("RAWFIELD_CACHE"):
        return Path(os.environ["RAWFIELD_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rawfield"


@lru_cache(maxsize=1)
def _code_hash() -> str:
    here = Path(__file__).resolve()
    isp = here.parents[1]
    h = hashlib.sha256()
    for f in (here, isp / "tonemap.py", isp / "encode.py"):
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _compute(tonemap_name: str, encoding: str, bits: int, lut_max: float, size: int, kw: dict) -> np.ndarray:
    import torch

    from rawfield.isp.encode import encode
    from rawfield.isp.tonemap import tonemap

    v = torch.linspace(0.0, lut_max, size, dtype=torch.float64)
    x = v.reshape(1, 1, -1).expand(3, 1, -1)
    y = x.clamp(0, 1) if tonemap_name == "none" else tonemap(x, tonemap_name, **kw)
    q = torch.round(encode(y, encoding)[0, 0].clamp(0, 1) * (2**bits - 1))
    return q.numpy().astype(np.uint8 if bits == 8 else np.uint16)


@lru_cache(maxsize=16)
def tone_lut(tonemap_name: str, encoding: str, bits: int, white: float | None = None) -> tuple[np.ndarray, float]:
    """Quantised 1D LUT of ``quantise(encode(tonemap(v)))`` sampled on ``[0, lut_max]`` (nearest entry):
    2^16 entries on [0, 1] without a tone curve, 2^18 on [0, 64] with one (``[0, white]`` for a
    ``shoulder`` with ``white`` > 64). Returns (lut, lut_max)."""
    lut_max, size = (1.0, 1 << 16) if tonemap_name == "none" else (64.0, 1 << 18)
    kw = {}
    if tonemap_name == "shoulder":
        kw = {"white": float(white or 1.0)}
        lut_max = max(lut_max, kw["white"])
    tag = f"-w{kw['white']:.6g}" if kw else ""
    path = cache_dir() / f"lut-{tonemap_name}{tag}-{encoding}-{bits}-{_code_hash()}.npy"
    try:
        return np.load(path), lut_max
    except (OSError, ValueError):
        pass
    lut = _compute(tonemap_name, encoding, bits, lut_max, size, kw)
    try:
        from rawfield._fs import atomic_path

        with atomic_path(path, ".npy") as tmp, open(tmp, "wb") as f:
            np.save(f, lut)
    except OSError:  # a read-only cache is only slower
        pass
    return lut, lut_max
