"""Tile alignment of a Bayer burst, coarse to fine (Hasinoff et al. 2016, "Burst photography for high
dynamic range and low-light imaging on mobile cameras", §4).

Conventions: a Bayer mosaic ``(H, W)`` is split into its four CFA planes ``(4, H/2, W/2)``
(:func:`to_planes`, row-major 2×2 sites); alignment runs on the 2×2-binned grey image (the planes'
mean), so a displacement of one *plane* pixel is two mosaic pixels and keeps the CFA phase.
Displacements are ``(ty, tx, 2)`` float (dy, dx) in plane pixels, one per reference tile of size
``tile`` at stride ``tile`` (the merge's half-overlapping tiles read the nearest ones).

Search (per level of a Gaussian pyramid of the grey image, downsampling ×2, ×4, ×4 as in HDR+):
every tile tries the ``(2r+1)²`` offsets around the upsampled coarser estimate (``r`` = 1 at the
finest level, which only refines); the cost is L2 at the coarse levels and L1 at the finest; the
finest level is refined to sub-pixel by fitting a 2D quadratic to the 3×3 L2 costs around the
minimum (HDR+ §4.2), or (``subpixel="lk"``) by Lucas–Kanade iterations on the tile's pixels
(:func:`refine_lk`, several times finer on texture); a tile keeps still unless its best move lowers
its cost by 2%. Ties (a flat
or clipped tile fits every offset) go to the smallest move. Torch, device-generic; not differentiable (an arg-min).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from rawfield.isp._filters import mirror


def to_planes(mosaic: torch.Tensor) -> torch.Tensor:
    """``(..., H, W)`` Bayer → ``(..., 4, H/2, W/2)`` CFA planes (sites (0,0), (0,1), (1,0), (1,1))."""
    h, w = mosaic.shape[-2] // 2 * 2, mosaic.shape[-1] // 2 * 2
    m = mosaic[..., :h, :w]
    return torch.stack([m[..., 0::2, 0::2], m[..., 0::2, 1::2], m[..., 1::2, 0::2], m[..., 1::2, 1::2]], -3)


def from_planes(planes: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`to_planes`: ``(..., 4, h, w)`` → ``(..., 2h, 2w)``."""
    *lead, c, h, w = planes.shape
    out = F.pixel_shuffle(planes.reshape(-1, c, h, w), 2)  # channel sy·2 + sx → pixel (2y + sy, 2x + sx)
    return out.reshape(*lead, 2 * h, 2 * w)


def _gauss_down(x: torch.Tensor, factor: int) -> torch.Tensor:
    """Blur (sampled Gaussian, σ = factor/2, radius 2σ, reflected borders) and decimate ``(N, 1, H, W)``
    by ``factor``, computing only the kept samples (sums of strided slices, rows then columns)."""
    if factor == 1:
        return x
    s = 0.5 * factor
    r = int(2 * s)
    k = [math.exp(-t * t / (2 * s * s)) for t in range(-r, r + 1)]  # on the host: no device syncs
    k = [v / sum(k) for v in k]
    x = mirror(x, r, r, r, r)  # torch's reflect, repeated on images smaller than the kernel
    h, w = x.shape[-2] - 2 * r, x.shape[-1] - 2 * r
    ho, wo = (h + factor - 1) // factor, (w + factor - 1) // factor
    # one channel: sums of strided slices beat a convolution (only the kept rows, then columns)
    y = sum(k[t] * x[..., t : t + factor * (ho - 1) + 1 : factor, :] for t in range(2 * r + 1))
    return sum(k[t] * y[..., t : t + factor * (wo - 1) + 1 : factor] for t in range(2 * r + 1))


def _tile_costs(ref: torch.Tensor, alt: torch.Tensor, base: torch.Tensor, tile: int, radius: int,
                norm: str) -> torch.Tensor:
    """Cost ``(M, ty, tx, 2r+1, 2r+1)`` of each tile of ``ref (H, W)`` against each of the alternates
    ``alt (M, H, W)`` at ``base (M, ty, tx, 2) + offset``.

    Each tile's search window ``(T+2r)²`` of ``alt`` is gathered once; L2 costs then come from a
    grouped correlation (``ΣR² − 2 ΣR·A + ΣA²``), L1 costs from slices of the windows."""
    h, w = ref.shape
    m = alt.shape[0]
    ty, tx = h // tile, w // tile
    n, span = ty * tx, tile + 2 * radius
    dev = ref.device
    ref_t = ref[: ty * tile, : tx * tile].reshape(ty, tile, tx, tile).permute(0, 2, 1, 3).reshape(n, tile, tile)
    if radius == 0 and not bool(base.any()):  # the cost of staying put: the alternate's own tiles, no gather
        alt_t = alt[:, : ty * tile, : tx * tile].reshape(m, ty, tile, tx, tile).transpose(2, 3)
        alt_t = alt_t.reshape(m, n, tile, tile)
        return (ref_t - alt_t).abs().sum((-1, -2)).reshape(m, ty, tx, 1, 1)
    pad = radius + int(base.abs().max().item()) + 1
    altp = F.pad(alt[:, None], (pad, pad, pad, pad), mode="replicate")[:, 0]
    oy = (torch.arange(ty, device=dev)[:, None] * tile + base[..., 0].long() - radius + pad).reshape(m, n)
    ox = (torch.arange(tx, device=dev)[None, :] * tile + base[..., 1].long() - radius + pad).reshape(m, n)
    windows = altp.unfold(1, span, 1).unfold(2, span, 1)  # a view (M, H', W', span, span): gathering whole
    win = windows[torch.arange(m, device=dev)[:, None], oy, ox]  # windows is 3x faster than pixels (M, n, span, span)
    if norm == "l2":
        cross = F.conv2d(win, ref_t[:, None], groups=n)  # (M, n, 2r+1, 2r+1)
        box = F.conv2d(win * win, torch.ones(n, 1, tile, tile, device=dev, dtype=win.dtype), groups=n)
        costs = (ref_t * ref_t).sum((-1, -2))[:, None, None] - 2 * cross + box
    else:
        costs = ref.new_empty(m, n, 2 * radius + 1, 2 * radius + 1)
        buf = ref.new_empty(m, n, tile, tile)  # one buffer for every offset: no large temporaries
        for a in range(2 * radius + 1):
            for b in range(2 * radius + 1):
                torch.sub(ref_t, win[:, :, a : a + tile, b : b + tile], out=buf)
                costs[:, :, a, b] = buf.abs_().sum((-1, -2))
    return costs.reshape(m, ty, tx, 2 * radius + 1, 2 * radius + 1)


def _subpixel(costs: torch.Tensor, best: torch.Tensor, radius: int) -> torch.Tensor:
    """Sub-pixel offset ``(..., 2)`` in [-0.5, 0.5] from a 2D quadratic fit to the 3×3 costs ``(..., 2r+1,
    2r+1)`` around the integer minimum ``best (..., 2)`` (least squares, as HDR+ §4.2); 0 at the search border."""
    lead = costs.shape[:-2]
    costs = costs.reshape(-1, *costs.shape[-2:])
    best = best.reshape(-1, 2)
    by, bx = best[..., 0] + radius, best[..., 1] + radius
    inside = (by > 0) & (by < 2 * radius) & (bx > 0) & (bx < 2 * radius)
    byc, bxc = by.clamp(1, 2 * radius - 1), bx.clamp(1, 2 * radius - 1)
    off = torch.arange(-1, 2, device=costs.device)
    ii = torch.arange(costs.shape[0], device=costs.device)[:, None, None]
    patch = costs[ii, (byc[:, None, None] + off[:, None]), (bxc[:, None, None] + off[None, :])]  # (L, 3, 3)
    y, x = torch.meshgrid(off.to(costs), off.to(costs), indexing="ij")
    basis = torch.stack([x * x, y * y, x * y, x, y, torch.ones_like(x)], -1).reshape(9, 6)  # f = a x² + b y² + ...
    coef = (torch.linalg.pinv(basis.double()) @ patch.reshape(-1, 9, 1).double())[..., 0]  # (L, 6)
    a, b, c, d, e = coef[..., 0], coef[..., 1], coef[..., 2], coef[..., 3], coef[..., 4]
    det = 4 * a * b - c * c
    ok = inside & (det > 1e-12) & (a > 0) & (b > 0)
    sx = torch.where(ok, (c * e - 2 * b * d) / det.clamp_min(1e-12), torch.zeros_like(a))
    sy = torch.where(ok, (c * d - 2 * a * e) / det.clamp_min(1e-12), torch.zeros_like(a))
    return torch.stack([sy, sx], -1).clamp(-0.5, 0.5).to(costs.dtype).reshape(*lead, 2)


LK_BLUR = 0.5
"""σ (plane px) of the Gaussian both images are blurred by before Lucas–Kanade: the 2×2-binned grey of a
mosaic aliases fine detail, which then moves unlike the scene and biases the estimate (kodim06 at ISO 3200:
a frame's median error 0.26 px unblurred); chosen on kodim10/13/20 (``benchmarks/merge_alignment.py``)."""


def _blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable sampled Gaussian (radius ⌈2σ⌉, replicated borders) of ``x (..., H, W)``."""
    r = math.ceil(2 * sigma)
    k = torch.tensor([math.exp(-t * t / (2 * sigma * sigma)) for t in range(-r, r + 1)], dtype=x.dtype,
                     device=x.device)
    k = k / k.sum()
    y = F.pad(x.reshape(-1, 1, *x.shape[-2:]), (r, r, r, r), mode="replicate")
    y = F.conv2d(F.conv2d(y, k.view(1, 1, 1, -1)), k.view(1, 1, -1, 1))
    return y.reshape(x.shape)


def refine_lk(reference: torch.Tensor, alternate: torch.Tensor, disp: torch.Tensor, tile: int,
              iterations: int = 3, max_step: float = 0.75, blur: float = LK_BLUR) -> torch.Tensor:
    """Gauss–Newton (Lucas–Kanade, inverse compositional) refinement of tile displacements ``disp
    (M, ty, tx, 2)`` (plane px) so that ``alternate[m](p + d) ≈ reference(p)`` over each tile, for
    ``reference (H, W)`` and ``alternate (M, H, W)``: per iteration
    the alternate is resampled at ``p + d`` and each tile solves the 2×2 normal equations of the
    reference's gradients (steps clipped to ``max_step``; a tile without texture in two directions
    keeps its estimate). Resampling is bilinear: bicubic's phase error pulls the estimate ~0.03 plane
    px toward whole pixels (measured on exact Fourier shifts), bilinear's < 0.01. Finer than the
    quadratic fit on the costs (median error 0.03–0.04 against 0.06–0.11 mosaic px on Kodak image 1
    under handheld shake), which matters where the scene holds detail near the sampling rate. Both images are
    first blurred by a Gaussian of σ = ``blur`` plane px (:data:`LK_BLUR`; 0 = not)."""
    if blur > 0:  # against the binned grey's aliasing (LK_BLUR)
        reference, alternate = _blur(reference.float(), blur), _blur(alternate.float(), blur)
    h, w = reference.shape
    m, ty, tx = disp.shape[:3]
    hh, ww = ty * tile, tx * tile
    ref = reference[:hh, :ww].float()
    gy = torch.zeros_like(ref)
    gx = torch.zeros_like(ref)
    gy[1:-1] = (ref[2:] - ref[:-2]) / 2
    gx[:, 1:-1] = (ref[:, 2:] - ref[:, :-2]) / 2

    def tiles(x: torch.Tensor) -> torch.Tensor:
        return x.reshape(*x.shape[:-2], ty, tile, tx, tile).sum((-3, -1))

    sxx, syy, sxy = tiles(gx * gx), tiles(gy * gy), tiles(gx * gy)
    det = sxx * syy - sxy * sxy
    ok = det > 1e-3 * (sxx + syy).square().clamp_min(1e-30)  # textured in two directions

    def per_tile(x: torch.Tensor) -> torch.Tensor:  # (hh, ww) → (ty, tx, T, T)
        return x.reshape(ty, tile, tx, tile).transpose(1, 2)

    ref_t, gx_t, gy_t = per_tile(ref), per_tile(gx), per_tile(gy)
    d = disp.clone().float()
    # each tile's (T+1)² window of the alternate at its whole move, bilinear in the sub-pixel part (the
    # replicated border equals grid_sample's border clamping); no full-resolution sampling grid
    pad = int(d.abs().max().item() + max_step * iterations) + 2
    altp = F.pad(alternate.float()[:, None], (pad, pad, pad, pad), mode="replicate")[:, 0]
    windows = altp.unfold(1, tile + 1, 1).unfold(2, tile + 1, 1)  # a view (M, H', W', T+1, T+1)
    frame = torch.arange(m, device=ref.device)[:, None, None]
    oy = torch.arange(ty, device=ref.device)[:, None] * tile + pad
    ox = torch.arange(tx, device=ref.device)[None, :] * tile + pad
    for _ in range(iterations):
        whole = torch.floor(d)
        f = (d - whole)[..., None, None]  # (M, ty, tx, 2, 1, 1)
        win = windows[frame, oy + whole[..., 0].long(), ox + whole[..., 1].long()]  # (M, ty, tx, T+1, T+1)
        rows = torch.lerp(win[..., :tile], win[..., 1:], f[..., 1, :, :])
        e = torch.lerp(rows[..., :tile, :], rows[..., 1:, :], f[..., 0, :, :]) - ref_t
        bx, by = (gx_t * e).sum((-1, -2)), (gy_t * e).sum((-1, -2))
        step_x = -(syy * bx - sxy * by) / det.clamp_min(1e-30)
        step_y = -(sxx * by - sxy * bx) / det.clamp_min(1e-30)
        step = torch.stack([step_y, step_x], -1).clamp(-max_step, max_step)
        d = torch.where(ok[..., None], d + step, d)
    return d.to(disp.dtype)


def robust_affine(disp: torch.Tensor, mask: torch.Tensor | None = None, iterations: int = 6) -> torch.Tensor:
    """The affine motion field ``d = A·(y, x, 1)`` that best explains tile displacements ``disp (ty, tx, 2)``
    (over the tiles ``mask (ty, tx)`` marks, all by default), fitted by least squares with outliers dropped
    (residual above 2.5 robust σ, at least 0.5 px): a camera's motion between two frames without the tiles
    whose search was won by noise, clipping or a moving object. Returns the field at every tile."""
    ty, tx = disp.shape[:2]
    dev = disp.device
    yy, xx = torch.meshgrid(torch.arange(ty, dtype=torch.float64, device=dev),
                            torch.arange(tx, dtype=torch.float64, device=dev), indexing="ij")
    a = torch.stack([yy.reshape(-1), xx.reshape(-1), torch.ones(ty * tx, dtype=torch.float64, device=dev)], 1)
    d = disp.reshape(-1, 2).double()
    use = torch.ones(ty * tx, dtype=torch.bool, device=dev) if mask is None else mask.reshape(-1)
    if int(use.sum()) < 3:  # nothing to fit: the median move of whatever there is
        return disp.reshape(-1, 2).median(0).values.expand(ty, tx, 2).clone()
    med = d[use].median(0).values
    keep = use & ((d - med).norm(dim=1) <= 3.0)  # start near the median move
    fit = med.expand_as(d)
    for _ in range(iterations):
        if int(keep.sum()) < 3:
            break
        coef = torch.linalg.lstsq(a[keep], d[keep]).solution
        fit = a @ coef
        r = (d - fit).norm(dim=1)
        keep = use & (r <= max(2.5 * 1.4826 * float(r[keep].median()), 0.5))
    return fit.reshape(ty, tx, 2).to(disp.dtype)


def _neighbour_median(disp: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per tile, the component-wise median of the ``mask``ed tiles among its 3×3 neighbours (itself
    included) ``(M, ty, tx, 2)`` and how many there were ``(M, ty, tx)``."""
    m, ty, tx = mask.shape
    d = torch.where(mask[..., None], disp, torch.full_like(disp, float("nan"))).permute(0, 3, 1, 2)
    d = F.pad(d, (1, 1, 1, 1), value=float("nan"))
    nb = d.unfold(2, 3, 1).unfold(3, 3, 1).reshape(m, 2, ty, tx, 9)  # (M, 2, ty, tx, 9)
    return nb.nanmedian(-1).values.permute(0, 2, 3, 1), (~nb[:, 0].isnan()).sum(-1)


def regularise(disp: torch.Tensor, reliable: torch.Tensor, outlier: float = 0.75, snap: float = 0.5) -> torch.Tensor:
    """A displacement field without outlier tiles: ``disp (M, ty, tx, 2)`` (plane px) and ``reliable (M, ty,
    tx)`` (tiles with texture in two directions) → the field where each reliable tile that agrees with the
    median of its reliable 3×3 neighbours (within ``outlier`` plane px) keeps its move; every other tile takes
    that median when at least 3 reliable neighbours agree on it, else the frame's robust affine fit
    (:func:`robust_affine`; a camera's motion). Flat, clipped and noise-won tiles so follow the camera
    instead of staying put, and a local move (parallax, a moving object) seen by several tiles stays. Last,
    a tile within ``snap`` plane px of the affine fit takes the fit: where the camera's motion explains
    the tile, the fit over hundreds of tiles is far less noisy than the tile's own estimate."""
    med, count = _neighbour_median(disp, reliable)
    agrees = reliable & ((disp - med).norm(dim=-1) <= outlier) & (count >= 2)
    med2, count2 = _neighbour_median(disp, agrees)
    out = disp.clone()
    for z in range(disp.shape[0]):
        fit = robust_affine(disp[z], agrees[z])
        fill = torch.where((count2[z] >= 3)[..., None], med2[z], fit)
        out[z] = torch.where(agrees[z][..., None], disp[z], fill)
        near = (out[z] - fit).norm(dim=-1) <= snap
        out[z] = torch.where(near[..., None], fit, out[z])
    return out


FLOOR = 2.0
"""Structure-tensor floor of :func:`tile_texture`, in units of the noise's own contribution: the signal's
smaller eigenvalue at least equals the noise's."""


def tile_texture(reference: torch.Tensor, tile: int, noise_var: torch.Tensor | float) -> torch.Tensor:
    """Whether each ``tile``×``tile`` tile of the grey ``reference (H, W)`` can be aligned in two directions:
    the smaller eigenvalue of its structure tensor (central differences) exceeds :data:`FLOOR`× what noise of variance
    ``noise_var`` (scalar or per tile ``(ty, tx)``) alone gives (``T² σ²/2``) → ``(ty, tx)`` bool."""
    ty, tx = reference.shape[0] // tile, reference.shape[1] // tile
    ref = reference[: ty * tile, : tx * tile].float()
    gy, gx = torch.zeros_like(ref), torch.zeros_like(ref)
    gy[1:-1] = (ref[2:] - ref[:-2]) / 2
    gx[:, 1:-1] = (ref[:, 2:] - ref[:, :-2]) / 2

    def tiles(x: torch.Tensor) -> torch.Tensor:
        return x.reshape(ty, tile, tx, tile).sum((-3, -1))

    sxx, syy, sxy = tiles(gx * gx), tiles(gy * gy), tiles(gx * gy)
    tr, det = sxx + syy, sxx * syy - sxy * sxy
    lam = 0.5 * (tr - torch.sqrt((tr * tr - 4 * det).clamp_min(0)))
    return lam > FLOOR * tile * tile * torch.as_tensor(noise_var, device=ref.device) / 2


def align_tiles(reference: torch.Tensor, alternate: torch.Tensor, *, tile: int = 16, radius: int = 4,
                factors: tuple[int, ...] = (1, 2, 4, 4), subpixel: bool | str = True,
                keep_margin: float = 0.02, noise: tuple[float, float] | None = None,
                regular: bool = True) -> torch.Tensor:
    """Displacements ``(H//tile, W//tile, 2)`` (dy, dx, plane pixels) that map each ``tile``×``tile``
    tile of the grey ``reference (H, W)`` onto ``alternate (H, W)`` (module doc); ``alternate (M, H,
    W)`` aligns M frames at once (one pyramid of the reference, batched searches) → ``(M, ty, tx, 2)``.
    A tile whose best move lowers its L1 cost by less than ``keep_margin`` against no move stays put.
    ``regular``: the found field then loses its outlier tiles (:func:`regularise`; flat tiles, as
    :func:`tile_texture` finds them under the grey image's noise ``noise = (shot, read)`` — variance
    ``shot·x + read`` — or, without it, the noise Immerkær's estimate finds in the reference, follow
    their neighbours or the camera's affine motion)."""
    single = alternate.ndim == 2
    reference = reference.detach()  # an arg-min: no gradient to carry (and the costs reuse buffers in place)
    alts = (alternate[None] if single else alternate).detach()
    m = alts.shape[0]
    pyr_r, pyr_a = [reference[None, None].float()], [alts[:, None].float()]
    for f in factors[1:]:
        pyr_r.append(_gauss_down(pyr_r[-1], f))
        pyr_a.append(_gauss_down(pyr_a[-1], f))
    disp, t_prev = None, 1
    for level in range(len(factors) - 1, -1, -1):
        r, a = pyr_r[level][0, 0], pyr_a[level][:, 0]
        t = tile if level == 0 else max(tile // 2, 8)
        ty, tx = r.shape[0] // t, r.shape[1] // t
        if ty == 0 or tx == 0:
            continue
        if disp is None:
            base = torch.zeros(m, ty, tx, 2, device=r.device)
        else:  # the coarser estimate, scaled up, read by each tile's centre
            up = factors[level + 1]  # this level's pixels per coarser-level pixel
            iy = (((torch.arange(ty, device=r.device) + 0.5) * t / up) // t_prev).long().clamp(0, disp.shape[1] - 1)
            ix = (((torch.arange(tx, device=r.device) + 0.5) * t / up) // t_prev).long().clamp(0, disp.shape[2] - 1)
            base = (disp[:, iy][:, :, ix] * up).round()
        rad = 1 if level == 0 and len(factors) > 1 else radius  # the finest level refines by ±1 (HDR+)
        costs = _tile_costs(r, a, base, t, rad, "l1" if level == 0 else "l2")
        # ties (flat or clipped tiles, where every offset fits) go to the smallest move
        off = torch.arange(-rad, rad + 1, device=r.device, dtype=costs.dtype)
        tie = 1.0 + 1e-4 * (off[:, None] ** 2 + off[None, :] ** 2)
        flat = (costs * tie + 1e-12 * tie).reshape(m, ty, tx, -1).argmin(-1)
        best = torch.stack([flat // (2 * rad + 1) - rad, flat % (2 * rad + 1) - rad], -1)
        disp, t_prev = base + best.to(base), t
        if level == 0:  # a move must earn its keep: no clear gain over staying put (noise, flat or clipped
            # tiles) keeps the tile where it is
            zero = _tile_costs(r, a, torch.zeros_like(disp), t, 0, "l1")[..., 0, 0]
            found = costs.reshape(m, ty, tx, -1).gather(-1, flat[..., None])[..., 0]
            still = found > (1.0 - keep_margin) * zero
            disp = torch.where(still[..., None], torch.zeros_like(disp), disp)
            best = torch.where(still[..., None], torch.zeros_like(best), best)
        if level == 0 and subpixel == "lk":
            disp = refine_lk(r, a, disp, t)
        elif level == 0 and subpixel:  # the quadratic fit on L2 costs around the L1 minimum (HDR+ §4.2)
            l2 = _tile_costs(r, a, disp, t, 1, "l2")
            disp = disp + _subpixel(l2, torch.zeros_like(best), 1)
        if level == 0 and regular:
            if noise is None:
                from rawfield.isp.noise import noise_sigma

                var: torch.Tensor | float = noise_sigma(r[None]) ** 2
            else:
                mean = r[: ty * t, : tx * t].reshape(ty, t, tx, t).mean((1, 3)).clamp_min(0)
                var = noise[0] * mean + noise[1]
            disp = regularise(disp, tile_texture(r, t, var).expand(m, ty, tx))
    return disp[0] if single else disp
