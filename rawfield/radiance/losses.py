"""Training losses on linear raw (RawNeRF, Mildenhall et al. 2022 §3.1) and baselines.

``pred``/``target`` are ``(R, 3)`` linear colours, ``mask`` ``(R, 3)`` selects the measured Bayer
channel of each ray (all ones for LinearRaw data).
"""

from __future__ import annotations

import torch


def _masked_mean(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    if mask is None:
        return x.mean()
    m = mask.to(x.dtype)
    return (x * m).sum() / m.sum().clamp_min(1.0)


def rawnerf_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None,
                 eps: float = 1e-3) -> torch.Tensor:
    """RawNeRF's weighted L2 (eq. 7): ``((min(ŷ, 1) − y) / (sg(min(ŷ, 1)) + eps))²``, the
    gradient-equivalent of an L2 loss on a log tone curve; the render is clipped at 1 (the white
    level) because saturated target pixels carry no information above it."""
    clipped = pred.clamp(max=1.0)
    w = 1.0 / (clipped.detach().clamp_min(0.0) + eps)
    return _masked_mean(((clipped - target) * w) ** 2, mask)


def noise_nll_loss(pred: torch.Tensor, target: torch.Tensor, noise, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Negative log-likelihood of the noisy raw target under the sensor noise model, per channel
    ``var = a·x + b`` at the render, our addition to RawNeRF; the render is clipped at 1 as in
    :func:`rawnerf_loss`. ``noise``: a :class:`rawfield.isp.noise.NoiseModel` (all rays), or
    ``(a, b)`` tensors broadcastable to ``pred`` (e.g. ``(R, 3)``: each ray's frame's model). Its gradient
    scales as 1/σ²: the trainer multiplies it by :func:`nll_reference_variance` (``RadianceConfig.nll_scale``)."""
    clipped = pred.clamp(max=1.0)
    if isinstance(noise, tuple):
        a, b = (t.to(pred.dtype) for t in noise)
    else:
        a = torch.tensor(noise.shot, dtype=pred.dtype, device=pred.device)
        b = torch.tensor(noise.read, dtype=pred.dtype, device=pred.device)
    var = (a * clipped.clamp_min(0.0) + b).clamp_min(1e-10)
    nll = 0.5 * ((clipped - target) ** 2 / var + torch.log(var))
    return _masked_mean(nll, mask)


def nll_reference_variance(targets: torch.Tensor, masks: torch.Tensor, gains: torch.Tensor, shot: torch.Tensor,
                           read: torch.Tensor, noise_id: torch.Tensor, max_rays: int = 1 << 20) -> float:
    """Median noise variance of the measured training samples in rendered units (the gain-1 scale the
    field renders in): ``median((a·max(y, 0) + b) / g²)`` over ``targets (R, 3)`` where ``masks (R, 3)``,
    with each ray's gain ``gains (R,)`` and its noise model's row ``noise_id (R,)`` of ``shot``, ``read``
    ``(K, 3)``; at most ``max_rays`` rays, evenly strided. :func:`noise_nll_loss` × this is an L2 on the
    frames brightened by their gains, with the likelihood's relative weights (``RadianceConfig.nll_scale``)."""
    step = max(1, targets.shape[0] // max_rays)
    y, m, g, k = targets[::step], masks[::step] > 0, gains[::step, None], noise_id[::step]
    var = (shot[k] * y.clamp_min(0.0) + read[k]) / g.square()
    return float(var[m].float().median()) if bool(m.any()) else 1.0


def ldr_l2_loss(pred_ldr: torch.Tensor, target_ldr: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Plain L2 on tonemapped 8-bit-style images in [0, 1] (the "LDR NeRF" baseline)."""
    return _masked_mean((pred_ldr - target_ldr) ** 2, mask)


def srgb_l2_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """L2 between the sRGB encodings of the linear render (clipped to [0, 1]) and target (NeRF's loss on
    8-bit images, Mildenhall et al. 2020: for display-referred inputs it is the error the 8-bit PSNR counts,
    while the field stays linear, so EV and tonemap still apply)."""
    from rawfield.isp.encode import ENCODINGS

    enc = ENCODINGS["srgb"][0]
    return _masked_mean((enc(pred.clamp(0, 1)) - enc(target.clamp(0, 1))) ** 2, mask)


def observed_psnr(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """PSNR (dB, peak 1, a 0-dim tensor on the device: no host sync) over the measured channels
    only (``mask``), unclamped — the unmeasured Bayer channels of a ray say nothing about the render."""
    mse = (((pred - target) * mask) ** 2).sum() / mask.sum().clamp_min(1.0)
    return -10.0 * torch.log10(mse.clamp_min(1e-20))


def distortion_loss(weights: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """mip-NeRF 360's distortion regulariser (Barron et al. 2022, eq. 15), mean over rays:
    ``Σ_ij w_i w_j |m_i − m_j| + ⅓ Σ_i w_i² (s_{i+1} − s_i)`` with ``weights (R, N)`` and the interval
    endpoints ``s (R, N+1)`` in normalised ray distance ([0, 1], non-decreasing), ``m`` the midpoints.
    It is smallest when each ray's weight gathers in one short interval: it removes the fog and
    floaters an unbounded scene grows. The pairwise sum in O(N) with cumulative sums (the midpoints
    are sorted: ``Σ_ij = 2 Σ_i w_i (m_i W_<i − S_<i)``)."""
    mid = 0.5 * (s[..., 1:] + s[..., :-1])
    wm = weights * mid
    w_before = torch.cumsum(weights, -1) - weights
    wm_before = torch.cumsum(wm, -1) - wm
    inter = 2.0 * (weights * (mid * w_before - wm_before)).sum(-1)
    intra = (weights**2 * (s[..., 1:] - s[..., :-1])).sum(-1) / 3.0
    return (inter + intra).mean()


def grid_tv(planes: torch.Tensor, lines: torch.Tensor, line_ratio: float = 0.1) -> torch.Tensor:
    """Total variation of a TensoRF VM grid (Chen et al. 2022 §4.3): the mean squared difference of
    neighbouring cells of ``planes (3, C, R, R)`` along both axes, plus ``line_ratio`` × that of
    ``lines (3, C, R, 1)`` along theirs. It pulls neighbouring features together, so a field explains
    real views with smooth geometry rather than view-specific floaters."""
    dy = (planes[..., 1:, :] - planes[..., :-1, :]).square().mean()
    dx = (planes[..., :, 1:] - planes[..., :, :-1]).square().mean()
    dl = (lines[..., 1:, :] - lines[..., :-1, :]).square().mean()
    return dx + dy + line_ratio * dl


def _rawnerf(pred, target, mask, noise, cfg):
    return rawnerf_loss(pred, target, mask, eps=cfg.rawnerf_eps)


def _nll(pred, target, mask, noise, cfg):
    return noise_nll_loss(pred, target, noise, mask)


def _l2(pred, target, mask, noise, cfg):
    return ldr_l2_loss(pred.clamp(0, 1), target, mask)


def _srgb(pred, target, mask, noise, cfg):
    return srgb_l2_loss(pred, target, mask)


LOSSES = {"rawnerf": _rawnerf, "nll": _nll, "l2": _l2, "srgb": _srgb}
"""Loss name → ``f(pred (R, 3), target (R, 3), mask (R, 3), noise, cfg) -> scalar`` (``cfg`` the
:class:`~rawfield.radiance.config.RadianceConfig`: ``rawnerf`` reads its ε); ``nll`` needs the
noise model (:class:`rawfield.isp.noise.NoiseModel`), ``l2`` clips the render to [0, 1] (LDR), ``srgb`` compares
sRGB encodings (8-bit image inputs)."""
