"""Merging an aligned Bayer burst in the frequency domain (Hasinoff et al. 2016 §5) and warping
frames by tile displacements.

Tiles of ``T×T`` plane pixels at stride ``T/2`` are windowed by the raised cosine
``w(x) = ½ − ½ cos(2π(x + ½)/T)`` (its half-overlapping copies sum to exactly 1, so overlap-add
reconstructs the image). For each tile, each CFA plane and each alternate frame ``z`` (its tile
moved by the alignment: integer part by gathering, sub-pixel part as a Fourier phase ramp):

    D_z = T_0 − T_z,   A_z = |D_z|² / (|D_z|² + c σ²),   T̃ = (1/N) Σ_z [T_z + A_z D_z]

(eq. 6–7 of the paper, pairwise robust Wiener), plus a tile-level test (:func:`merge_planes`'s
``reject``) that hands a tile with motion back to the reference: ``σ²`` is the noise variance of a DFT coefficient of
the windowed tile, ``Σ w² · (shot · x + read)`` over the reference tile's samples below white (a clipped
sample has no noise);
``c`` is the robustness (larger: more averaging, more ghosting risk; the default 64 — our ``σ²`` is
one frame's, the difference of two carries ``2σ²`` — keeps 8 static frames within 0.35 dB of their
plain mean; motion is caught before, pixel by pixel, by :func:`rawfield.isp.merge.fallback`, and by the
tile-level test). Where an alternate differs
from the reference by much more than the noise (motion, misalignment) ``A → 1`` and the reference
wins. Real FFTs (half spectra) throughout. Arrays are torch ``(N, 4, h, w)`` planes (see
:mod:`.align`), device-generic.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def raised_cosine(tile: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """``(T, T)`` separable raised-cosine window whose half-overlapping copies sum to 1."""
    x = torch.arange(tile, device=device, dtype=dtype)
    w = 0.5 - 0.5 * torch.cos(2 * math.pi * (x + 0.5) / tile)
    return w[:, None] * w[None, :]


def _grid(h: int, w: int, tile: int, device) -> tuple[torch.Tensor, torch.Tensor]:
    """Origins (in the unpadded plane) of the half-overlapping merge tiles covering ``h × w``."""
    s = tile // 2
    ys = torch.arange(-s, h, s, device=device)
    xs = torch.arange(-s, w, s, device=device)
    return ys, xs


SUBPIXEL_DEADZONE = 0.1
"""Sub-pixel parts below this (plane px) are taken as 0: the estimate's own noise on a still frame
(~0.05 px) would otherwise cost ~5% of the noise reduction; larger ones are real motion."""


def _disp_for(disp: torch.Tensor, ys: torch.Tensor, xs: torch.Tensor, tile: int, align_tile: int) -> torch.Tensor:
    """The alignment displacement ``(my, mx, 2)`` read at each merge tile's centre."""
    iy = ((ys + tile // 2) // align_tile).clamp(0, disp.shape[0] - 1)
    ix = ((xs + tile // 2) // align_tile).clamp(0, disp.shape[1] - 1)
    d = disp[iy][:, ix]
    whole = torch.round(d)
    frac = d - whole
    return whole + torch.where(frac.abs() < SUBPIXEL_DEADZONE, torch.zeros_like(frac), frac)


def _gather(planes: torch.Tensor, ys: torch.Tensor, xs: torch.Tensor, offs: torch.Tensor, tile: int,
            pad: int) -> torch.Tensor:
    """Tiles ``(C, my, mx, T, T)`` of padded ``planes (C, H+2p, W+2p)`` at origins + integer offsets."""
    oy = offs[..., 0].long() if offs is not None else 0
    ox = offs[..., 1].long() if offs is not None else 0
    y = (ys[:, None] + oy + pad).clamp(0, planes.shape[-2] - tile)
    x = (xs[None, :] + ox + pad).clamp(0, planes.shape[-1] - tile)
    return planes.unfold(1, tile, 1).unfold(2, tile, 1)[:, y, x]  # whole windows of a view: no per-pixel index


def _tiles(planes: torch.Tensor, my: int, mx: int, tile: int, pad: int) -> torch.Tensor:
    """:func:`_gather` with no offsets, as a strided view (no index arithmetic): ``(C, my, mx, T, T)``."""
    s = tile // 2
    p = planes[:, pad - s :, pad - s :]
    return p.unfold(1, tile, s).unfold(2, tile, s)[:, :my, :mx]


def _shift_phase(tile: int, frac: torch.Tensor) -> torch.Tensor:
    """Real-FFT factor ``(my, mx, T, T/2+1)`` moving a tile by ``+frac`` (tile(p) ← tile(p + frac))."""
    ky = torch.fft.fftfreq(tile, device=frac.device)[None, None, :, None]
    kx = torch.fft.rfftfreq(tile, device=frac.device)[None, None, None, :]
    ph = 2 * math.pi * (ky * frac[..., 0, None, None] + kx * frac[..., 1, None, None])
    return torch.polar(torch.ones_like(ph), ph)


def _overlap_add(tiles: torch.Tensor, ys: torch.Tensor, xs: torch.Tensor, h: int, w: int, tile: int) -> torch.Tensor:
    """Sum windowed tiles ``(C, my, mx, T, T)`` back into ``(C, h, w)``."""
    c, my, mx = tiles.shape[:3]
    s = tile // 2
    out = tiles.new_zeros(c, (my + 1) * s, (mx + 1) * s)
    for a in range(2):  # the tiles at stride T fall on disjoint blocks: add them in two interleaved passes each way
        for b in range(2):
            sub = tiles[:, a::2, b::2]
            ny, nx = sub.shape[1], sub.shape[2]
            blk = sub.permute(0, 1, 3, 2, 4).reshape(c, ny * tile, nx * tile)
            out[:, a * s : a * s + ny * tile, b * s : b * s + nx * tile] += blk
    return out[:, s : s + h, s : s + w]


SPATIAL = 8.0
"""Default top strength of the spatial denoising after the temporal merge (HDR+ §5): each tile takes the
strength of :data:`LADDER` × ``SPATIAL`` whose Stein unbiased risk estimate is lowest (0, the temporal merge
alone, among them), so the step removes noise where it pays and leaves texture where it does not
(``benchmarks/merge_spatial.py``)."""

LADDER = (0.0, 1 / 32, 1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)
"""The strengths a tile may take, as fractions of ``spatial``."""

CHUNK = 1 << 19
"""Tile coefficients per merge chunk (a few MB of complex64 per intermediate)."""


def merge_planes(planes: torch.Tensor, disps: list[torch.Tensor | None], *, reference: int, shot: torch.Tensor,
                 read: torch.Tensor, tile: int = 16, align_tile: int = 16, robustness: float = 64.0,
                 reject: tuple[float, float] = (1.3, 2.0), spatial: float = 0.0,
                 saturation: float = 0.99, trust: list[torch.Tensor | None] | None = None) -> torch.Tensor:
    """Robust frequency-domain merge (module doc) of ``planes (N, 4, h, w)`` (normalised, 0 = black; or
    a sequence of N ``(4, h, w)``)
    with per-frame displacements ``disps[n] (ty, tx, 2)`` (None for the reference) → ``(4, h, w)``.
    ``shot``/``read`` ``(4,)``: per-plane noise (variance = shot·x + read) of one frame. ``reject``:
    a tile whose difference energy is more than ``reject[0]`` times what noise explains starts to
    fall back to the reference, fully at ``reject[1]`` (motion the alignment could not follow).
    ``spatial``: top strength of the spatial denoising that follows the temporal merge (HDR+ §5; 0 = off):
    each merged coefficient ``X`` is shrunk by ``|X|² / (|X|² + k ν σ²)``, where ``ν σ²`` is the noise variance
    the merge left in it, ``ν = ((N − Σ B_z t_z)² + Σ (B_z t_z)²) / N²`` — the reference's weight and each
    alternate's in ``T̃`` (``1/N`` where all frames averaged, 1 where the reference stood alone), so tiles and
    frequencies the merge could not average are denoised the most. Each tile (its four planes together) takes
    the ``k`` of ``LADDER × spatial`` with the lowest Stein unbiased risk estimate (Stein 1981: with ``u = |X|² /
    νσ²``, a coefficient's risk under the shrink exceeds the untouched one's by ``νσ² k² (u − 2) / (u + k)²``),
    0 among them: the step removes noise where that lowers the error, not texture. The DC coefficient (the
    tile's mean) is not shrunk: the step removes noise, not signal level. Samples of the reference at or above
    ``saturation`` (clipped) count no noise in ``σ²``. ``trust``: per frame, the weights ``(4, h, w)`` with
    which an alternate was already pulled toward the reference (``ref + t (alt − ref)``,
    :func:`rawfield.isp.merge.fallback`; None = 1): its noise is then partly the reference's, which ``ν``
    counts (``t_z``, the tile's windowed mean of them)."""
    n, (c, h, w) = len(planes), planes[0].shape
    dev = planes[0].device
    pad = tile + int(max((d.abs().max().item() for d in disps if d is not None), default=0.0)) + 2
    ys, xs = _grid(h, w, tile, dev)
    win = raised_cosine(tile, dev, planes[0].dtype)
    count = torch.full((tile // 2 + 1,), 2.0, device=dev, dtype=planes[0].dtype)  # each column stands for itself
    count[0] = 1.0  # and its mirror, except the first and (even T) the Nyquist column
    if tile % 2 == 0:
        count[-1] = 1.0
    padded = [F.pad(planes[z][None], (pad, pad, pad, pad), mode="replicate")[0] for z in range(n)]
    trusted = [None if trust is None or trust[z] is None or z == reference
               else F.pad(trust[z][None], (pad, pad, pad, pad), mode="replicate")[0] for z in range(n)]
    win2 = win * win
    moves = [None if z == reference else _disp_for(disps[z], ys, xs, tile, align_tile) for z in range(n)]
    # per frame, once (not per chunk: each test is a host sync on a GPU): does it move, by whole or sub-pixels?
    whole_any = [m is not None and bool(torch.round(m).any()) for m in moves]
    frac_any = [m is not None and bool((m != torch.round(m)).any()) for m in moves]
    out = planes[0].new_empty(c, len(ys), len(xs), tile, tile)
    rows = max(1, CHUNK // (c * len(xs) * tile * tile))  # tile rows at a time: the working set stays in cache
    for r0 in range(0, len(ys), rows):
        sl = slice(r0, r0 + rows)
        raw_t = _tiles(padded[reference], len(ys), len(xs), tile, pad)[:, sl]  # (C, my', mx, T, T)
        ref_t = raw_t * win
        ref_f = torch.fft.rfft2(ref_t)  # real tiles: half the spectrum (Hermitian)
        # noise variance of a windowed tile's DFT coefficient, Σ w² (shot·x + read) over the samples under
        # white: a clipped sample carries no noise (its tile's mean would put the most there)
        live = (raw_t < saturation).to(raw_t.dtype) * (win * win)
        sigma2 = (shot[:, None, None] * (live * raw_t.clamp_min(0)).sum((-1, -2))
                  + read[:, None, None] * live.sum((-1, -2)))[..., None, None]
        sigma2 = sigma2.clamp_min(1e-30)  # a noiseless model on a black tile: no 0/0 below
        rs2 = robustness * sigma2
        # T̃ = (1/N)[T_0 + Σ_z (A_z T_0 + B_z T_z)] with B = 1 − A: accumulate Σ B_z T_z, Σ B_z (and Σ B_z²)
        # on the real and imaginary parts (real products: torch's complex × real broadcasts are slow on CPU)
        ref_re, ref_im = ref_f.real, ref_f.imag
        acc_re, acc_im = torch.zeros_like(ref_re), torch.zeros_like(ref_re)
        b_sum = torch.zeros_like(ref_re)
        if spatial > 0:  # Σ B_z t_z and Σ (B_z t_z)²: the alternates' own shares of the merged noise
            bt_sum, bt_sq = torch.zeros_like(ref_re), torch.zeros_like(ref_re)
        for z in range(n):
            if z == reference:
                continue
            d = moves[z][sl]
            whole = torch.round(d)
            alt_t = (_gather(padded[z], ys[sl], xs, whole, tile, pad) if whole_any[z]
                     else _tiles(padded[z], len(ys), len(xs), tile, pad)[:, sl])
            frac = d - whole
            if frac_any[z]:  # sub-pixel part as a phase ramp, before the window
                alt_t = torch.fft.irfft2(torch.fft.rfft2(alt_t) * _shift_phase(tile, frac), s=(tile, tile))
            alt_f = torch.fft.rfft2(alt_t * win)
            alt_re, alt_im = alt_f.real, alt_f.imag
            d_im = ref_im - alt_im
            d_re = ref_re - alt_re
            mag = torch.addcmul(d_re * d_re, d_im, d_im)  # |D|²
            # tile-level rejection: noise alone gives E|D|² = 2σ² per coefficient; a tile whose difference
            # energy is well above that holds motion or a failed alignment, and falls back to the reference
            excess = (mag @ count).sum(-1)[..., None, None] / (2.0 * sigma2 * tile * tile)
            keep = 1.0 - ((excess - reject[0]) / (reject[1] - reject[0])).clamp(0.0, 1.0)
            b = torch.minimum(rs2 / (mag + rs2), keep)  # B = 1 − A, A = |D|² / (|D|² + c σ²)
            acc_re = torch.addcmul(acc_re, alt_re, b)  # out of place throughout: the merge stays differentiable
            acc_im = torch.addcmul(acc_im, alt_im, b)
            b_sum = b_sum + b
            if spatial > 0:
                bt = b
                if trusted[z] is not None:  # the tile's windowed mean trust (the moves are 0 on this path)
                    t_t = _tiles(trusted[z], len(ys), len(xs), tile, pad)[:, sl]
                    bt = b * ((t_t * win2).sum((-1, -2)) / win2.sum())[..., None, None]
                bt_sum = bt_sum + bt
                bt_sq = torch.addcmul(bt_sq, bt, bt)
        w0 = (n - b_sum) / n  # the reference's weight, (1 + Σ A) / N
        acc_re = torch.addcmul(acc_re / n, ref_re, w0)
        acc_im = torch.addcmul(acc_im / n, ref_im, w0)
        if spatial > 0:  # HDR+ §5: shrink what the temporal merge left noisy, per tile at the SURE-best strength
            nu = ((n - bt_sum).square() + bt_sq) / (n * n)  # ν = ((N − Σ B t)² + Σ (B t)²) / N²
            s2 = nu * sigma2  # the noise variance left in each merged coefficient
            m = torch.addcmul(acc_re.square(), acc_im, acc_im)
            cw = count.expand(tile, -1).clone()  # (T, T/2 + 1): each half-spectrum column's count, broadcast
            cw[0, 0] = 0.0  # the tile's mean is never shrunk: it does not choose
            # SURE of each strength against k = 0, summed over the tile: with u = |X|² / νσ² a coefficient's
            # risk under the shrink u / (u + k) differs from the untouched coefficient's by νσ² k² (u − 2) / (u + k)²
            u = m / s2
            a = (cw * s2) * (u - 2.0)
            best_k, best_r = torch.zeros_like(m[:1, ..., :1, :1]), torch.zeros_like(m[:1, ..., :1, :1])
            for frac in LADDER[1:]:
                k = spatial * frac
                r = (k * k) * (a / (u + k).square()).sum((0, -1, -2), keepdim=True)  # one strength a tile, 4 planes
                better = r < best_r
                best_r = torch.where(better, r, best_r)
                best_k = torch.where(better, torch.full_like(best_k, k), best_k)
            off = best_k == 0
            shrink = torch.where(off, torch.ones_like(m), m / (m + s2 * best_k + off.to(m.dtype)))
            shrink[..., 0, 0] = 1.0  # the tile's mean stays: shrinking it darkens shadows (−3% at 0.2% of white)
            acc_re = acc_re * shrink
            acc_im = acc_im * shrink
        acc = torch.complex(acc_re, acc_im)
        out[:, sl] = torch.fft.irfft2(acc, s=(tile, tile))
    return _overlap_add(out, ys, xs, h, w, tile)


def warp_planes(planes: torch.Tensor, disp: torch.Tensor, *, tile: int = 16, align_tile: int = 16) -> torch.Tensor:
    """One frame's planes ``(4, h, w)`` moved onto the reference by the displacements ``disp``
    (windowed tiles, integer gather + sub-pixel phase, overlap-add)."""
    c, h, w = planes.shape
    pad = tile + int(disp.abs().max().item()) + 2
    ys, xs = _grid(h, w, tile, planes.device)
    win = raised_cosine(tile, planes.device, planes.dtype)
    d = _disp_for(disp, ys, xs, tile, align_tile)
    whole = torch.round(d)
    p = F.pad(planes[None], (pad, pad, pad, pad), mode="replicate")[0]
    t = _gather(p, ys, xs, whole, tile, pad)
    t = torch.fft.irfft2(torch.fft.rfft2(t) * _shift_phase(tile, d - whole), s=(tile, tile)) * win
    return _overlap_add(t, ys, xs, h, w, tile)
