"""Noise calibration: photon transfer (Janesick 2007, *Photon Transfer*; Foi et al. 2008).

Two ways to measure ``var = shot·x + read`` per CFA channel, in normalised units (0 = black,
1 = white):

- :func:`fit_burst`: a burst of N frames of a static scene. Per pixel, the temporal mean and the
  unbiased temporal variance; pixels binned by mean (per channel); a weighted least-squares line
  through the bins (weights ∝ pixels per bin / variance², the variance of a sample variance).
  Binning by a pixel's own noisy mean biases the line (errors in variables: at high ISO the slope
  came out 1–2% low and the intercept 6% high), so the frames are split in two halves: pixels are
  binned by one half's mean and measured (mean and variance) on the other, both ways, which keeps
  the bin averages on the true line.
- :func:`fit_flat_pairs`: pairs of flat fields at several levels plus dark pairs: the variance
  of half the difference of a pair removes fixed-pattern noise.

Censored levels are excluded, not fitted: a file stores counts clipped at 0 below the black level
and at the white level, so a pixel whose mean lies within a few noise σ of either limit has a
mean and a variance that are not those of the line (at ISO 6400 that once made the fitted shot
noise negative). With the clip levels ``clip = (low, high)`` known, pixels that touched a limit in
any frame are dropped, and the fit is iterated, dropping every bin whose mean lies within
``clip_sigmas`` of the current fit's σ of a limit. Saturated bins (mean above ``max_level``) and
empty bins are excluded; too little data raises :class:`CalibrationError` instead of returning NaN.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from rawfield.errors import CalibrationError

CHANNELS = ("R", "G", "B")


@dataclass
class NoiseFit:
    """Per-channel fit: ``shot`` (variance per unit signal) and ``read`` (variance), with the bins used."""

    shot: dict[str, float]
    read: dict[str, float]
    iso: float | None = None
    frames: int = 0
    bins: dict[str, list[tuple[float, float, int]]] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"iso": self.iso, "frames": self.frames,
                "noise": {c: {"shot": self.shot[c], "read": self.read[c]} for c in CHANNELS}}

    def model(self):
        from rawfield.isp.noise import NoiseModel

        return NoiseModel(shot=[max(self.shot[c], 0.0) for c in CHANNELS],
                          read=[max(self.read[c], 0.0) for c in CHANNELS])


def _channel_index(cfa: str | None, h: int, w: int) -> np.ndarray:
    if cfa is None:
        raise CalibrationError("noise calibration needs Bayer frames (one colour per pixel)")
    from rawfield.isp.cfa import channel_index

    tile = channel_index(cfa).numpy()
    return np.tile(tile, (h // 2 + 1, w // 2 + 1))[:h, :w]


def _wls_line(means: np.ndarray, variances: np.ndarray, counts: np.ndarray) -> tuple[float, float]:
    """Weighted least squares ``v = a·m + b`` with weights ``n / v²`` (iterated once on the fit)."""
    w = counts / np.maximum(variances, 1e-20) ** 2
    for _ in range(3):
        A = np.stack([means, np.ones_like(means)], 1) * np.sqrt(w)[:, None]
        a, b = np.linalg.lstsq(A, variances * np.sqrt(w), rcond=None)[0]
        model = np.maximum(a * means + b, 1e-20)
        w = counts / model**2
    return float(a), float(b)


def _fit_binned(mean: np.ndarray, var: np.ndarray, chan: np.ndarray, n_bins: int, max_level: float,
                min_pixels: int, min_span: float = 0.05, low: np.ndarray | float | None = None,
                high: float | None = None, clip_sigmas: float = 3.5,
                key: np.ndarray | None = None) -> tuple[dict, dict, dict]:
    """Per channel: quantile bins of the mean, mean variance per bin, WLS line. The bins must span
    at least ``min_span`` of the signal range (a photon-transfer line needs several levels). With
    the clip levels ``low`` (per pixel or scalar) / ``high``, bins within ``clip_sigmas`` σ of
    either are left out, the fit iterated (module doc). ``key``: the value pixels are binned and
    selected by (default their ``mean``; an independent estimate of it removes the binning bias)."""
    key = mean if key is None else key
    shot, read, bins = {}, {}, {}
    low_px = None if low is None else np.broadcast_to(np.asarray(low, dtype=np.float64), mean.shape)
    for ci, name in enumerate(CHANNELS):
        sel = (chan == ci) & (key < max_level) & np.isfinite(var)
        m, v, k = mean[sel], var[sel], key[sel]
        lo_c = None if low_px is None else float(np.max(low_px[sel])) if sel.any() else None
        if m.size < min_pixels:
            raise CalibrationError(f"channel {name}: only {m.size} usable pixels",
                                   hint="use more or larger frames, and avoid saturated scenes")
        edges = np.unique(np.quantile(k, np.linspace(0, 1, n_bins + 1)))
        if len(edges) < 4:
            raise CalibrationError(f"channel {name}: the signal does not span enough levels to fit a line",
                                   hint="use a scene with dark and bright areas, or flat fields at several levels")
        idx = np.clip(np.searchsorted(edges, k, side="right") - 1, 0, len(edges) - 2)
        cnt = np.bincount(idx, minlength=len(edges) - 1)
        ok = cnt >= max(min_pixels // n_bins, 8)
        bm = np.bincount(idx, m, len(edges) - 1)[ok] / cnt[ok]
        bv = np.bincount(idx, v, len(edges) - 1)[ok] / cnt[ok]
        if ok.sum() < 3 or np.ptp(bm) < min_span:
            raise CalibrationError(f"channel {name}: the signal does not span enough levels to fit a line",
                                   hint="use a scene with dark and bright areas, or flat fields at several levels")
        bc = cnt[ok].astype(float)
        use = np.ones(bm.shape, bool)
        a, b = _wls_line(bm, bv, bc)
        for _ in range(4 if (lo_c is not None or high is not None) else 0):
            sigma = np.sqrt(np.maximum(a * np.maximum(bm, 0) + b, 1e-20))
            keep = np.ones(bm.shape, bool)
            if lo_c is not None:
                keep &= bm - clip_sigmas * sigma > lo_c
            if high is not None:
                keep &= bm + clip_sigmas * sigma < high
            if keep.sum() < 3 or np.ptp(bm[keep]) < min_span:
                raise CalibrationError(f"channel {name}: too few levels clear of the black floor and the white "
                                       "clip to fit the noise", hint="use a scene with more mid-tones, or lower ISO")
            if np.array_equal(keep, use):
                break
            use = keep
            a, b = _wls_line(bm[use], bv[use], bc[use])
        shot[name], read[name] = a, b
        bins[name] = [(float(x), float(y), int(c)) for x, y, c in zip(bm[use], bv[use], cnt[ok][use], strict=True)]
    return shot, read, bins


def fit_burst(frames: np.ndarray, cfa: str, *, n_bins: int = 64, max_level: float = 0.95, iso: float | None = None,
              min_pixels: int = 2000, clip: tuple | None = None, min_span: float = 0.05) -> NoiseFit:
    """Fit shot/read noise from a burst ``(N, H, W)`` of normalised Bayer frames of a static scene.

    ``clip = (low, high)``: the normalised values of 0 counts (a scalar or an ``(H, W)`` map,
    ``-black / (white - black)``) and of the white level (1); censored pixels and levels are then
    left out (module doc). ``min_span``: the least range of levels to fit a line through (lower it
    for dark bursts, whose levels all sit near black)."""
    f = np.asarray(frames, dtype=np.float64)
    if f.ndim != 3 or f.shape[0] < 2:
        raise CalibrationError(f"need a burst of at least 2 frames (N, H, W), got shape {f.shape}",
                               hint="8 or more frames give a tight fit")
    if not np.all(np.isfinite(f)):
        raise CalibrationError("frames hold NaN or inf")
    chan = _channel_index(cfa, *f.shape[1:])
    if f.shape[0] >= 4:  # bin by one half's mean, measure on the other half (module doc), both ways
        halves = (f[0::2], f[1::2])
        key = np.stack([halves[1].mean(0), halves[0].mean(0)])
        mean = np.stack([h.mean(0) for h in halves])
        var = np.stack([h.var(0, ddof=1) for h in halves])
    else:
        key = mean = f.mean(0)[None]
        var = f.var(0, ddof=1)[None]
    low = high = None
    if clip is not None:
        low = np.broadcast_to(np.asarray(clip[0], dtype=np.float64), f.shape[1:])
        high = float(clip[1])
        touched = (f <= low[None] + 1e-9).any(0) | (f >= high - 1e-9).any(0)
        var = np.where(touched[None], np.nan, var)  # a censored sample: the pixel says nothing reliable
        low = np.broadcast_to(low, mean.shape).ravel()
    chans = np.broadcast_to(chan, mean.shape).ravel()
    shot, read, bins = _fit_binned(mean.ravel(), var.ravel(), chans, n_bins, max_level, min_pixels, min_span,
                                   low=low, high=high, key=key.ravel())
    return NoiseFit(shot, read, iso, f.shape[0], bins)


def fit_flat_pairs(pairs: list[tuple[np.ndarray, np.ndarray]], cfa: str, *, n_bins: int = 64,
                   max_level: float = 0.95, iso: float | None = None, min_pixels: int = 2000) -> NoiseFit:
    """Fit from pairs of normalised frames ``(A, B)`` of the same flat (or dark) field at several
    levels: per pixel mean ``(A + B) / 2`` and variance ``(A − B)² / 2`` (fixed pattern cancels)."""
    if len(pairs) < 2:
        raise CalibrationError("need flat-field pairs at two or more levels (a dark pair counts)")
    means, vars_, chans = [], [], []
    for a, b in pairs:
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        if a.shape != b.shape:
            raise CalibrationError(f"a pair has frames of different sizes {a.shape} and {b.shape}")
        means.append(((a + b) / 2).ravel())
        vars_.append(((a - b) ** 2 / 2).ravel())
        chans.append(_channel_index(cfa, *a.shape).ravel())
    shot, read, bins = _fit_binned(np.concatenate(means), np.concatenate(vars_), np.concatenate(chans), n_bins,
                                   max_level, min_pixels)
    return NoiseFit(shot, read, iso, 2 * len(pairs), bins)


def calibrate_files(paths) -> dict:
    """Read raw frames, group them by ISO, and fit each group (:func:`fit_burst`) into a profile
    dict (see :mod:`rawfield.calibration.profile`). Frames of one ISO must share size and CFA."""
    from collections import defaultdict

    from rawfield.capture import read_raw

    paths = list(paths)
    if not paths:
        raise CalibrationError("no frames given", hint="pass raw files or folders of raw files")
    groups: dict[float | None, list] = defaultdict(list)
    camera = None
    for p in paths:
        raw = read_raw(p)
        camera = camera or " ".join(filter(None, [raw.metadata.make, raw.metadata.model])) or "unknown"
        groups[raw.metadata.iso].append(raw)
    profiles = []
    for iso, raws in sorted(groups.items(), key=lambda kv: kv[0] or 0):
        first = raws[0]
        for r in raws[1:]:
            if r.data.shape != first.data.shape or r.cfa != first.cfa:
                raise CalibrationError(f"frames differ in size or CFA ({tuple(r.data.shape)} {r.cfa} vs "
                                       f"{tuple(first.data.shape)} {first.cfa})", path=r.path,
                                       hint="calibrate one camera mode at a time")
        frames = np.stack([r.normalised()[0].numpy() for r in raws])
        black, white = first.black.numpy(), first.white.numpy()
        low = np.broadcast_to((0.0 - black) / (white - black), first.data.shape)[0]  # 0 counts, normalised
        fit = fit_burst(frames, first.cfa, iso=iso, clip=(low, 1.0))
        profiles.append(fit.to_json())
    return {"camera": camera, "profiles": profiles}


def _block_stats(f: np.ndarray, chan: np.ndarray, block: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per Bayer plane of ``f (H, W)``: the mean level and the mean squared Laplacian residual
    ``r = (4p − Σ 4 neighbours) / √20`` (unit noise gain) of each ``block × block`` block, and the
    blocks' CFA channel."""
    out = []
    for dy in (0, 1):
        for dx in (0, 1):
            p = f[dy::2, dx::2]
            lap = (4 * p[1:-1, 1:-1] - p[:-2, 1:-1] - p[2:, 1:-1] - p[1:-1, :-2] - p[1:-1, 2:]) / np.sqrt(20.0)
            h, w = lap.shape[0] // block * block, lap.shape[1] // block * block
            shape = (h // block, block, w // block, block)
            v = (lap[:h, :w] ** 2).reshape(shape).mean((1, 3))
            m = p[1:-1, 1:-1][:h, :w].reshape(shape).mean((1, 3))
            out.append((m.ravel(), v.ravel(), np.full(m.size, chan[dy, dx])))
    return out


@functools.lru_cache(maxsize=8)
def _quantile_of_pure_noise(q: float, block: int) -> float:
    """The ``q`` quantile of :func:`_block_stats`'s block variance for unit white noise (Monte
    Carlo, seeded): the factor that makes a low quantile an unbiased noise variance."""
    g = np.random.default_rng(12345)
    f = g.normal(0.0, 1.0, (1024, 1024))
    return float(np.quantile(np.concatenate([v for _, v, _ in _block_stats(f, np.zeros((2, 2), int), block)]), q))


def fit_frames(frames: list[np.ndarray], cfa: str, *, n_bins: int = 16, max_level: float = 0.9,
               iso: float | None = None, quantile: float = 0.1, block: int = 4, min_blocks: int = 50) -> NoiseFit:
    """Estimate shot/read noise from single frames ``(H, W)`` (normalised Bayer, any content, e.g.
    the views of a multi-view burst, where a temporal fit is impossible). Per Bayer plane, blocks of
    ``block²`` Laplacian residuals (a smooth signal cancels, noise keeps unit gain) are binned by
    their mean level; texture and edges only add variance, so each bin's noise variance is a low
    ``quantile`` of its blocks' variances divided by that quantile for pure noise (Monte Carlo),
    and a weighted line ``var = shot·x + read`` is fitted through the bins (after Foi et al. 2008,
    who fit the same line to local estimates). An estimate, looser than :func:`fit_burst`: on the
    textured tabletop scene at ISO 3200 it lands within 15% of the truth, at ISO 400 the shot term
    comes out ~2× high (texture dominates faint noise); prefer a profile or a DNG NoiseProfile."""
    ratio = _quantile_of_pure_noise(quantile, block)
    parts = []
    for f in frames:
        f = np.asarray(f, np.float64)
        if f.ndim != 2 or min(f.shape) < 4 * block:
            raise CalibrationError(f"need (H, W) frames of at least {4 * block}x{4 * block}, got {f.shape}")
        parts += _block_stats(f, _channel_index(cfa, 2, 2), block)
    mean, var, chan = (np.concatenate([p[i] for p in parts]) for i in range(3))
    shot, read, bins = {}, {}, {}
    for ci, name in enumerate(CHANNELS):
        sel = (chan == ci) & (mean < max_level)
        m, v = mean[sel], var[sel]
        if m.size < 3 * min_blocks:
            raise CalibrationError(f"channel {name}: only {m.size} usable blocks", hint="use larger frames")
        edges = np.unique(np.quantile(m, np.linspace(0, 1, n_bins + 1)))
        idx = np.clip(np.searchsorted(edges, m, side="right") - 1, 0, len(edges) - 2)
        rows = [(float(m[idx == k].mean()), float(np.quantile(v[idx == k], quantile) / ratio), int((idx == k).sum()))
                for k in range(len(edges) - 1) if (idx == k).sum() >= min_blocks]
        if len(rows) < 3 or rows[-1][0] <= rows[0][0]:
            raise CalibrationError(f"channel {name}: the frames do not span enough levels to fit the noise",
                                   hint="give a calibration profile (--profile) or frames with a DNG NoiseProfile")
        bm, bv, bc = (np.array(x, dtype=np.float64) for x in zip(*rows, strict=True))
        shot[name], read[name] = _wls_line(bm, bv, bc)
        bins[name] = rows
    return NoiseFit(shot, read, iso, len(frames), bins)


def frame_noise_models(burst, profile: str | dict | None = None) -> tuple[list, list[int], dict]:
    """Noise of each frame of a :class:`~rawfield.capture.burst.Burst`, in the units of its loaded
    (normalised, binned) frames, for the ``nll`` loss. From, in order: a calibration ``profile``
    (path or dict; its entry nearest each frame's ISO), the DNG NoiseProfile of every frame, or an
    estimate from the frames themselves (:func:`fit_frames`). One model per ISO, so a bracketed
    burst at two ISOs gets two. 2×2 binning averages 4 samples: a profile's or a NoiseProfile's
    variances are divided by 4 (an estimate is made on the binned frames already).

    Returns ``(models, ids, record)``: ``models[ids[i]]`` is frame ``i``'s
    :class:`~rawfield.isp.noise.NoiseModel`; ``record`` says the source and the model per ISO."""
    from rawfield.calibration.profile import load_profile, noise_entry, noise_model
    from rawfield.isp.noise import NoiseModel

    isos = [f.metadata.iso for f in burst.frames]
    keys = sorted(set(isos), key=lambda v: v or 0.0)
    div = 4.0 if burst.binning == 2 else 1.0
    by_iso: dict = {}
    if profile is not None:
        prof = load_profile(profile) if not isinstance(profile, dict) else profile
        source = f"profile {profile}" if not isinstance(profile, dict) else "profile"
        for iso in keys:
            m = noise_model(prof, iso)
            by_iso[iso] = NoiseModel(shot=[v / div for v in m.shot], read=[v / div for v in m.read])
    elif all(f.metadata.noise_profile for f in burst.frames):
        source = "dng NoiseProfile"
        for iso in keys:
            f = burst.frames[isos.index(iso)]
            m = NoiseModel.from_dng(f.metadata.noise_profile)
            by_iso[iso] = NoiseModel(shot=[v / div for v in m.shot], read=[v / div for v in m.read])
    else:
        source = "estimate from the frames"
        if burst.frames[0].cfa is None:
            raise CalibrationError("cannot estimate the noise of frames without a CFA",
                                   hint="give a calibration profile (--profile)")
        for iso in keys:
            idx = [i for i, v in enumerate(isos) if v == iso][:8]
            fit = fit_frames([burst[i].normalised()[0].numpy() for i in idx], burst.frames[0].cfa, iso=iso)
            by_iso[iso] = fit.model()
    models = [by_iso[k] for k in keys]
    ids = [keys.index(v) for v in isos]
    record = {"source": source, "binning": burst.binning,
              "models": [noise_entry(m, k, isos.count(k)) for k, m in zip(keys, models, strict=True)]}
    return models, ids, record


def frame_noise(raw, profile: str | None = None):
    """The noise of one raw frame in its normalised units (a :class:`~rawfield.isp.noise.NoiseModel`):
    from a calibration ``profile`` at the frame's ISO, else its DNG NoiseProfile, else estimated from
    the frame itself (:func:`rawfield.calibration.noise.fit_frames`, looser)."""
    from rawfield.isp.noise import NoiseModel

    if profile is not None:
        from rawfield.calibration.profile import load_profile, noise_model

        return noise_model(load_profile(profile), raw.metadata.iso)
    if raw.metadata.noise_profile:
        return NoiseModel.from_dng(raw.metadata.noise_profile)
    return fit_frames([raw.normalised()[0].numpy()], raw.cfa, iso=raw.metadata.iso).model()
