"""Small mirror-bordered filters shared by the demosaics (torch, any device and float dtype)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def mirror(x: torch.Tensor, top: int, bottom: int, left: int, right: int) -> torch.Tensor:
    """Mirror-pad ``(..., H, W)`` (``x[-1] = x[1]``: keeps the CFA phase, no wrap-around) by any
    amount per side, images smaller than the pad included (repeated reflection)."""
    h, w = x.shape[-2:]
    if max(top, bottom) < h and max(left, right) < w:
        return F.pad(x, (left, right, top, bottom), mode="reflect")

    def idx(n: int, before: int, after: int) -> torch.Tensor:
        i = torch.arange(-before, n + after, device=x.device).abs()
        period = max(2 * (n - 1), 1)
        i = i % period
        return torch.where(i >= n, period - i, i)

    return x[..., idx(h, top, bottom)[:, None], idx(w, left, right)[None, :]]


def mirror_pad(x: torch.Tensor, ph: int, pw: int) -> torch.Tensor:
    """:func:`mirror` by ``ph`` rows and ``pw`` columns on both sides."""
    return mirror(x, ph, ph, pw, pw)


def sparse_conv(x: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """True 2D convolution (kernel flipped, as scipy.ndimage.convolve) of ``(N, C, H, W)`` with
    mirror borders, as a sum of shifted slices over the kernel's non-zero taps (the kernels here
    are small and sparse: 3–10x faster than ``F.conv2d`` on one channel on CPU)."""
    k = torch.flip(k, (0, 1))
    kh, kw = k.shape
    h, w = x.shape[-2:]
    p = mirror_pad(x, kh // 2, kw // 2)
    out = None
    for i, row in enumerate(k.tolist()):
        for j, wt in enumerate(row):
            if wt == 0.0:
                continue
            term = p[..., i : i + h, j : j + w] * wt
            out = term if out is None else out + term
    return out if out is not None else torch.zeros_like(x)
