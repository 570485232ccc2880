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
convolution of the CFA planes (:func:`demosaic_planes`). Torch, device-generic.
"""

from __future__ import annotations

from functools import lru_cache

import torch
import torch.nn.functional as F

from rawfield.isp._filters import mirror
from rawfield.isp.cfa import channel_index_np

WARPS = ("demosaic", "planes")
"""``demosaic``: this module (accurate); ``planes``: each plane shifted on its own (HDR+, faster)."""


def displacement_field(disp: torch.Tensor, h: int, w: int, tile: int) -> torch.Tensor:
    """Tile displacements ``disp (ty, tx, 2)`` (plane px, one per ``tile``×``tile`` plane tile) →
    a per-plane-pixel field ``(2, h, w)`` (dy, dx), bilinear between tile centres, constant beyond them."""
    ty, tx = disp.shape[:2]
    d = disp.permute(2, 0, 1)[None].to(torch.float32)
    ys = ((torch.arange(h, device=disp.device, dtype=torch.float32) + 0.5) / tile - 0.5).clamp(0, ty - 1)
    xs = ((torch.arange(w, device=disp.device, dtype=torch.float32) + 0.5) / tile - 0.5).clamp(0, tx - 1)
    gy = ys / max(ty - 1, 1) * 2 - 1
    gx = xs / max(tx - 1, 1) * 2 - 1
    grid = torch.stack([gx[None, :].expand(h, w), gy[:, None].expand(h, w)], -1)[None]
    return F.grid_sample(d, grid, mode="bilinear", align_corners=True)[0]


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


def demosaic_planes(mosaic: torch.Tensor, cfa: str) -> torch.Tensor:
    """Malvar et al. 2004 of an even-sized ``mosaic (H, W)`` → ``(3, H, W)``, as one 4→12-channel
    3×3 convolution of its CFA planes (4× faster than the staged filters on CPU; the same values,
    mirror borders included)."""
    from rawfield.isp.merge.align import from_planes, to_planes

    p = to_planes(mirror(mosaic[None], 2, 2, 2, 2)[0])[None]  # (1, 4, h+2, w+2): one plane pixel of mirrored border
    out = F.conv2d(p, _malvar_kernel(cfa).to(p), padding=0)[0]  # (12, h, w)
    return from_planes(out.reshape(3, 4, *out.shape[-2:]))


def resample_planes(mosaic: torch.Tensor, field: torch.Tensor, cfa: str, *, deadzone: float = 0.1) -> torch.Tensor:
    """The alternate ``mosaic (H, W)`` (even size) read at the reference's CFA sites moved by ``field
    (2, H/2, W/2)`` (plane px) → its planes ``(4, H/2, W/2)``: demosaic, bicubic resampling of each
    site's own colour at ``site + 2·field``, borders replicated."""
    hh, ww = mosaic.shape[-2:]
    h, w = hh // 2, ww // 2
    rgb = demosaic_planes(mosaic[: 2 * h, : 2 * w], cfa)  # (3, H, W)
    whole = torch.round(field)
    frac = field - whole
    f = 2 * (whole + torch.where(frac.abs() < deadzone, torch.zeros_like(frac), frac))  # mosaic px
    chan = channel_index_np(cfa).reshape(-1)
    iy = torch.arange(h, device=mosaic.device, dtype=f.dtype)[:, None]
    ix = torch.arange(w, device=mosaic.device, dtype=f.dtype)[None, :]
    out = []
    for s in range(4):
        sy, sx = divmod(s, 2)
        y = 2 * iy + sy + f[0]
        x = 2 * ix + sx + f[1]
        grid = torch.stack([x / (2 * w - 1) * 2 - 1, y / (2 * h - 1) * 2 - 1], -1)[None]
        img = rgb[int(chan[s])][None, None]
        out.append(F.grid_sample(img, grid.to(img.dtype), mode="bicubic", padding_mode="border",
                                 align_corners=True)[0, 0])
    return torch.stack(out)
