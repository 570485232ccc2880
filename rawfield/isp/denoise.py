"""Single-frame raw denoising: BM3D on the variance-stabilised Bayer planes (the ``denoise`` extra).

Dabov, Foi, Katkovnik & Egiazarian 2007, "Image denoising by sparse 3-D transform-domain
collaborative filtering" (IEEE TIP 16(8)), through the ``bm3d`` package (Mäkinen, Azzari & Foi
2020), applied as Mäkitalo & Foi 2013 ("Optimal inversion of the generalized Anscombe
transformation for Poisson-Gaussian noise", IEEE TIP 22(1)) prescribe for Poisson–Gaussian raw
data: split the mosaic into its four 2×2 planes, stabilise each with the generalised Anscombe
transform of its own (shot, read) noise (:func:`rawfield.isp.noise.anscombe`; unit variance after),
denoise with σ = 1, and return through the exact unbiased inverse
(:func:`rawfield.isp.noise.inverse_anscombe`). The one-frame alternative to burst merging
(:mod:`rawfield.isp.merge`) and to a radiance field; priced in ``rawfield bench``.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from rawfield.errors import InvalidInputError, missing_extra
from rawfield.isp._filters import mirror
from rawfield.isp._util import check_image
from rawfield.isp.cfa import check_cfa
from rawfield.isp.noise import NoiseModel, anscombe, inverse_anscombe

_CHANNEL = {"R": 0, "G": 1, "B": 2}


def _bm3d():
    try:
        import bm3d
    except ImportError:
        raise missing_extra("BM3D denoising", "denoise", "bm3d") from None
    return bm3d


def denoise_bm3d(mosaic: torch.Tensor, cfa: str, noise: NoiseModel, *, profile: str = "np") -> torch.Tensor:
    """BM3D of a linear Bayer mosaic under the Poisson–Gaussian ``noise`` (see the module doc).

    Args:
        mosaic: ``(..., 1, H, W)`` linear, black-subtracted, normalised (the units of ``noise``:
            ``var(y | x) = shot·x + read`` per CFA colour); at least 16×16. Negative samples are fine.
        cfa: the Bayer order (selects each plane's noise parameters).
        noise: the frame's noise — from the DNG NoiseProfile, a calibration profile, or estimated
            (:func:`rawfield.calibration.noise.fit_frames`). Only shot and read terms are used.
        profile: the ``bm3d`` package's parameter profile (``"np"`` normal, ``"refilter"``, ...).
    Returns:
        The denoised mosaic, same shape, dtype and device (computed on the CPU by ``bm3d``; not
        differentiable).
    Raises:
        MissingExtraError: ``bm3d`` is not installed (``pip install 'rawfield[denoise]'``).
    """
    check_image(mosaic, "denoise", channels=1)
    check_cfa(cfa)
    h, w = mosaic.shape[-2:]
    if h < 16 or w < 16:
        raise InvalidInputError(f"denoise: the mosaic must be at least 16×16 px, got {h}×{w}")
    bm3d = _bm3d()
    flat = mosaic.detach().reshape(-1, 1, h, w).to("cpu", torch.float64)
    flat = mirror(flat, 0, h % 2, 0, w % 2)[:, 0]  # odd sides: one mirrored row/column (keeps the phase)
    out = flat.clone()
    for i in range(2):
        for j in range(2):
            c = _CHANNEL[cfa[2 * i + j]]
            gain, sigma = max(noise.shot[c], 1e-12), math.sqrt(noise.read[c])
            for n in range(flat.shape[0]):
                plane = flat[n, i::2, j::2]
                z = anscombe(plane, gain, sigma).numpy()
                d = bm3d.bm3d(z, sigma_psd=1.0, profile=profile)
                out[n, i::2, j::2] = inverse_anscombe(torch.from_numpy(np.asarray(d, np.float64)), gain, sigma)
    return out[:, :h, :w].reshape(mosaic.shape).to(mosaic.device, mosaic.dtype)
