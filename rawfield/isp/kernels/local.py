"""The fused develop's ``local`` tone operator without torch (the fast path never imports it): the same
computation as :func:`rawfield.isp.tonemap.local` (a test holds them equal) on a kernel's linear ``(H, W, 3)``
float32 output, then the display encoding and quantisation through :func:`.tone.tone_lut`. :func:`local_encode`
runs it in numba (:mod:`.local_nb`: two passes over the frame) or in numpy (:func:`local_display`)."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

LOCAL_EPS = 0.25
"""Edge threshold of the base (log2 variance, stops²): structure with less contrast than about ±½ stop over the
window is detail (kept), more is an edge (the base follows it: no halo)."""
LOCAL_TARGET = 0.5
"""Display-linear level the brightest base (its 99.5th percentile) maps to: headroom above it for the detail
riding on top (chosen on Kodak 08, 09, 10 and 12, not the look benchmark's images)."""
LOCAL_DETAIL = 3.0
"""Detail boost where the base is compressed: the detail is scaled by ``1 + LOCAL_DETAIL · (1 − slope)``,
``slope`` the base curve's local slope (1 where nothing is compressed). This and the next two were chosen by
``benchmarks/look_tune.py`` on its tuning images."""
LOCAL_KNEE = 2.0
"""Stops under the target where the base's shoulder starts (:func:`knee_rule`; lower for a top far above
white, or where :data:`LOCAL_FLOOR` asks)."""
LOCAL_FLOOR = 0.7
"""The least mean slope of the base's shoulder (output stops per input stop between the knee and the top): the knee
moves down until ``(log2(target) − knee) / (top − knee) ≥ LOCAL_FLOOR`` (:func:`knee_rule`), so a sky pushed far
over white keeps at least this share of its large-scale contrast, and the mid-tones give back part of a high
BaselineExposure's brightening instead (0: the fixed knee alone). Chosen by ``benchmarks/look_tune.py --stage
floor`` (the largest minimum ratio on its eight tuning images)."""
ROLLOFF_KNEE, ROLLOFF_TOP = 0.9, 0.995
"""The last step: the largest channel above ``ROLLOFF_KNEE`` rolls off (tanh) towards ``ROLLOFF_TOP``, all
channels scaled alike (hue kept): nothing reaches white, nothing clips."""


def _box(x: np.ndarray, r: int) -> np.ndarray:
    """Mean over a ``(2r+1)²`` window of ``x (H, W)``, edges replicated (cumulative sums), as
    :func:`rawfield.isp.tonemap._box`."""
    p = np.pad(x, ((r + 1, r), (r + 1, r)), mode="edge").astype(np.float64)
    c = p.cumsum(0).cumsum(1)
    k = 2 * r + 1
    return ((c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]) / (k * k)).astype(x.dtype)


def _guided(x: np.ndarray, radius: int, eps: float) -> np.ndarray:
    """He et al. 2010's guided filter of ``x`` by itself (:func:`rawfield.isp.tonemap.guided_filter`)."""
    m = _box(x, radius)
    var = _box(x * x, radius) - m * m
    a = var / (var + eps)
    b = m - a * m
    return _box(a, radius) * x + _box(b, radius)


def _pool(x: np.ndarray, f: int) -> np.ndarray:
    """``f×f`` mean pooling, a partial last window averaged over its pixels (torch's ``ceil_mode``)."""
    h, w = x.shape
    hh, ww = -(-h // f), -(-w // f)
    p = np.zeros((hh * f, ww * f), np.float64)
    n = np.zeros_like(p)
    p[:h, :w], n[:h, :w] = x, 1.0
    s = p.reshape(hh, f, ww, f).sum((1, 3))
    return (s / n.reshape(hh, f, ww, f).sum((1, 3))).astype(x.dtype)


def _upsample(x: np.ndarray, h: int, w: int) -> np.ndarray:
    """Bilinear resize of ``x (h0, w0)`` to ``(h, w)``, half-pixel centres (torch's ``align_corners=False``)."""

    def axis(n_in: int, n_out: int):
        pos = np.clip((np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5, 0.0, None)
        i0 = np.minimum(np.floor(pos).astype(np.int64), n_in - 1)
        i1 = np.minimum(i0 + 1, n_in - 1)
        return i0, i1, (pos - i0).astype(x.dtype)

    r0, r1, fr = axis(x.shape[0], h)
    c0, c1, fc = axis(x.shape[1], w)
    rows = x[r0] * (1 - fr)[:, None] + x[r1] * fr[:, None]
    return rows[:, c0] * (1 - fc)[None] + rows[:, c1] * fc[None]


def knee_rule(top: float, target: float, knee_stops: float = LOCAL_KNEE,
              floor: float = LOCAL_FLOOR) -> Literal["fixed", "half", "floor"]:
    """Which knee the shoulder takes (shared by :func:`rawfield.isp.tonemap.local` and its twin here), for a base
    whose 99.5th percentile is ``top`` stops (``> log2(target)``): the lowest of ``fixed`` = ``log2(target) −
    knee_stops``, ``half`` = ``−top / 2`` (a top far above white) and ``floor`` = ``(log2(target) − floor · top) /
    (1 − floor)`` (the knee at which the shoulder's mean slope is ``floor``; ``0 ≤ floor < 1``)."""
    if not 0.0 <= floor < 1.0:
        raise ValueError(f"the shoulder's floor must be in [0, 1), got {floor}")
    big_v = math.log2(target)
    knees = {"fixed": big_v - knee_stops, "half": -0.5 * top, "floor": (big_v - floor * top) / (1.0 - floor)}
    return min(knees, key=lambda k: (knees[k], k != "fixed"))


def knee_value(rule: Literal["fixed", "half", "floor"], top, target: float, knee_stops: float, floor: float):
    """The knee in stops for :func:`knee_rule`'s answer; ``top`` a float or a tensor (the torch operator keeps the
    knee differentiable in it)."""
    big_v = math.log2(target)
    if rule == "fixed":
        return big_v - knee_stops
    return -0.5 * top if rule == "half" else (big_v - floor * top) / (1.0 - floor)


def _operator(small: np.ndarray, target: float = LOCAL_TARGET, knee_stops: float = LOCAL_KNEE,
              floor: float = LOCAL_FLOOR) -> tuple[np.ndarray, bool, float, float]:
    """The base (guided filter of the pooled log2 max-channel ``small``) and the curve's constants:
    ``(base, compress, knee, c)`` with ``c = 1/V − 1/U`` (:func:`rawfield.isp.tonemap.local`)."""
    radius = max(1, round(max(small.shape) / 32))
    base = _guided(small, radius, LOCAL_EPS)
    sub = base.reshape(-1)
    top = float(np.quantile(sub[:: max(1, sub.size // 1_000_000)].astype(np.float32), 0.995))
    big_v = math.log2(target)
    if top <= big_v:
        return base, False, 0.0, 0.0
    knee = knee_value(knee_rule(top, target, knee_stops, floor), top, target, knee_stops, floor)
    return base, True, knee, 1.0 / (big_v - knee) - 1.0 / (top - knee)


def local_encode(lin: np.ndarray, encoding: str, bits: int, jit: bool = True) -> np.ndarray:
    """``lin (H, W, 3)`` float32 scene-linear → the default look's quantised display image ``(H, W, 3)``
    (uint8 / uint16 for ``bits`` 8 / 16): numba (``jit``) or numpy."""
    if not jit:
        return encode_lut(local_display(lin), encoding, bits)
    from rawfield.isp.kernels import local_nb
    from rawfield.isp.kernels.tone import tone_lut

    lin = np.ascontiguousarray(lin, dtype=np.float32)
    h, w = lin.shape[:2]
    f = 4 if min(h, w) >= 64 else 1
    small = np.empty((-(-h // f), -(-w // f)), np.float32)
    local_nb.pool_logmax(lin, f, small)
    base, compress, knee, c = _operator(small)
    lut, _ = tone_lut("none", encoding, bits)
    out = np.empty((h, w, 3), lut.dtype)
    local_nb.apply_local(lin, np.ascontiguousarray(base, dtype=np.float32), compress, knee, c, LOCAL_DETAIL,
                         ROLLOFF_KNEE, ROLLOFF_TOP, lut, out)
    return out


def local_display(lin: np.ndarray, target: float = LOCAL_TARGET, detail: float = LOCAL_DETAIL,
                  rolloff_knee: float = ROLLOFF_KNEE, knee_stops: float = LOCAL_KNEE,
                  floor: float = LOCAL_FLOOR) -> np.ndarray:
    """:func:`rawfield.isp.tonemap.local` on ``lin (H, W, 3)`` float32 scene-linear → display-linear
    ``(H, W, 3)`` float32 in ``[0, 1)`` (the settings are the default look's unless given:
    ``benchmarks/look_tune.py`` chooses them)."""
    x = np.clip(lin.astype(np.float32, copy=False), 0.0, 1e6)  # ±inf to the range; NaN below
    mx = x.max(axis=2)  # (H, W) largest channel: every later step is a per-pixel scale of it
    bad = np.isnan(mx)
    if bad.any():
        x[bad] = np.clip(np.nan_to_num(x[bad], nan=0.0), 0.0, 1e6)
        mx[bad] = x[bad].max(axis=-1)
    h, w = x.shape[:2]
    log_n = np.log2(np.maximum(mx, 1e-8))
    f = 4 if min(h, w) >= 64 else 1
    base, compress, knee, c = _operator(_pool(log_n, f) if f > 1 else log_n, target, knee_stops, floor)
    if compress:
        if f > 1:
            base = _upsample(base, h, w)
        u = np.maximum(base - knee, 0.0)
        den = 1.0 + u * np.float32(c)
        gain = np.where(base > knee, knee + u / den - base, 0.0)
        boost = np.float32(detail) * (1.0 - 1.0 / (den * den))
        scale = np.exp2(gain + boost * (log_n - base)).astype(np.float32)
    else:
        scale = np.ones_like(mx)
    m = np.maximum(mx * scale, 1e-12)  # the largest channel after the gain (the gain is > 0: the same channel)
    span = ROLLOFF_TOP - rolloff_knee
    soft = rolloff_knee + span * np.tanh((m - rolloff_knee) / span)
    scale *= np.where(m > rolloff_knee, soft / m, 1.0).astype(np.float32)
    return x * scale[..., None]


def encode_lut(y: np.ndarray, encoding: str, bits: int) -> np.ndarray:
    """Display-linear ``y`` in ``[0, 1]`` → quantised display values through the ``none`` LUT of
    :func:`.tone.tone_lut` (nearest of 2^16 entries: the staged encode within one code value)."""
    from rawfield.isp.kernels.tone import tone_lut

    lut, _ = tone_lut("none", encoding, bits)
    idx = np.clip(y, 0.0, 1.0).astype(np.float32, copy=False) * np.float32(lut.size - 1)
    idx += np.float32(0.5)  # round half up (rint would round half to even: the same but at exact halves)
    return lut[idx.astype(np.int32)]
