"""Handheld multi-frame super-resolution: the Bayer samples of a burst accumulated straight into linear
RGB at ``scale`` × the sensor's resolution (Wronski et al. 2019, "Handheld Multi-Frame
Super-Resolution", the Pixel's Super Res Zoom). No demosaic: hand shake puts each frame's red, green
and blue samples at other sub-pixel positions of the scene, so together they sample every colour more
densely than one mosaic does, and detail above a Bayer plane's Nyquist (aliased differently in each
frame) comes back.

Per frame (the reference included):

1. **Motion**: the tile alignment of :mod:`.align` (coarse to fine, Lucas–Kanade, regularised), as a
   smooth per-pixel field (:func:`.warp.displacement_field`); a sample at ``a`` in an alternate sits at
   ``a − d(a)`` in the reference.
2. **Robustness** (§5): the alternate resampled onto the reference's sites (:mod:`.warp`) is compared
   with it by local statistics (:func:`rawfield.isp.merge.match_weight`): where it does not match
   (motion, occlusion, failed alignment) its samples get weight 0 and the reference alone fills in.
3. **Kernels** (§4): from the structure tensor of the reference's grey image (2×2 sites), an anisotropic
   Gaussian per location — long along an edge and narrow across it where the image has structure
   (``λ₁ ≫ λ₂``), wide and round where it is flat under the noise (denoising).
4. **Accumulation** (§3): every sample adds ``w · R · value`` and ``w · R`` to its colour's two
   accumulators at the output pixels within ``scale`` px of it; RGB = numerator / denominator. Where a
   colour got (almost) no weight (one frame, a ghost region) a wide isotropic kernel accumulated alongside
   fills in.

Input: frames ``(N, H, W)`` normalised Bayer mosaics (0 = black, 1 = white); output: linear camera RGB
``(3, s·H, s·W)`` on the reference's grid (pixel centres ``(i + ½)/s − ½``), not white balanced.
Torch, device-generic; differentiable in the frames (accumulation and weights), not in the alignment
(an arg-min) — gradients flow through values and robustness, with the motion held fixed.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from rawfield.isp.cfa import channel_index_np

DETAIL = 0.2
"""Kernel standard deviation (input px) on structure, before stretching along the edge / shrinking across.
The kernel constants were chosen on 8-frame ISO 100 bursts of kodim10/13/20 (not the bench's kodim01–04)."""
DENOISE = 0.5
"""Kernel standard deviation (input px) where the reference is flat under its noise."""
STRETCH, SHRINK = 1.0, 1.25
"""At full anisotropy the kernel is ``DETAIL·(1 + STRETCH)`` along an edge and ``DETAIL/SHRINK`` across it."""
FILL = 1e-3
"""Weight of the wide isotropic accumulation that fills colours the kernels missed."""
FILL_SIGMA = 1.5
"""Its standard deviation (input px)."""
TEXTURE = 1.0
"""Robustness tolerance for structure (:func:`rawfield.isp.merge.match_weight`'s κ): an aliased burst's
resampled alternates differ from the reference by more than noise wherever there is detail."""
STRIP = 128
"""Reference rows accumulated at a time (the output is built strip by strip: bounded memory)."""
CHUNK = 1 << 20
"""Samples scattered at a time (bounded memory: a few × 100 MB on a 24 MP frame)."""


def _kernels(grey: torch.Tensor, noise_var: torch.Tensor) -> torch.Tensor:
    """Inverse covariances ``(3, h, w)`` (``a, b, c`` of ``[[a, b], [b, c]]``, (y, x), per input px²) of the
    accumulation kernel at each 2×2 site of the reference's grey image ``grey (h, w)``; ``noise_var`` the
    grey image's noise variance per site ``(h, w)``."""
    g = F.pad(grey[None, None], (1, 1, 1, 1), mode="replicate")[0, 0]
    gy = (g[2:, 1:-1] - g[:-2, 1:-1]) / 4  # per input px: a site is 2 px
    gx = (g[1:-1, 2:] - g[1:-1, :-2]) / 4
    box = lambda x: F.avg_pool2d(F.pad(x[None, None], (1, 1, 1, 1), mode="replicate"), 3, 1)[0, 0]  # noqa: E731
    syy, sxx, sxy = box(gy * gy), box(gx * gx), box(gx * gy)
    tr = sxx + syy
    root = torch.sqrt(((sxx - syy) ** 2 + 4 * sxy * sxy).clamp_min(0))
    l1, l2 = 0.5 * (tr + root), 0.5 * (tr - root)
    # e1: the dominant gradient direction (across the edge), (y, x)
    theta = 0.5 * torch.atan2(2 * sxy, sxx - syy)  # angle of e1 from the x axis
    e1y, e1x = torch.sin(theta), torch.cos(theta)
    aniso = torch.sqrt(((l1 - l2) / (l1 + l2).clamp_min(1e-20)).clamp(0, 1))
    # flatness: the gradient under a few times what the noise alone gives (central difference /4: var σ²/8)
    snr = torch.sqrt(l1.clamp_min(0) / (noise_var / 8).clamp_min(1e-20))
    flat = ((6.0 - snr) / 4.0).clamp(0, 1)
    s_across = (1 - flat) * DETAIL / (1 + (SHRINK - 1) * aniso) + flat * DENOISE
    s_along = (1 - flat) * DETAIL * (1 + STRETCH * aniso) + flat * DENOISE
    i1, i2 = 1 / s_across**2, 1 / s_along**2  # inverse variances along e1 and e2 = (−e1x, e1y)
    a = i1 * e1y * e1y + i2 * e1x * e1x
    c = i1 * e1x * e1x + i2 * e1y * e1y
    b = (i1 - i2) * e1y * e1x
    return torch.stack([a, b, c])


def accumulate(frames: torch.Tensor, positions: torch.Tensor, weights: torch.Tensor, cfa: str,
               kernels: torch.Tensor, scale: int, *, rows: tuple[int, int] | None = None,
               jit: bool | None = None) -> torch.Tensor:
    """Kernel accumulation (module doc, step 4) of the samples of ``frames (N, H, W)`` (starting on an even
    sensor row) at reference positions ``positions (N, 2, H, W)`` (y, x, input px) with robustness ``weights
    (N, H, W)`` into RGB ``(3, s·H, s·W)``, or only its output rows ``rows = (r0, r1)`` → ``(3, r1 − r0, s·W)``
    (a strip: the samples that land there must be among those given); ``kernels (3, h, w)`` from
    :func:`_kernels` (read at each sample's nearest site). ``jit``: the numba loop
    (:mod:`rawfield.isp.kernels.superres`; the default on the CPU without gradients) or torch's scatter (any
    device, differentiable; the same sums to float rounding)."""
    n, hh, ww = frames.shape
    r0, r1 = rows if rows is not None else (0, scale * hh)
    oh, ow = r1 - r0, scale * ww
    dev, dt = frames.device, frames.dtype
    if jit is None:
        jit = dev.type == "cpu" and not any(t.requires_grad for t in (frames, positions, weights, kernels))
    if jit:  # the numba loop (rawfield.isp.kernels.superres): the same sums, no (samples × window) temporaries
        import numpy as np

        from rawfield.isp.kernels.superres import scatter

        f32 = lambda t: np.ascontiguousarray(t.detach().float().numpy())  # noqa: E731
        args = (f32(frames), f32(positions), f32(weights), channel_index_np(cfa).astype(np.int64), f32(kernels),
                int(scale), int(scale), FILL_SIGMA**2)
        # the loop releases the GIL: torch's threads each take a band of output rows (every output pixel is
        # summed by one thread, in the same order as by one: the same result)
        bands = np.linspace(0, oh, max(1, min(torch.get_num_threads(), oh // 8)) + 1).astype(int)
        num, den = np.zeros((2, 3, oh, ow)), np.zeros((2, 3, oh, ow))  # each band adds into its own rows (views)

        def band(i: int) -> None:
            b0, b1 = int(bands[i]), int(bands[i + 1])
            scatter(*args, r0 + b0, num[:, :, b0:b1], den[:, :, b0:b1])

        if len(bands) == 2:
            band(0)
        else:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(len(bands) - 1) as pool:
                list(pool.map(band, range(len(bands) - 1)))
        num[1] *= FILL  # RGB = (num_kernel + FILL · num_fill) / (den_kernel + FILL · den_fill), in place
        num[0] += num[1]
        den[1] *= FILL
        den[0] += den[1]
        np.maximum(den[0], 1e-12, out=den[0])
        num[0] /= den[0]
        return torch.from_numpy(num[0]).to(dt)
    chan = torch.as_tensor(channel_index_np(cfa), device=dev).repeat(hh // 2 + 1, ww // 2)[:hh]  # colour per pixel
    r = scale  # output px either side of a sample
    offs = torch.arange(-r, r + 1, device=dev)
    oy, ox = torch.meshgrid(offs, offs, indexing="ij")
    oy, ox = oy.reshape(-1), ox.reshape(-1)  # (K,)
    num = torch.zeros(2, 3 * oh * ow, device=dev, dtype=dt)  # [kernel, fill] accumulators
    den = torch.zeros(2, 3 * oh * ow, device=dev, dtype=dt)
    kh, kw = kernels.shape[-2:]
    vals, pos, wts = frames.reshape(-1), positions.permute(1, 0, 2, 3).reshape(2, -1), weights.reshape(-1)
    cols = chan.expand(n, hh, ww).reshape(-1)
    for s0 in range(0, vals.numel(), CHUNK):
        sl = slice(s0, s0 + CHUNK)
        v, py, px, w, c = vals[sl], pos[0, sl], pos[1, sl], wts[sl], cols[sl]
        keep = w > 0
        if not bool(keep.all()):
            v, py, px, w, c = v[keep], py[keep], px[keep], w[keep], c[keep]
        # the output grid: pixel (i, j) at input position ((i + ½)/s − ½, (j + ½)/s − ½)
        qy, qx = (py + 0.5) * scale - 0.5, (px + 0.5) * scale - 0.5
        iy = torch.round(qy)[:, None] + oy
        ix = torch.round(qx)[:, None] + ox  # (S, K)
        dy, dx = (iy - qy[:, None]) / scale, (ix - qx[:, None]) / scale  # in input px
        sy = ((py + 0.5) / 2).long().clamp(0, kh - 1)
        sx = ((px + 0.5) / 2).long().clamp(0, kw - 1)
        a, b, cc = kernels[0, sy, sx][:, None], kernels[1, sy, sx][:, None], kernels[2, sy, sx][:, None]
        wk = torch.exp(-0.5 * (a * dy * dy + 2 * b * dy * dx + cc * dx * dx)) * w[:, None]
        wf = torch.exp(-0.5 * (dy * dy + dx * dx) / FILL_SIGMA**2) * w[:, None]
        iy = iy - r0
        inside = (iy >= 0) & (iy < oh) & (ix >= 0) & (ix < ow)
        idx = (c[:, None] * (oh * ow) + iy.clamp(0, oh - 1).long() * ow + ix.clamp(0, ow - 1).long())[inside]
        wk, wf = wk[inside], wf[inside]
        vv = v[:, None].expand_as(inside)[inside]
        num = num.index_add(1, idx, torch.stack([wk * vv, wf * vv]))  # out of place: differentiable
        den = den.index_add(1, idx, torch.stack([wk, wf]))
    rgb = (num[0] + FILL * num[1]) / (den[0] + FILL * den[1]).clamp_min(1e-12)
    return rgb.reshape(3, oh, ow)


def merge_super_resolution(frames: torch.Tensor, *, shot: torch.Tensor, read: torch.Tensor, cfa: str,
                           scale: int = 2, reference: int | None = None, tile: int = 16,
                           robust: bool = True) -> tuple[torch.Tensor, dict]:
    """Super-resolve a handheld Bayer burst ``frames (N, H, W)`` (module doc) → linear camera RGB ``(3, s·H,
    s·W)`` and ``{"reference", "frames": [alignment stats]}``. ``shot``/``read``: ``(4,)`` noise variance
    terms of one frame per 2×2 site; ``scale``: 1 (a demosaic-free merge) or more."""
    from rawfield.errors import InvalidInputError
    from rawfield.isp.merge import _align_all, _check, choose_reference, match_weight
    from rawfield.isp.merge.align import to_planes
    from rawfield.isp.merge.warp import displacement_field, resample_planes

    _check(frames)
    if int(scale) != scale or scale < 1:
        raise InvalidInputError(f"super-resolution scale {scale}", hint="use 1 (no demosaic) or 2, 3, ...")
    scale = int(scale)
    mos = frames.float()
    hh, ww = mos.shape[-2] // 2 * 2, mos.shape[-1] // 2 * 2
    mos = mos[:, :hh, :ww]
    planes = to_planes(mos)
    ref = choose_reference(planes.mean(1)) if reference is None else int(reference)
    if not 0 <= ref < mos.shape[0]:
        raise InvalidInputError(f"reference {ref} is not a frame of this burst", hint=f"use 0..{mos.shape[0] - 1}")
    shot, read = shot.to(mos), read.to(mos)
    disps, stats = _align_all(planes.detach(), ref, tile, subpixel="lk", noise=(shot, read))
    ref_planes = planes[ref].clone()
    del planes  # bounded memory: only the reference's planes are read from here on
    n, h, w = mos.shape[0], hh // 2, ww // 2
    fields: list[torch.Tensor | None] = []
    match: list[torch.Tensor | None] = []
    reach: list[tuple[float, float]] = []  # each frame's vertical displacement range (input px)
    for z, d in enumerate(disps):
        if d is None:
            fields.append(None)
            match.append(None)
            reach.append((0.0, 0.0))
            continue
        field = displacement_field(d, h, w, tile)  # (2, h, w) plane px
        fields.append(field)
        reach.append((2 * float(field[0].min()), 2 * float(field[0].max())))
        if robust:  # match weights on the reference's sites (read at each sample's nearest site below)
            alt = resample_planes(mos[z].detach(), field, cfa)
            match.append(match_weight(ref_planes, alt, shot=shot, read=read, texture=TEXTURE).mean(0))  # (h, w)
        else:
            match.append(None)
    grey = ref_planes.mean(0).detach()
    kern = _kernels(grey, (shot.mean() * grey.clamp_min(0) + read.mean()) / 4)
    out = None  # (3, s·H, s·W), written strip by strip (no concatenation copy)
    lo_reach, hi_reach = min(r[0] for r in reach), max(r[1] for r in reach)
    for y0 in range(0, hh, STRIP):  # strips of the reference: bounded memory on any burst
        y1 = min(hh, y0 + STRIP)
        lo = max(0, (int(math.floor(y0 + lo_reach)) - 3) // 2 * 2)  # the rows whose samples can land in the strip
        hi = min(hh, int(math.ceil(y1 + hi_reach)) + 4)
        yy, xx = torch.meshgrid(torch.arange(lo, hi, device=mos.device, dtype=mos.dtype),
                                torch.arange(ww, device=mos.device, dtype=mos.dtype), indexing="ij")
        pos, wts = [], []
        for z in range(n):
            if fields[z] is None:
                pos.append(torch.stack([yy, xx]))
                wts.append(torch.ones_like(yy))
                continue
            pa, pb = max(0, lo // 2 - 1), min(h, (hi + 1) // 2 + 1)  # plane rows, one of margin each side
            sub = F.interpolate(fields[z][None, :, pa:pb] * 2, size=(2 * (pb - pa), ww), mode="bilinear",
                                align_corners=False)[0]  # input px (the full field's rows: interior of the slice)
            full = sub[:, lo - 2 * pa : hi - 2 * pa]
            py, px = yy - full[0], xx - full[1]  # the sample's place in the reference
            pos.append(torch.stack([py, px]))
            if match[z] is None:
                wts.append(torch.ones_like(yy))
            else:
                sy = ((py + 0.5) / 2).long().clamp(0, h - 1)
                sx = ((px + 0.5) / 2).long().clamp(0, w - 1)
                wts.append(match[z][sy, sx])
        strip = accumulate(mos[:, lo:hi], torch.stack(pos), torch.stack(wts), cfa, kern, scale,
                           rows=(scale * y0, scale * y1))
        if mos.requires_grad:  # out of place: differentiable
            out = strip if out is None else torch.cat([out, strip], 1)
            continue
        if out is None:
            out = strip.new_empty(3, scale * hh, scale * ww)
        out[:, scale * y0 : scale * y1] = strip
    return out, {"reference": ref, "frames": stats, "scale": scale}


def upscale_bicubic(rgb: torch.Tensor, scale: int) -> torch.Tensor:
    """``(3, H, W)`` → ``(3, s·H, s·W)`` bicubic on the same pixel-centre grid as the super-resolution
    (``align_corners=False``): the baseline a single frame or a merged mosaic is compared with."""
    if scale == 1:
        return rgb
    return F.interpolate(rgb[None], scale_factor=scale, mode="bicubic", align_corners=False)[0]


__all__ = ["accumulate", "merge_super_resolution", "upscale_bicubic"]
