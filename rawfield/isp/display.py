"""Display rendering through OpenColorIO views (built-in ``ocio://studio-config-latest``).

A view (e.g. ``"ACES 2.0 - SDR 100 nits (Rec.709)"`` on ``"sRGB - Display"``) maps scene-linear
working-space RGB ``(H, W, 3)`` to display-encoded values in [0, 1]. OCIO's CPU path is slow
(hundreds of ms/MP for ACES 2.0 on a laptop CPU), so two ways are offered:

- ``exact``: OCIO's CPU processor, run over row tiles in threads (OCIO releases the GIL);
- baked (default): the view sampled once on a 65³ lattice over a log2 shaper
  (``2^-12 … 2^8`` scene-linear) and applied by a trilinear 3D-LUT numba kernel. Pixels with a
  negative (out-of-gamut) component, which a log shaper cannot represent, go through the exact
  processor instead (usually a small fraction). Error and speed against the exact path are
  measured by ``benchmarks/develop_bench.py`` and checked by the tests.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numpy as np
from numba import njit, prange

from rawfield.errors import unknown_method
from rawfield.isp.kernels import keep_torch_threads

keep_torch_threads()  # numba's pool must not reset torch's thread count (rawfield.isp.kernels)

OCIO_CONFIG = "ocio://studio-config-latest"
DEFAULT_DISPLAY = "sRGB - Display"
OCIO_SPACES = {"srgb": "Linear Rec.709 (sRGB)", "rec709": "Linear Rec.709 (sRGB)", "rec2020": "Linear Rec.2020",
               "display-p3": "Linear P3-D65", "acescg": "ACEScg"}
LUT_SIZE, SHAPER_LO, SHAPER_HI = 65, -12.0, 8.0


@lru_cache(maxsize=1)
def _config():
    import PyOpenColorIO as ocio

    return ocio.Config.CreateFromFile(OCIO_CONFIG)


def list_views(display: str = DEFAULT_DISPLAY) -> list[str]:
    """View names of ``display`` in the built-in studio config."""
    cfg = _config()
    if display not in list(cfg.getDisplays()):
        raise unknown_method("OCIO display", display, list(cfg.getDisplays()))
    return list(cfg.getViews(display))


@lru_cache(maxsize=16)
def _processor(view: str, display: str, space: str):
    import PyOpenColorIO as ocio

    if space not in OCIO_SPACES:
        raise unknown_method("working space for OCIO", space, list(OCIO_SPACES))
    if view not in list_views(display):
        raise unknown_method("OCIO view", view, list_views(display))
    t = ocio.DisplayViewTransform(src=OCIO_SPACES[space], display=display, view=view)
    return _config().getProcessor(t).getDefaultCPUProcessor()


def apply_view_exact(img: np.ndarray, view: str, display: str = DEFAULT_DISPLAY, space: str = "srgb",
                     threads: int = 2) -> np.ndarray:
    """OCIO's own CPU processor on ``img (H, W, 3)`` float32 (a copy), in ``threads`` row tiles."""
    proc = _processor(view, display, space)
    out = np.array(img, dtype=np.float32, order="C", copy=True)
    tiles = np.array_split(out, max(1, min(threads, out.shape[0])), axis=0)
    if len(tiles) == 1:
        proc.applyRGB(out)
        return out
    with ThreadPoolExecutor(len(tiles)) as ex:
        list(ex.map(proc.applyRGB, tiles))  # each tile is a view into ``out``
    return out


def _shaper_inverse(s: np.ndarray) -> np.ndarray:
    return np.exp2(SHAPER_LO + s * (SHAPER_HI - SHAPER_LO))


@lru_cache(maxsize=16)
def baked_view(view: str, display: str = DEFAULT_DISPLAY, space: str = "srgb", size: int = LUT_SIZE) -> np.ndarray:
    """``(size, size, size, 3)`` float32 3D LUT of the view on the log2 shaper lattice, indexed [r, g, b]."""
    axis = _shaper_inverse(np.linspace(0.0, 1.0, size)).astype(np.float32)
    r, g, b = np.meshgrid(axis, axis, axis, indexing="ij")
    lattice = np.stack([r, g, b], -1).reshape(size * size, size, 3)
    return apply_view_exact(lattice, view, display, space).reshape(size, size, size, 3)


def apply_view(img: np.ndarray, view: str, display: str = DEFAULT_DISPLAY, space: str = "srgb", *,
               bits: int = 8, exact: bool = False) -> np.ndarray:
    """Render scene-linear ``img (H, W, 3)`` through an OCIO view → uint8/uint16 (``bits`` 8/16) or
    float32 display values (``bits`` 32)."""

    if exact:
        out = apply_view_exact(img, view, display, space)
        if bits == 32:
            return out
        return np.round(np.clip(out, 0, 1) * (2**bits - 1)).astype(np.uint8 if bits == 8 else np.uint16)
    lut = baked_view(view, display, space)
    top = 0.0 if bits == 32 else float(2**bits - 1)
    img = np.ascontiguousarray(img, dtype=np.float32)
    out = np.empty(img.shape, {8: np.uint8, 16: np.uint16, 32: np.float32}[bits])
    apply_lut3d(img, lut, SHAPER_LO, SHAPER_HI, top, out)
    negative = (img < 0).any(axis=-1)
    if negative.any():  # out of gamut: OCIO itself
        out[negative] = apply_view(img[negative][None], view, display, space, bits=bits, exact=True)[0]
    return out


@njit(parallel=True, nogil=True, cache=True)
def apply_lut3d(img, lut, lo, hi, top, out):
    """Trilinear 3D LUT on a log2 shaper: ``s = (log2(max(v, 2^lo)) - lo) / (hi - lo)`` per channel.

    ``img (H, W, 3)`` float32 linear; ``lut (N, N, N, 3)`` indexed [r, g, b]; writes ``out`` quantised to
    ``top`` (255 or 65535), or unquantised when ``top == 0`` (float output)."""
    h, w, _ = img.shape
    n = lut.shape[0] - 1
    floor = 2.0**lo
    for y in prange(h):
        for x in range(w):
            idx = np.empty(3, np.int64)
            frac = np.empty(3, np.float32)
            for c in range(3):
                s = (np.log2(max(img[y, x, c], floor)) - lo) / (hi - lo)
                t = min(max(s, 0.0), 1.0) * n
                i = min(int(t), n - 1)
                idx[c] = i
                frac[c] = t - i
            for k in range(3):
                acc = 0.0
                for dr in range(2):
                    wr = frac[0] if dr else 1.0 - frac[0]
                    for dg in range(2):
                        wg = frac[1] if dg else 1.0 - frac[1]
                        for db in range(2):
                            wb = frac[2] if db else 1.0 - frac[2]
                            acc += wr * wg * wb * lut[idx[0] + dr, idx[1] + dg, idx[2] + db, k]
                if top > 0:
                    out[y, x, k] = min(max(acc * top + 0.5, 0.0), top)
                else:
                    out[y, x, k] = acc
