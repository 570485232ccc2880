"""Moving an alternate frame onto the reference's CFA sites through a demosaic (full-resolution
resampling), the accurate alternative to shifting each Bayer plane on its own.

Each CFA plane samples the scene every two pixels, so a plane is aliased wherever the image has detail
above a quarter of the sampling rate; shifting a plane by a fraction of *its* pixel (HDR+'s merge,
:func:`.hdrplus.warp_planes`) cannot predict the reference's samples there. Measured on Kodak
image 1 (noise-free frames under 2 px of handheld shake, moved by their true motion): plane shifts
reach 28–33 dB against the reference capture, while demosaicing the frame (Malvar et al. 2004,
linear and cheap), resampling it at full resolution (bicubic) and re-mosaicing it on the reference's
sites reaches 34–37 dB — the inter-channel correlation the demosaic uses restores much of what each
plane aliases (the true full-resolution image, resampled the same way, would reach 39–45 dB).

:func:`displacement_field` turns the tile displacements of :func:`.align.align_tiles` into a smooth
per-pixel field (bilinear between tile centres: a roll of the camera is a smooth field, not a
staircase); :func:`resample_planes` samples each CFA site only in its own colour, so the bicubic
resampling costs one channel per pixel. Sub-pixel parts under ``deadzone`` plane pixels are dropped
(alignment noise on a still frame), so a still frame comes back exactly. The demosaic runs as one
convolution of the CFA planes (:func:`demosaic_planes`); on the CPU the resampling is a numba kernel
(:mod:`rawfield.isp.kernels.resample`; the whole resampling 1.8× faster than with ``grid_sample``),
elsewhere torch (device-generic).
"""

from __future__ import annotations

import sys
from functools import lru_cache

import numpy as np
import torch
import torch.nn.functional as F

from rawfield.isp._filters import mirror
from rawfield.isp.cfa import channel_index_np
from rawfield.isp.merge.align import from_planes, to_planes

JIT_PIXELS = 50_000_000
"""Mosaic pixels (all alternates) above which a process that has not loaded numba loads it for the
resampling: its start-up (0.6–1.4 s) is then repaid (the kernel saves ~20 ms per MP per frame against
grid_sample on 2 CPU threads)."""

WARPS = ("demosaic", "planes")
"""``demosaic``: this module (accurate); ``planes``: each plane shifted on its own (HDR+, faster)."""


def displacement_field(disp: torch.Tensor, h: int, w: int, tile: int) -> torch.Tensor:
    """Tile displacements ``disp ([M,] ty, tx, 2)`` (plane px, one per ``tile``×``tile`` plane tile) →
    a per-plane-pixel field ``([M,] 2, h, w)`` (dy, dx), bilinear between tile centres, constant beyond them."""
    single = disp.ndim == 3
    d = (disp[None] if single else disp).permute(0, 3, 1, 2).to(torch.float32)
    ty, tx = d.shape[-2:]
    ys = ((torch.arange(h, device=disp.device, dtype=torch.float32) + 0.5) / tile - 0.5).clamp(0, ty - 1)
    xs = ((torch.arange(w, device=disp.device, dtype=torch.float32) + 0.5) / tile - 0.5).clamp(0, tx - 1)
    gy = ys / max(ty - 1, 1) * 2 - 1
    gx = xs / max(tx - 1, 1) * 2 - 1
    grid = torch.stack([gx[None, :].expand(h, w), gy[:, None].expand(h, w)], -1)[None].expand(d.shape[0], h, w, 2)
    out = F.grid_sample(d, grid, mode="bilinear", align_corners=True)
    return out[0] if single else out


@lru_cache(maxsize=8)
def _malvar_kernel(cfa: str) -> torch.Tensor:
    """Malvar 2004 as one convolution of the CFA planes: ``(12, 4, 3, 3)`` weights mapping the four
    site planes to colour × site planes (it is linear and shift-invariant per CFA phase), read off
    :func:`rawfield.isp.demosaic.malvar2004`'s impulse responses."""
    from rawfield.isp.demosaic import malvar2004

    with torch.device("cpu"):  # a cached constant: built on the CPU whatever the default device, moved per call
        k = torch.zeros(12, 4, 3, 3, dtype=torch.float64)
        i0 = j0 = 4
        for src in range(4):
            m = torch.zeros(1, 1, 20, 20, dtype=torch.float64)
            m[0, 0, 2 * i0 + src // 2, 2 * j0 + src % 2] = 1.0
            rgb = malvar2004(m, cfa)[0]
            for c in range(3):
                for s in range(4):
                    sy, sx = divmod(s, 2)
                    for a in range(3):
                        for b in range(3):
                            k[c * 4 + s, src, a, b] = rgb[c, 2 * (i0 - (a - 1)) + sy, 2 * (j0 - (b - 1)) + sx]
    return k


def _site_planes(mosaic: torch.Tensor, cfa: str) -> torch.Tensor:
    """Malvar 2004 of even-sized mosaics ``(M, H, W)`` as its 12 site planes ``(M, 12, H/2, W/2)``
    (plane ``4c + site``: colour ``c`` at that CFA site), one 4→12-channel 3×3 convolution."""
    p = to_planes(mirror(mosaic, 2, 2, 2, 2))  # (M, 4, h+2, w+2): one plane pixel of mirrored border
    return F.conv2d(p, _malvar_kernel(cfa).to(p), padding=0)


def demosaic_planes(mosaic: torch.Tensor, cfa: str) -> torch.Tensor:
    """Malvar et al. 2004 of an even-sized ``mosaic ([M,] H, W)`` → ``([M,] 3, H, W)``, as one
    4→12-channel 3×3 convolution of its CFA planes (4× faster than the staged filters on CPU; the same
    values, mirror borders included)."""
    single = mosaic.ndim == 2
    out = _site_planes(mosaic[None] if single else mosaic, cfa)  # (M, 12, h, w)
    rgb = from_planes(out.reshape(out.shape[0], 3, 4, *out.shape[-2:]))
    return rgb[0] if single else rgb


def use_kernel(mosaic: torch.Tensor, field: torch.Tensor, pixels: int) -> bool:
    """Whether :func:`resample_planes` takes the numba kernel for ``pixels`` mosaic pixels in all: on the
    CPU, float32, no gradients wanted, and numba already loaded or more than :data:`JIT_PIXELS`."""
    return (mosaic.device.type == "cpu" and mosaic.dtype == torch.float32
            and not (mosaic.requires_grad or field.requires_grad)
            and ("numba" in sys.modules or pixels > JIT_PIXELS))


def resample_planes(mosaic: torch.Tensor, field: torch.Tensor, cfa: str, *, deadzone: float = 0.1,
                    jit: bool | None = None) -> torch.Tensor:
    """The alternate ``mosaic ([M,] H, W)`` (even size) read at the reference's CFA sites moved by ``field
    ([M,] 2, H/2, W/2)`` (plane px) → its planes ``([M,] 4, H/2, W/2)``: demosaic, bicubic resampling of
    each site's own colour at ``site + 2·field``, borders replicated. ``jit``: the numba kernel
    (:mod:`rawfield.isp.kernels.resample`; the default on the CPU for float32 inputs without gradients
    once numba is loaded or above :data:`JIT_PIXELS`) or torch's ``grid_sample`` (any device,
    differentiable; the same values to float rounding)."""
    single = mosaic.ndim == 2
    mos, fld = (mosaic[None], field[None]) if single else (mosaic, field)
    hh, ww = mos.shape[-2:]
    h, w = hh // 2, ww // 2
    dev, dt = mos.device, fld.dtype
    chan = [int(c) for c in channel_index_np(cfa).reshape(-1)]
    if jit is None:
        jit = use_kernel(mos, fld, mos.numel())
    if jit:  # the numba kernel (module doc of rawfield.isp.kernels.resample)
        from rawfield.isp.kernels.resample import bicubic_sites

        res = torch.empty(mos.shape[0], 4, h, w, dtype=torch.float32, device=dev)
        ch = np.asarray(chan, dtype=np.int64)
        for m in range(mos.shape[0]):  # frame by frame: the working set stays in cache
            sites = _site_planes(mos[m : m + 1, : 2 * h, : 2 * w].float(), cfa)  # (1, 12, h, w)
            bicubic_sites(sites.contiguous().numpy(), fld[m : m + 1].float().contiguous().numpy(), ch,
                          float(deadzone), res[m : m + 1].numpy())
        res = res.to(mos.dtype)
        return res[0] if single else res
    out = []
    for m in range(mos.shape[0]):  # frame by frame: the working set stays in cache
        sites = _site_planes(mos[m : m + 1, : 2 * h, : 2 * w], cfa)  # (1, 12, h, w)
        if m == 0:  # each site's own position in grid_sample's [-1, 1] coordinates, (4, h, w, 2) (x, y); a
            # plane pixel of motion is 4/(2w − 1) there
            sy = torch.tensor([0, 0, 1, 1], device=dev, dtype=dt)
            sx = torch.tensor([0, 1, 0, 1], device=dev, dtype=dt)
            gx = (2 * torch.arange(w, device=dev, dtype=dt)[None, :] + sx[:, None]) * (2 / (2 * w - 1)) - 1
            gy = (2 * torch.arange(h, device=dev, dtype=dt)[None, :] + sy[:, None]) * (2 / (2 * h - 1)) - 1
            base = torch.stack([gx[:, None, :].expand(4, h, w), gy[:, :, None].expand(4, h, w)], -1)
            scale = torch.tensor([4 / (2 * w - 1), 4 / (2 * h - 1)], device=dev, dtype=dt)
        whole = torch.round(fld[m])
        f = torch.where((fld[m] - whole).abs() < deadzone, whole, fld[m])  # (2, h, w) (dy, dx), dead zone dropped
        grid = base + (f.flip(0).permute(1, 2, 0) * scale)[None]  # (4, h, w, 2)
        rgb = from_planes(sites[0].reshape(3, 4, h, w))  # (3, H, W)
        img = rgb[chan][:, None]  # (4, 1, H, W): each site reads its own colour
        out.append(F.grid_sample(img, grid.to(img.dtype), mode="bicubic", padding_mode="border",
                                 align_corners=True)[:, 0])
    res = torch.stack(out)
    return res[0] if single else res
