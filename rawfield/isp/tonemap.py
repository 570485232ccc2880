"""Tone mapping: scene-linear ``[0, inf)`` → display-linear ``[0, 1]`` (before the display encoding).

Registry :data:`TONEMAPS`:

- ``none``: identity (the encoder clips at 1).
- ``reinhard2002``: Reinhard et al. 2002, "Photographic tone reproduction", eq. 4 (extended, white
  point ``white``), applied to luminance (BT.709 weights) and scaled back to RGB.
- ``hable``: Hable 2010 "Uncharted 2" filmic curve (A..F = .15, .5, .1, .2, .02, .3; W = 11.2),
  clipped at the white point.
- ``aces_narkowicz2015``: Narkowicz 2015 fit of the ACES RRT+ODT (a=2.51, b=.03, c=2.43, d=.59, e=.14).
- ``shoulder``: the identity up to a knee ``k = min(0.5, white^-½)``, then a highlight shoulder
  that maps ``white`` (the scene value of the sensor's saturation) exactly to 1: in ``u = log2(x/k)``,
  ``g(u) = u / (1 + u (1/V − 1/U))`` with ``U = log2(white/k)``, ``V = log2(1/k)`` (slope 1 at the
  knee, so the midtones are untouched). Per channel. The ``auto`` setting of
  :class:`~rawfield.isp.config.PipelineConfig` used it before ``local`` (a global curve flattens a sky
  pushed over white: ``benchmarks/results/look_bench``).
- ``local``: highlight compression that keeps local contrast (a base/detail split of the log max-channel
  with a guided filter, only the base compressed, then a hue-preserving roll-off; :func:`local`) — not
  per-pixel. The default look (``auto``) of ``develop``, ``render`` and the viewer.
- ``agx``: Sobotka's AgX base (Wrensch 2023 minimal fit: inset matrix, log2 in [-12.47, 4.03] EV,
  6th-order contrast polynomial, outset, then display gamma 2.2 removed).

All but ``local`` are per-pixel; all are differentiable, and guarded for zeros and huge HDR values (no NaN,
finite grads).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import nn

from rawfield.errors import unknown_method
from rawfield.isp._util import check_image, compute_dtype

_LUMA = (0.2126, 0.7152, 0.0722)
_HDR_MAX = 1e6  # inputs above this are treated as this (beyond any display white)


def _prep(x: torch.Tensor, name: str) -> torch.Tensor:
    check_image(x, f"tonemap {name}", channels=3)
    return x.to(compute_dtype(x)).clamp(0.0, _HDR_MAX)


def none(x: torch.Tensor) -> torch.Tensor:
    """Identity on non-negative values."""
    return _prep(x, "none")


def reinhard2002(x: torch.Tensor, white: float = 4.0) -> torch.Tensor:
    """Extended Reinhard on luminance: ``Ld = L (1 + L / white²) / (1 + L)``; ``L = white`` → 1."""
    xf = _prep(x, "reinhard2002")
    w = torch.tensor(_LUMA, dtype=xf.dtype, device=xf.device)[:, None, None]
    lum = (xf * w).sum(-3, keepdim=True)
    ld = lum * (1.0 + lum / (white * white)) / (1.0 + lum)
    return xf * (ld / lum.clamp_min(1e-12))


def _hable_curve(x: torch.Tensor) -> torch.Tensor:
    a, b, c, d, e, f = 0.15, 0.50, 0.10, 0.20, 0.02, 0.30
    return (x * (a * x + c * b) + d * e) / (x * (a * x + b) + d * f) - e / f


def hable(x: torch.Tensor, exposure_bias: float = 2.0, white: float = 11.2) -> torch.Tensor:
    """Hable filmic: ``f(bias · x) / f(white)``."""
    xf = _prep(x, "hable")
    return (_hable_curve(exposure_bias * xf) / _hable_curve(torch.tensor(white, dtype=xf.dtype))).clamp(0.0, 1.0)


def aces_narkowicz2015(x: torch.Tensor) -> torch.Tensor:
    """Narkowicz 2015 ACES filmic fit, clipped to [0, 1]."""
    xf = _prep(x, "aces_narkowicz2015")
    return ((xf * (2.51 * xf + 0.03)) / (xf * (2.43 * xf + 0.59) + 0.14)).clamp(0.0, 1.0)


def shoulder(x: torch.Tensor, white: float = 1.0) -> torch.Tensor:
    """Highlight shoulder (module doc): ``[0, white]`` → ``[0, 1]``, identity below the knee; values at
    or above ``white`` map to 1. ``white`` ≤ 1 is a plain clip at 1."""
    return _shoulder_curve(_prep(x, "shoulder"), float(white))


def _shoulder_curve(xf: torch.Tensor, white: float) -> torch.Tensor:
    """:func:`shoulder` on prepared values of any shape."""
    if white <= 1.0:
        return xf.clamp(max=1.0)
    k = min(0.5, white**-0.5)
    big_u, big_v = math.log2(white / k), math.log2(1.0 / k)
    u = torch.log2(torch.clamp(xf, min=k) / k)  # 0 below the knee
    g = u / (1.0 + u * (1.0 / big_v - 1.0 / big_u))
    return torch.where(xf > k, k * torch.exp2(g), xf).clamp(max=1.0)


def _box(x: torch.Tensor, r: int) -> torch.Tensor:
    """Mean over a ``(2r+1)²`` window of ``x (..., H, W)``, edges replicated (cumulative sums: any ``r``)."""
    lead, (h, w) = x.shape[:-2], x.shape[-2:]
    p = torch.nn.functional.pad(x.reshape(-1, 1, h, w), (r + 1, r, r + 1, r), mode="replicate")
    c = p.cumsum(-1).cumsum(-2)
    k = 2 * r + 1
    s = c[..., k:, k:] - c[..., :-k, k:] - c[..., k:, :-k] + c[..., :-k, :-k]
    return (s / (k * k)).reshape(*lead, h, w)


def guided_filter(guide: torch.Tensor, src: torch.Tensor, radius: int, eps: float) -> torch.Tensor:
    """He et al. 2010, "Guided image filtering": the edge-preserving smoothing of ``src`` by ``guide``
    (both ``(..., H, W)``), window ``2·radius + 1``, regularisation ``eps`` (in the guide's units²)."""
    mg, ms = _box(guide, radius), _box(src, radius)
    cov = _box(guide * src, radius) - mg * ms
    var = _box(guide * guide, radius) - mg * mg
    a = cov / (var + eps)
    b = ms - a * mg
    return _box(a, radius) * guide + _box(b, radius)


from rawfield.isp.kernels.local import (  # noqa: E402  (torch-free: the fused develop reads them too)
    LOCAL_DETAIL,
    LOCAL_EPS,
    LOCAL_FLOOR,
    LOCAL_KNEE,
    LOCAL_TARGET,
    ROLLOFF_KNEE,
    ROLLOFF_TOP,
    knee_rule,
    knee_value,
)


def rolloff(x: torch.Tensor, knee: float = ROLLOFF_KNEE, top: float = ROLLOFF_TOP) -> torch.Tensor:
    """Hue-preserving soft clip of ``x (..., 3, H, W)``: where the largest channel ``m`` exceeds ``knee``, every
    channel is scaled by ``r(m) / m`` with ``r(m) = knee + (top − knee) tanh((m − knee) / (top − knee))`` (slope 1
    at the knee, ``r < top`` for every ``m``); below it the identity."""
    m = x.amax(-3, keepdim=True).clamp_min(1e-12)
    soft = knee + (top - knee) * torch.tanh((m - knee) / (top - knee))
    return x * torch.where(m > knee, soft / m, torch.ones_like(m))


def local(x: torch.Tensor, target: float = LOCAL_TARGET, detail: float = LOCAL_DETAIL,
          knee_stops: float = LOCAL_KNEE, floor: float = LOCAL_FLOOR) -> torch.Tensor:
    """Highlight compression that keeps local contrast: the default look (``auto``). Durand & Dorsey 2002's
    base/detail split on ``log2`` of each pixel's largest channel (so saturated skies fit too, not only
    their luminance): the base is :func:`guided_filter` of itself (He et al. 2010; window ~1/16 of the image,
    at ¼ resolution, upsampled), the detail the rest. Above a knee (:func:`~rawfield.isp.kernels.local.knee_rule`:
    ``knee_stops`` under the target, lower for a top far above white, and low enough that the shoulder's mean
    slope is at least ``floor``, :data:`~rawfield.isp.kernels.local.LOCAL_FLOOR`) the base
    goes through a rational shoulder in stops, ``g(u) = u / (1 + u (1/V − 1/U))`` (slope 1 at the knee), that
    maps the base's 99.5th percentile ``top`` (``U`` stops over the knee) to ``target`` (``V``); nothing is
    compressed when ``top ≤ target``. The detail rides on top, boosted where the base was compressed
    (``detail``; :data:`LOCAL_DETAIL`), every channel scaled alike, then :func:`rolloff`. Below the knee the
    image is unchanged (the mid-tones of a normal exposure; a sky far over white lowers the knee, and the
    mid-tones give back part of the brightening), so a sky pushed stops over white keeps its clouds where a
    global curve flattens them. ``x (..., 3, H, W)`` scene-linear ≥ 0 → display-linear ``[0, 1)``."""
    xf = _prep(x, "local")
    norm = xf.amax(-3).clamp_min(1e-8)  # (..., H, W)
    h, w = norm.shape[-2:]
    log_n = torch.log2(norm)
    f = 4 if min(h, w) >= 64 else 1
    flat = log_n.reshape(-1, 1, h, w)
    small = torch.nn.functional.avg_pool2d(flat, f, ceil_mode=True) if f > 1 else flat
    radius = max(1, round(max(small.shape[-2:]) / 32))
    base = guided_filter(small, small, radius, LOCAL_EPS)
    sub = base.reshape(-1)
    top_t = torch.quantile(sub[:: max(1, sub.numel() // 1_000_000)], 0.995)  # differentiable, as the rest
    top, big_v = float(top_t.detach()), math.log2(target)
    if f > 1:
        base = torch.nn.functional.interpolate(base, size=(h, w), mode="bilinear", align_corners=False)
    base = base.reshape(log_n.shape)
    if top <= big_v:  # nothing to compress
        return rolloff(xf)
    knee = knee_value(knee_rule(top, target, knee_stops, floor), top_t, target, knee_stops, floor)
    u_top, v_top = top_t - knee, big_v - knee
    u = (base - knee).clamp_min(0.0)
    den = 1.0 + u * (1.0 / v_top - 1.0 / u_top)
    gain = knee + u / den - base  # stops the base moves (0 below the knee)
    gain = torch.where(base > knee, gain, torch.zeros_like(gain))
    boost = detail * (1.0 - 1.0 / den**2)  # slope of g: 1/den²
    out_log = gain + boost * (log_n - base)
    return rolloff(xf * torch.exp2(out_log).unsqueeze(-3))


_AGX_INSET = ((0.842479062253094, 0.0784335999999992, 0.0792237451477643),
              (0.0423282422610123, 0.878468636469772, 0.0791661274605434),
              (0.0423756549057051, 0.0784336, 0.879142973793104))
_AGX_OUTSET = ((1.19687900512017, -0.0980208811401368, -0.0990297440797205),
               (-0.0528968517574562, 1.15190312990417, -0.0989611768448433),
               (-0.0529716355144438, -0.0980434501171241, 1.15107367264116))
_AGX_MIN_EV, _AGX_MAX_EV = -12.47393, 4.026069


def agx(x: torch.Tensor) -> torch.Tensor:
    """AgX base look (see module doc) → display-linear [0, 1]."""
    xf = _prep(x, "agx")
    inset = torch.tensor(_AGX_INSET, dtype=xf.dtype, device=xf.device)
    outset = torch.tensor(_AGX_OUTSET, dtype=xf.dtype, device=xf.device)
    v = torch.einsum("ij,...jhw->...ihw", inset, xf)
    v = torch.log2(v.clamp_min(2.0**_AGX_MIN_EV)).clamp(_AGX_MIN_EV, _AGX_MAX_EV)
    v = (v - _AGX_MIN_EV) / (_AGX_MAX_EV - _AGX_MIN_EV)
    v2 = v * v
    v4 = v2 * v2
    v = 15.5 * v4 * v2 - 40.14 * v4 * v + 31.96 * v4 - 6.868 * v2 * v + 0.4298 * v2 + 0.1191 * v - 0.00232
    v = torch.einsum("ij,...jhw->...ihw", outset, v)
    return v.clamp(1e-6, 1.0) ** 2.2


TONEMAPS: dict[str, Callable[..., torch.Tensor]] = {
    "none": none,
    "reinhard2002": reinhard2002,
    "hable": hable,
    "aces_narkowicz2015": aces_narkowicz2015,
    "agx": agx,
    "shoulder": shoulder,
    "local": local,
}


def tonemap(x: torch.Tensor, method: str = "none", **kwargs) -> torch.Tensor:
    """Dispatch to :data:`TONEMAPS`. ``x`` linear RGB ``(..., 3, H, W)``; unknown names raise."""
    try:
        fn = TONEMAPS[method]
    except KeyError:
        raise unknown_method("tonemap", method, list(TONEMAPS)) from None
    return fn(x, **kwargs)


class Tonemap(nn.Module):
    """Module twin of :func:`tonemap`."""

    def __init__(self, method: str = "none", **kwargs) -> None:
        super().__init__()
        if method not in TONEMAPS:
            raise unknown_method("tonemap", method, list(TONEMAPS))
        self.method, self.kwargs = method, kwargs

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return tonemap(x, self.method, **self.kwargs)
