"""Image-quality metrics, one copy for tests, benchmarks and the CLI.

Images are float tensors or arrays ``(..., C, H, W)`` (channels first, as everywhere in rawfield);
values are in ``[0, peak]`` (display-referred) unless a function says otherwise.

- :func:`psnr`: ``10·log10(peak² / MSE)`` over every element (dB; ``inf`` for equal images).
- :func:`cpsnr`: the colour PSNR of the demosaicing literature (one MSE over all three channels,
  after clipping to ``[0, 1]`` and cropping ``border`` pixels; Kodak/McMaster convention).
- :func:`srgb8_psnr`: PSNR of the 8-bit sRGB encodings of two *linear* images (what a viewer sees).
- :func:`align_affine`: multinerf's per-channel affine fit of an estimate on the truth, inverted (the
  protocol for raw and dark inputs: a field's global gain and offset are not scored, its noise is);
  :func:`affine_srgb8_psnr` scores an aligned linear estimate as :func:`srgb8_psnr` does.
- :func:`ssim`: structural similarity (Wang et al. 2004), Gaussian window σ = 1.5, through kornia.
- :func:`delta_e2000`: CIEDE2000 colour difference of XYZ under a white (Sharma et al. 2005), colour-science.
"""

from __future__ import annotations

import math

import numpy as np
import torch


def _as_tensor(x) -> torch.Tensor:
    return x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x))


def psnr(pred, target, peak: float = 1.0) -> float:
    """PSNR in dB between ``pred`` and ``target`` (same shape, any layout)."""
    p, t = _as_tensor(pred).double(), _as_tensor(target).double()
    mse = float(((p - t) ** 2).mean())
    return float("inf") if mse == 0 else 10.0 * math.log10(peak**2 / mse)


def cpsnr(pred, target, border: int = 10, *, channels_last: bool = False) -> float:
    """Colour PSNR (dB) of ``(..., 3, H, W)`` images in ``[0, 1]`` (``(H, W, 3)`` numpy with
    ``channels_last``): ``pred`` clipped to ``[0, 1]``, ``border`` pixels cropped on each side, one
    MSE over the three channels."""
    p, t = _as_tensor(pred).double().clamp(0, 1), _as_tensor(target).double()
    if channels_last:
        p, t = p.movedim(-1, -3), t.movedim(-1, -3)
    if border:
        p, t = p[..., border:-border, border:-border], t[..., border:-border, border:-border]
    return psnr(p, t)


def quantise_srgb8(linear: torch.Tensor) -> torch.Tensor:
    """Linear ``(..., 3, H, W)`` → sRGB-encoded, rounded to 8 bits, back in ``[0, 1]`` floats."""
    from rawfield.isp.encode import encode

    return torch.round(encode(linear.clamp(0, 1), "srgb").clamp(0, 1) * 255) / 255


def srgb8_psnr(pred: torch.Tensor, target: torch.Tensor) -> float:
    """PSNR (dB) of the 8-bit sRGB encodings of linear ``(..., 3, H, W)`` images (clipped at 1)."""
    return psnr(quantise_srgb8(pred), quantise_srgb8(target))


def align_affine(est: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """multinerf's direction: per channel fit ``est ≈ a·gt + b`` (least squares over the pixels of
    ``(3, H, W)``) and return ``(est − b) / a``: the estimate's gain and offset removed, its noise
    kept (a regression of ``gt`` on ``est`` would shrink pure noise toward the mean of ``gt``)."""
    e, g = est.reshape(3, -1).double(), gt.reshape(3, -1).double()
    out = torch.empty_like(e)
    for k in range(3):
        gc, ec = g[k] - g[k].mean(), e[k] - e[k].mean()
        a = float((gc * ec).sum() / (gc * gc).sum().clamp_min(1e-20))
        a = a if abs(a) > 1e-8 else 1e-8
        out[k] = (e[k] - (e[k].mean() - a * g[k].mean())) / a
    return out.reshape(est.shape).float()


def affine_srgb8_psnr(pred: torch.Tensor, target: torch.Tensor) -> float:
    """:func:`srgb8_psnr` of linear ``(3, H, W)`` images after :func:`align_affine` of ``pred`` on ``target``."""
    return srgb8_psnr(align_affine(pred, target), target)


def ssim(pred: torch.Tensor, target: torch.Tensor, window: int = 11, peak: float = 1.0) -> float:
    """Mean SSIM (Wang et al. 2004) of ``(..., C, H, W)`` images, Gaussian window of ``window`` px
    (σ 1.5), via :func:`kornia.metrics.ssim`."""
    import kornia

    p, t = _as_tensor(pred).float(), _as_tensor(target).float()
    p, t = p.reshape(-1, *p.shape[-3:]), t.reshape(-1, *t.shape[-3:])
    return float(kornia.metrics.ssim(p, t, window, max_val=peak).mean())


def delta_e2000(xyz_a, xyz_b, white_xyz) -> np.ndarray:
    """CIEDE2000 (Sharma et al. 2005) between XYZ arrays ``(..., 3)`` seen under ``white_xyz``
    (both converted to CIE L*a*b* relative to that white), via colour-science."""
    from rawfield import _lazy

    colour = _lazy.colour()
    wxy = colour.XYZ_to_xy(np.asarray(white_xyz))
    lab_a, lab_b = colour.XYZ_to_Lab(np.asarray(xyz_a), wxy), colour.XYZ_to_Lab(np.asarray(xyz_b), wxy)
    return np.asarray(colour.delta_E(lab_a, lab_b, method="CIE 2000"))
