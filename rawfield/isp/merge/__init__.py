"""Burst merging in the raw domain: HDR+-style align-and-merge of a handheld burst (Hasinoff et al.
2016) and exposure-bracket HDR merge (as hdrmerge does), Bayer in, Bayer out.

- :func:`merge_burst`: frames ``(N, H, W)`` normalised Bayer mosaics (0 = black, 1 = white) of one
  exposure → the merged ``(H, W)`` mosaic and per-frame alignment statistics: reference chosen
  (sharpest of the first few) or given; tiles aligned coarse-to-fine (:mod:`.align`); alternates moved
  onto the reference through a demosaic (:mod:`.warp`, the default) or plane by plane; merged in the
  frequency domain with the pairwise robust Wiener filter driven by the noise model (:mod:`.hdrplus`).
- :func:`merge_bracket`: frames with relative exposures ``gains (N,)`` → a float mosaic in units of
  the reference exposure: aligned (on exposure-normalised images), then per pixel an inverse-variance
  weighted mean of ``frame / gain`` over the unsaturated samples (more than 4 noise σ under white:
  the one-sided clip biases samples just below it), in two passes — the second takes the weights
  and the near-white test from the first pass's pooled estimate, not from each sample's own noisy
  value (which would favour low samples); where a frame disagrees with the
  reference beyond ``deghost`` noise σ it is dropped (the reference wins: no ghosts).

Any CFA order (the planes are the 2×2 sites; the noise is given per site), saturation kept (the
white level stays 1), torch on any device.
"""

from __future__ import annotations

import math

import torch

from rawfield.errors import InvalidInputError
from rawfield.isp.merge.align import align_tiles, from_planes, robust_affine, to_planes
from rawfield.isp.merge.hdrplus import SPATIAL, merge_planes, warp_planes
from rawfield.isp.merge.warp import WARPS, displacement_field, resample_planes, use_kernel

__all__ = ["SPATIAL", "WARPS", "align_tiles", "choose_reference", "fallback", "from_planes", "match_weight",
           "merge_bracket", "merge_burst", "to_planes"]


ALIGN_PIXELS = 8_000_000
"""Grey (2×2-binned) pixels of alternates aligned in one batch: their pyramids and search windows take
~40 bytes a pixel (8 alternates of a 12 MP burst go 2 at a time, ~300 MB; a Kodak burst all at once)."""


def _check(frames: torch.Tensor) -> None:
    if frames.ndim != 3 or frames.shape[0] < 2:
        raise InvalidInputError(f"a burst merge needs (N >= 2, H, W) frames, got {tuple(frames.shape)}",
                                hint="give at least 2 frames of one camera and size")
    if min(frames.shape[-2:]) < 64:
        raise InvalidInputError(f"frames of {frames.shape[-1]}x{frames.shape[-2]} are too small to align",
                                hint="use frames of at least 64x64 pixels")
    if frames.is_floating_point() and not all(map(math.isfinite, torch.aminmax(frames.detach()))):  # one pass: NaN
        # propagates, ±inf shows (integer frames are finite)
        raise InvalidInputError("frames hold NaN or inf")


def choose_reference(grey: torch.Tensor, candidates: int = 3) -> int:
    """The sharpest of the first ``candidates`` frames ``(N, h, w)`` (largest mean squared gradient,
    HDR+ §3)."""
    k = min(candidates, grey.shape[0])
    g = grey[:k]
    sharp = ((g[:, 1:, :] - g[:, :-1, :]) ** 2).mean((1, 2)) + ((g[:, :, 1:] - g[:, :, :-1]) ** 2).mean((1, 2))
    return int(sharp.argmax())


def _align_all(planes: torch.Tensor, reference: int, tile: int, norm: torch.Tensor | None = None,
               saturation: float = 0.98, subpixel: bool | str = True,
               noise: tuple[torch.Tensor, torch.Tensor] | None = None):
    """Tile displacements of every frame onto the reference (grey of the planes; a bracket's frames
    divided by their gains and clipped where the reference saturates, so clipped areas agree, and
    their field is the robust affine fit of the tiles: an under-exposed frame's noise or a clipped
    area would otherwise win a tile's search with a flat match far away). ``noise``: the planes' ``(shot,
    read)`` variances ``(4,)``, for a burst's field regularisation (:func:`.align.regularise`)."""
    grey = planes.mean(1)
    if norm is not None:
        grey = (grey / norm[:, None, None]).clamp(max=saturation / float(norm[reference]))
    alts = [z for z in range(planes.shape[0]) if z != reference]
    step = max(1, ALIGN_PIXELS // grey[0].numel())  # alternates aligned together, in groups: bounded memory
    grey_noise = None if noise is None else (float(noise[0].mean()) / 4, float(noise[1].mean()) / 4)  # of a mean of 4
    found = torch.cat([align_tiles(grey[reference], grey[alts[i : i + step]], tile=tile, subpixel=subpixel,
                                   noise=grey_noise, regular=norm is None)
                       for i in range(0, len(alts), step)])
    disps, stats = [], []
    for z in range(planes.shape[0]):
        if z == reference:
            disps.append(None)
            stats.append({"frame": z, "reference": True})
            continue
        d = found[alts.index(z)]
        if norm is not None:
            d = robust_affine(d)
        disps.append(d)
        flat = d.reshape(-1, 2) * 2  # in mosaic pixels
        stats.append({"frame": z, "median_shift_px": [float(v) for v in flat.median(0).values],
                      "max_shift_px": float(flat.abs().max()), "tiles": int(flat.shape[0])})
    return disps, stats


def match_weight(reference: torch.Tensor, alternate: torch.Tensor, *, shot: torch.Tensor, read: torch.Tensor,
                 saturation: float = 0.99, accept: tuple[float, float] = (5.0, 10.0),
                 texture: float = 0.0) -> torch.Tensor:
    """How far an alternate's planes ``(4, h, w)``, already on the reference's sites, may be trusted at each
    plane pixel → weights ``(4, h, w)`` in [0, 1] (the robustness of Wronski et al. 2019 §5, from local
    statistics): the 3×3 means of ``alternate − reference`` in the four planes, each divided by the noise a
    mean of differences carries (``2 (shot·x + read) / 9`` at the reference's local mean ``x``), averaged in
    squares over the planes → a statistic near 1 where only noise differs; weight 1 below ``accept[0]``,
    0 above ``accept[1]`` (linear between), a mismatch spreading to the 3×3 neighbours (a ghost has edges);
    0 where the reference is clipped (``≥ saturation``: the alternate's resampling overshoots there, the
    reference is exact). ``texture`` κ adds κ × the reference's local 3×3 variance to that noise, so
    structure the resampling cannot reproduce (aliasing) is tolerated in proportion (Wronski et al.'s
    local statistics; 0: noise alone decides, the strictest). Differentiable in both inputs."""
    box = torch.nn.functional.avg_pool2d
    diff = box(torch.nn.functional.pad((alternate - reference)[None], (1, 1, 1, 1), mode="replicate"), 3, 1)[0]
    mu = box(torch.nn.functional.pad(reference[None], (1, 1, 1, 1), mode="replicate"), 3, 1)[0].clamp_min(0)
    var = 2.0 * (shot[:, None, None] * mu + read[:, None, None]) / 9.0
    if texture > 0:
        sq = box(torch.nn.functional.pad((reference * reference)[None], (1, 1, 1, 1), mode="replicate"), 3, 1)[0]
        var = var + texture * (sq - mu * mu).clamp_min(0)
    stat = (diff * diff / var.clamp_min(1e-20)).mean(0, keepdim=True)  # (1, h, w), ~1 under noise alone
    stat = torch.nn.functional.max_pool2d(stat[None], 3, 1, 1)[0]
    w = ((accept[1] - stat) / (accept[1] - accept[0])).clamp(0.0, 1.0)
    return torch.where(reference >= saturation, torch.zeros_like(reference), w.expand_as(reference))


def fallback(reference: torch.Tensor, alternate: torch.Tensor, *, shot: torch.Tensor, read: torch.Tensor,
             **kw) -> torch.Tensor:
    """The alternate's planes with the reference put back wherever the two do not match
    (:func:`match_weight`): ``reference + w · (alternate − reference)``."""
    return reference + match_weight(reference, alternate, shot=shot, read=read, **kw) * (alternate - reference)


def merge_burst(frames: torch.Tensor, *, shot: torch.Tensor, read: torch.Tensor, reference: int | None = None,
                tile: int = 16, robustness: float = 64.0, cfa: str | None = None,
                warp: str = "demosaic", spatial: float = SPATIAL, robust: bool = True) -> tuple[torch.Tensor, dict]:
    """Align-and-merge a Bayer burst (module doc). ``shot``/``read``: ``(4,)`` noise variance terms of
    one frame at each 2×2 CFA site (row-major), in normalised units. ``warp``: how an alternate frame
    is moved onto the reference — ``"demosaic"`` (:mod:`.warp`: sub-pixel alignment refined by
    Lucas–Kanade, then demosaic, full-resolution bicubic resampling, re-mosaic; needs ``cfa``, e.g.
    ``"RGGB"``) or ``"planes"`` (each CFA plane shifted on its own inside the merge, as HDR+; a
    little faster, worse on aliased detail). ``spatial``: strength of HDR+'s spatial denoising of the
    merged tiles, the largest a tile may take (:func:`.hdrplus.merge_planes`: each tile's by its risk estimate;
    0 = temporal merge only). ``robust``: with the demosaic
    warp, each resampled alternate falls back to the reference pixel by pixel where the two do not match
    (:func:`fallback`), before the merge's own tile-level test. Returns the merged mosaic
    ``(H', W')`` (even size) and ``{"reference", "frames": [per-frame alignment stats]}``."""
    _check(frames)
    if warp not in WARPS:
        raise InvalidInputError(f"unknown warp {warp!r}", hint=f"use one of {', '.join(WARPS)}")
    if not spatial >= 0:
        raise InvalidInputError(f"spatial denoising strength {spatial} is negative", hint="use 0 (off) or more")
    if warp == "demosaic" and cfa is None:
        raise InvalidInputError("the demosaic warp needs the frames' CFA pattern",
                                hint="pass cfa= (e.g. 'RGGB'), or warp='planes'")
    planes = to_planes(frames.float())
    ref = choose_reference(planes.mean(1)) if reference is None else int(reference)
    if not 0 <= ref < frames.shape[0]:
        raise InvalidInputError(f"reference {ref} is not a frame of this burst", hint=f"use 0..{frames.shape[0] - 1}")
    trust = None  # how far each alternate was pulled toward the reference (the spatial step's noise counts it)
    # the demosaic warp can use a finer sub-pixel estimate than HDR+'s quadratic fit: Lucas–Kanade
    disps, stats = _align_all(planes, ref, tile, subpixel="lk" if warp == "demosaic" else True, noise=(shot, read))
    if warp == "demosaic":  # alternates resampled onto the reference's sites; the merge then moves nothing
        h, w = planes.shape[-2:]
        mos = frames.float()
        fields = [None if d is None else displacement_field(d, h, w, tile) for d in disps]
        some = next(f for f in fields if f is not None)
        jit = use_kernel(mos, some, mos[0].numel() * (len(disps) - 1))  # the whole burst's size decides
        planes = [planes[z] if f is None else resample_planes(mos[z], f, cfa, jit=jit) for z, f in enumerate(fields)]
        if robust:  # the reference wherever an alternate does not match it (motion, misalignment, aliasing)
            trust = [None if z == ref else match_weight(planes[ref], p, shot=shot.to(p), read=read.to(p))
                     for z, p in enumerate(planes)]
            planes = [p if t is None else planes[ref] + t * (p - planes[ref])  # = fallback(planes[ref], p)
                      for p, t in zip(planes, trust, strict=True)]
        disps = [None if d is None else torch.zeros_like(d) for d in disps]
    merged = merge_planes(planes, disps, reference=ref, shot=shot.to(planes[0]), read=read.to(planes[0]), tile=tile,
                          align_tile=tile, robustness=robustness, spatial=spatial, trust=trust)
    return from_planes(merged), {"reference": ref, "frames": stats}


def merge_bracket(frames: torch.Tensor, gains: torch.Tensor, *, shot: torch.Tensor, read: torch.Tensor,
                  reference: int | None = None, tile: int = 16, saturation: float = 0.98,
                  deghost: float = 4.0) -> tuple[torch.Tensor, dict]:
    """Exposure-bracket HDR merge (module doc). ``gains (N,)``: each frame's exposure relative to the
    reference (1 for it). Returns a float mosaic in reference units (values above 1 are highlights
    the reference clipped) and the statistics."""
    _check(frames)
    gains = torch.as_tensor(gains, dtype=torch.float32, device=frames.device)
    if gains.shape != (frames.shape[0],) or not bool((gains > 0).all()):
        raise InvalidInputError("a bracket needs one positive exposure per frame",
                                hint="the frames' shutter/ISO/aperture tags give them")
    planes = to_planes(frames.float())
    ref = int(torch.argsort(gains)[len(gains) // 2]) if reference is None else int(reference)
    gains = gains / gains[ref]
    disps, stats = _align_all(planes, ref, tile, norm=gains, saturation=saturation)
    warped = torch.stack([planes[z] if disps[z] is None else warp_planes(planes[z], disps[z], tile=tile,
                                                                                          align_tile=tile)
                          for z in range(planes.shape[0])])
    g = gains[:, None, None, None]
    x = warped / g
    s, r = shot.to(x)[None, :, None, None], read.to(x)[None, :, None, None]
    var = (s * warped.clamp_min(0) + r) / (g * g)
    # a sample counts when even its noise could not have reached white: noise near white is clipped
    # one-sidedly, so samples just under it are biased low (4 σ of the noise at white)
    ok = warped < saturation - 4.0 * torch.sqrt(s + r)
    # the anchor each sample is checked against: the reference, or where it clipped the least-exposed frame
    least = int(gains.argmin())
    anchor = torch.where(ok[ref], x[ref], x[least])
    anchor_var = torch.where(ok[ref], var[ref], var[least])
    agree = (x - anchor).abs() <= deghost * torch.sqrt(var + anchor_var)
    # one decision per 2×2 site block, and a disagreement spreads to its 3×3 neighbours: ghosts have edges
    disagree = (~agree).any(1, keepdim=True).float()
    agree = (torch.nn.functional.max_pool2d(disagree, 3, 1, 1) == 0).expand_as(agree)
    use = ok & agree
    use[ref] = use[ref] | ok[ref]
    w = torch.where(use, 1.0 / var.clamp_min(1e-12), torch.zeros_like(var))
    num, den = (w * x).sum(0), w.sum(0)
    est = torch.where(den > 0, num / den.clamp_min(1e-30), x[least])  # everything clipped: the shortest frame
    # Second pass, unbiased: weights and the near-white test read the pooled estimate, not each sample
    # (weighting a sample by its own 1/variance, or keeping it because it came out low, biases low).
    # The test reads a local mean of the first pass (5×5 plane pixels), not the pixel's own estimate: a
    # frame kept or dropped by its own noisy value would tilt the mean toward that value (+1.2% where
    # the reference starts to clip, measured on a flat field).
    smooth = torch.nn.functional.avg_pool2d(torch.nn.functional.pad(est[None], (2, 2, 2, 2), mode="replicate"),
                                            5, 1)[0]
    mu = smooth[None] * g  # each frame's expected raw value
    var_mu = (s * mu.clamp_min(0) + r) / (g * g)
    fits = (mu + 4.0 * torch.sqrt(s * mu.clamp_min(0) + r) < saturation) & (warped < saturation)
    use = fits & agree
    use[ref] = use[ref] | (fits[ref] & ok[ref])
    w = torch.where(use, 1.0 / var_mu.clamp_min(1e-12), torch.zeros_like(var_mu))
    num, den = (w * x).sum(0), w.sum(0)
    merged = torch.where(den > 0, num / den.clamp_min(1e-30), est)
    for st, z in zip(stats, range(len(stats)), strict=True):
        st["gain"] = float(gains[z])
        st["used_fraction"] = float(use[z].float().mean())
    return from_planes(merged), {"reference": ref, "frames": stats}
