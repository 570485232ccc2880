"""Volume rendering (Max 1995; Mildenhall et al. 2020, eq. 3), in the multinerf ``stepfun`` naming:

``t`` are interval *endpoints* ``(..., N+1)`` along each ray, ``sigma`` densities ``(..., N)`` and
``rgb`` colours ``(..., N, 3)`` of the N intervals, ``w`` the weights ``(..., N)``.

``alpha_i = 1 − exp(−σ_i δ_i)``, ``T_i = exp(−Σ_{j<i} σ_j δ_j)`` (computed as an exclusive cumulative
sum in log space: stable for σ up to 1e10 and for zero-length intervals), ``w_i = T_i α_i``,
``C = Σ w_i c_i``. ``acc = Σ w_i ≤ 1``; ``depth`` is the expected interval midpoint (``Σ w t̄ / acc``,
the far bound where nothing is hit).
"""

from __future__ import annotations

import torch

_MAX_OPTICAL_DEPTH = 1e4  # exp(-1e4) is 0 in every float format: clamping keeps gradients finite


def compute_weights(sigma: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(w, T)`` for densities ``(..., N)`` and endpoints ``(..., N+1)``."""
    delta = (t[..., 1:] - t[..., :-1]).clamp_min(0.0)
    tau = (sigma.clamp_min(0.0) * delta).clamp(max=_MAX_OPTICAL_DEPTH)
    acc_tau = torch.cumsum(tau, dim=-1)
    trans = torch.exp(-torch.cat([torch.zeros_like(acc_tau[..., :1]), acc_tau[..., :-1]], dim=-1))
    alpha = -torch.expm1(-tau)
    return trans * alpha, trans


def volume_render(sigma: torch.Tensor, rgb: torch.Tensor, t: torch.Tensor,
                  background: torch.Tensor | float | None = None,
                  depth_t: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Composite samples along rays.

    Args:
        sigma: ``(..., N)`` densities (1/units of t), any non-negative value (up to 1e10).
        rgb: ``(..., N, 3)`` linear colours (HDR, unbounded).
        t: ``(..., N+1)`` interval endpoints, non-decreasing.
        background: colour added with weight ``1 − acc`` (None: black).
        depth_t: ``(..., N+1)`` the same endpoints in the units ``depth`` is reported in (default ``t``;
            e.g. world distances where ``t`` measures optical length along a contracted ray).
    Returns:
        dict with ``rgb (..., 3)``, ``depth (...)``, ``acc (...)``, ``weights (..., N)``, ``trans (..., N)``.
    """
    w, trans = compute_weights(sigma, t)
    acc = w.sum(-1)
    colour = (w[..., None] * rgb).sum(-2)
    if background is not None:
        colour = colour + (1.0 - acc[..., None]) * torch.as_tensor(background, dtype=colour.dtype, device=colour.device)
    d = t if depth_t is None else depth_t
    mid = 0.5 * (d[..., 1:] + d[..., :-1])
    depth = ((w * mid).sum(-1) + (1.0 - acc).clamp_min(0) * d[..., -1]).clamp(d[..., 0], d[..., -1])
    return {"rgb": colour, "depth": depth, "acc": acc, "weights": w, "trans": trans}
