"""RawNeRF's shutter-speed experiment (Mildenhall et al. 2022, Table 1 and Fig. 7), simulated as a
camera makes dark captures and scored as the paper's code scores them.

1. **Scene.** Clean linear sRGB views of a posed scene (any layout of
   :mod:`rawfield.capture.datasets`; ``beer``, a real phone capture, by default, lego as the
   synthetic control), held out as ``rawfield train`` holds them out (the layout's test split, else
   every 8th frame, LLFF's convention; :func:`~rawfield.bench.data.posed_views`), at twice the training
   size, unprocessed to camera raw (the default camera's
   colour matrix and white balance) so the brightest value reaches 0.9 of white at 1/7 s.
2. **Dark captures.** Fixed ISO; the light is the scene's × shutter / (1/7 s), so 1/240 s is 34×
   darker and never reaches white. Each frame: exact Poisson photo-electrons + Gaussian read noise,
   the black offset, 14-bit quantisation, clipped at 0 and white counts only (:class:`DarkSensor`),
   then black-subtracted (negative values kept) and normalised; each frame records its exposure
   ``shutter / (1/7 s)`` as its camera gain, so the model's exposure scaling brightens the render,
   not the data. The raw methods train on the 2×2 Bayer-binned mosaics (rays through each channel's
   site), LDR NeRF on the same captures demosaiced (Menon) at the capture size, box-downsampled 2×,
   brightened by the same exposure and processed to 8-bit sRGB. Column ∞ is noise-free.
3. **Sensor = a calibration.** The photo-electrons at white are set by bisection so the noisy input
   at 1/7 s scores the paper's 23.33 dB under step 4's protocol (read noise 3 e⁻); every other column
   follows from the physics.
4. **Scoring, the same for every row, the noisy input included** (multinerf's protocol): in raw
   space, a per-channel affine fit of the estimate on the ground truth, inverted
   (``(est − b) / a``: noise is not shrunk toward the answer, unlike a regression of the truth on
   the estimate), then the same white balance + colour matrix, exposure with the clean view's 97th
   percentile at 0.9, clip, sRGB, 8 bits; PSNR and SSIM after a border crop. The noisy input is a
   held-out view's capture developed like LDR NeRF's input.
5. **Burst merge row** (the photographer's alternative when the viewpoint need not change): as
   many captures at the held-out pose as there are training views (the same total light), noise
   fitted from that burst, HDR+ align-and-merge (:func:`rawfield.isp.merge.merge_burst`),
   developed and scored like the noisy input.
6. **Methods**, equal budgets with the learning rate decaying to its end value — fixed steps, or
   (``--seconds``) a wall-clock budget that sets each training's steps from its measured rate, as
   ``rawfield train --seconds`` does (the steps reached are reported) — and the config ``rawfield train``
   chooses on a scene folder for every method (:func:`rawfield.workflows.radiance.resolve_config`: the
   capture classified, preset ``auto``, its scene space: NDC for a forward-facing capture, contraction
   around the fitted inner box otherwise; lego ``fast``): LDR NeRF
   (L2 on the 8-bit images), RawNeRF (its weighted L2), and the noise-aware NLL with noise
   **estimated from the training frames** (:func:`rawfield.calibration.noise.fit_frames`), never
   taken from the simulator, weighed against the regularisers as an L2 on the frames is
   (``RadianceConfig.nll_scale``). Mean ± std over seeds (noise and training seed).
7. **Depth cues**, the same for every trained row, where the scene has sparse structure (a COLMAP
   capture's SfM points; an LLFF poses_bounds.npy, lego and the built-in tabletop have none): the points seen from the
   training cameras supervise the rendered depth (:class:`rawfield.radiance.cues.DepthCues`, the
   termination-distribution form with the inverse-depth error, ``RadianceConfig.depth_loss``; DS-NeRF, Deng
   et al. 2022). Without them, on beer a contracted field puts
   its weight far behind the can (median depth 9–113 scene units where the can is ~0.4 away) and
   renders blur; ``depth_cues=False`` (``--no-depth-cues``) trains without. The preset's cue rays a step
   (``depth_batch``, ``rawfield train``'s; the tables before 2026-12-24 used 256). The committed tables
   (``benchmarks/results/README.md``): beer in the suite report and fern in ``shutter_fern`` (∞, 1/60, 1/240,
   one seed, 300 s a training); the tables of earlier code are in git's history.
8. **The cue weight, chosen on training data** (``depth_weight`` a tuple of candidates, ``--depth-weight
   0.03,0.1,0.3``): per column, each trained row trains every candidate on 35 of its 40 training frames
   (seed 0's captures; cues from those cameras) and keeps the one with the smallest error on the other 5
   against their own noisy data (:func:`validation_mse`: unbiased for the ranking by the clean error,
   Noise2Noise), then trains its seeds on all 40 with it; each candidate's training has the cells' budget
   (``--seconds`` and ``--steps`` as theirs). The held-out views and their clean images are
   not used: the weight is tuned as a user could tune it, the same way for every row (its tables, of
   earlier code, are in git's history).
9. **The NLL's prior noise, chosen on training data** (``nll_prior`` a tuple of candidates, ``--nll-prior
   0,1e-2,1e-3,1e-4``; :attr:`~rawfield.radiance.config.RadianceConfig.nll_prior_noise`): per column, the NLL
   row trains every candidate on the same validation split as step 8 (with the preset's cue weight: each of the
   two choices is made on its own) and keeps the smallest validation error (a cap at or above the frames' own
   noise leaves the training as it is off: it takes that error, untrained again, so a clean column trains once);
   one value: that cap for the NLL row; None: the preset's (off). The cap gained on fern and lost on beer
   when one value served both (``benchmarks/results/shutter_prior``): a capture chooses its own.
10. **RawNeRF's ε and TV weight, chosen on training data** (``--rawnerf-eps 1e-3,1e-2,1e-1``, then
   ``--rawnerf-tv 0.05,120,500,2000`` with the chosen ε; :attr:`~rawfield.radiance.config.RadianceConfig.rawnerf_eps`,
   the paper's 1e-3 the preset's): the RawNeRF row trains each on the same split and keeps the smallest validation
   error, as step 9 does for the NLL. On frames this dark the paper's ε lets the weight ``1 / (ŷ + ε)²`` fit the
   darks' noise, and the loss does not shrink with the noise as the capped NLL's does, so its prior (TV) must grow
   instead (the studies: ``benchmarks/results/shutter_prior``).
11. **What a choice minimises** (``--select-on``): ``linear`` (default), the squared error in the training data's
   space, which on raw data is ruled by the lights; ``display``, that error weighted by the Jacobian of the
   scoring's colour matrix, exposure and sRGB curve at the candidates' mean render, with the noise variance
   (estimated from the training frames) subtracted (:func:`validation_error`), so the shadows weigh as the
   reported scores weigh them.
"""

from __future__ import annotations

import importlib.util
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from rawfield.bench.data import SHARED_DATA, posed_views, scene_preset, scene_views
from rawfield.bench.report import Section, Table, plot_lines
from rawfield.metrics import align_affine  # the protocol's fit, shared with rawfield eval

T_REF = 1 / 7
SHUTTERS = [("∞", None), ("1/7", 1 / 7), ("1/15", 1 / 15), ("1/30", 1 / 30), ("1/60", 1 / 60), ("1/120", 1 / 120),
            ("1/240", 1 / 240)]
PAPER = {"noisy input": [None, 23.33, None, None, None, None, 7.18],
         "LDR NeRF": [33.16, 31.25, None, None, None, None, 14.87],
         "RawNeRF": [32.15, 32.11, None, None, None, None, 27.73]}
METHODS = ("noisy input", "BM3D-VST (1 frame)", "burst merge (HDR+)", "LDR NeRF", "RawNeRF", "ours (noise-aware NLL)")
TRAINED = ("LDR NeRF", "RawNeRF", "ours (noise-aware NLL)")
NLL = TRAINED[-1]
BEER = SHARED_DATA / "multiview" / "beer"
LEGO = SHARED_DATA / "multiview" / "lego"


class RawSpace:
    """Camera raw ↔ linear sRGB for the default camera, as :func:`~rawfield.isp.unprocess.unprocess`
    maps them (``raw = M · srgb`` with M the sRGB→camera matrix; white → the camera neutral)."""

    def __init__(self, peak: float = 1.0) -> None:
        from rawfield.isp.unprocess import working_to_camera_matrix
        from rawfield.sim.sensor import DEFAULT_XYZ_TO_CAMERA

        m = working_to_camera_matrix(DEFAULT_XYZ_TO_CAMERA, "srgb")
        m = m * (peak / (m @ np.ones(3)).max())  # sRGB white → raw with its largest channel at ``peak``
        self.to_raw = torch.as_tensor(m, dtype=torch.float32)  # linear sRGB → camera raw
        self.to_srgb = torch.linalg.inv(self.to_raw)

    def srgb_to_raw(self, x: torch.Tensor) -> torch.Tensor:
        """``(3, ...)`` linear sRGB → camera raw."""
        return torch.einsum("ij,j...->i...", self.to_raw, x)

    def raw_to_srgb(self, x: torch.Tensor) -> torch.Tensor:
        """``(3, ...)`` camera raw → linear sRGB."""
        return torch.einsum("ij,j...->i...", self.to_srgb, x)


@dataclass
class DarkSensor:
    """A sensor at one ISO: ``electrons`` photo-electrons at the white level, read noise
    ``read_e`` electrons σ, white level in 14-bit counts and a black offset of at least 1024 counts
    and 6 read-noise σ (as a camera sets it, so counts floor at 0 with probability < 1e-9 and
    only white clips)."""

    electrons: float
    read_e: float = 3.0
    white: int = 16383
    black: int = 0

    def __post_init__(self) -> None:
        if not self.black:  # σ_counts = read_e / electrons · (white − black): solve black = 6 σ_counts
            r = 6.0 * self.read_e / self.electrons
            self.black = max(1024, math.ceil(r * self.white / (1.0 + r)))

    def capture(self, signal: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """Normalised clean signal (0 = black, 1 = white; any shape) → the normalised capture:
        ``(round(black + (Poisson(s·N)/N + read)·(white − black)).clip(0, white) − black) / (white − black)``.
        Negative values after black subtraction are kept; only white and 0 counts clip."""
        n = float(self.electrons)
        e = torch.poisson(signal.clamp_min(0).double() * n, generator=generator)
        v = e / n + torch.randn(signal.shape, generator=generator, dtype=torch.float64) * (self.read_e / n)
        span = self.white - self.black
        counts = torch.round(self.black + v * span).clamp(0, self.white)
        return ((counts - self.black) / span).float()


class Scorer:
    """Step 4 of the module doc for one held-out view: ``score(est_raw) -> (psnr, ssim, plain psnr)``, the last
    without the affine fit (the 8-bit image as rendered, what NeRF papers report)."""

    def __init__(self, space: RawSpace, clean_raw: torch.Tensor, crop: int) -> None:
        from rawfield.metrics import quantise_srgb8

        self.space, self.clean, self.crop = space, clean_raw, crop
        lin = space.raw_to_srgb(clean_raw)
        self.gain = 0.9 / max(float(torch.quantile(lin.reshape(-1), 0.97)), 1e-6)
        self.q8 = lambda x: quantise_srgb8(self.space.raw_to_srgb(x) * self.gain)
        self.ref = self._crop(self.q8(clean_raw))

    def _crop(self, x: torch.Tensor) -> torch.Tensor:
        c = self.crop
        return x[:, c:-c, c:-c] if c else x

    def score(self, est_raw: torch.Tensor) -> tuple[float, float, float]:
        from rawfield.metrics import psnr, ssim

        img = self._crop(self.q8(align_affine(est_raw, self.clean)))
        return psnr(img, self.ref), ssim(img, self.ref), psnr(self._crop(self.q8(est_raw)), self.ref)


def _develop(mosaic2x: torch.Tensor) -> torch.Tensor:
    """A capture ``(1, 2H, 2W)`` RGGB → camera RGB ``(3, H, W)``: Menon demosaic at the capture
    size, box-downsampled 2× (LDR NeRF's input and the noisy-input row)."""
    from rawfield.isp.demosaic import menon2007

    return torch.nn.functional.avg_pool2d(menon2007(mosaic2x, "RGGB")[None], 2)[0]


def _merged(sensor: DarkSensor, mosaic2x: torch.Tensor, n: int, g: torch.Generator) -> torch.Tensor:
    """The photographer's alternative: ``n`` captures at the held-out pose (as many as there are
    training views: the same total light), noise fitted from the burst itself (photon transfer,
    :func:`rawfield.calibration.noise.fit_burst`), HDR+ align-and-merge, developed like the noisy input."""
    from rawfield.calibration.noise import fit_burst
    from rawfield.isp.merge import merge_burst

    burst = torch.stack([sensor.capture(mosaic2x, g)[0] for _ in range(n)])
    low = -sensor.black / (sensor.white - sensor.black)
    fit = fit_burst(burst.numpy(), "RGGB", clip=(low, 1.0), min_pixels=200, n_bins=16, min_span=0.0)
    site = [max(fit.shot[c], 0.0) for c in "RGGB"], [max(fit.read[c], 1e-12) for c in "RGGB"]
    # a still burst at the test pose: nothing to resample, so the row stays HDR+'s own merge (planes warp)
    merged, _ = merge_burst(burst, shot=torch.tensor(site[0]), read=torch.tensor(site[1]), reference=0,
                            warp="planes")
    m = torch.zeros_like(mosaic2x)
    m[0, : merged.shape[0], : merged.shape[1]] = merged
    return _develop(m)


def _scene(scene: Path | None, size: int, views: tuple[int, int] | None, depth_cues: bool = True) -> dict:
    """Cameras at the training size, clean raw at 2× (training) and 1× (held out), the base config
    ``cfg`` with its scene box ``aabb``, and ``cues`` (the scene's sparse points seen from the training
    cameras, or None: module doc, step 7). A posed scene folder: ``rawfield train``'s split and config
    (:func:`~rawfield.bench.data.posed_views`; ``views`` caps the counts); lego and ``scene`` None (the
    built-in tabletop): ``views`` frames (default 40 + 5) and :func:`scene_preset`."""
    from rawfield.isp.cfa import mosaic
    from rawfield.radiance import get_preset

    record, poses = None, None
    if scene is not None and Path(scene).resolve() != LEGO.resolve():
        v = posed_views(Path(scene), 2 * size, views=views)
        cams2, imgs2, tcams2, timgs2, aabb, name, bg = (v["cams"], v["imgs"], v["tcams"], v["timgs"], v["aabb"],
                                                        v["name"], 0.0)
        cfg, record, poses = v["cfg"], v["record"], v["poses"]
    else:
        cams2, imgs2, tcams2, timgs2, aabb, name, bg = scene_views(2 * size, *(views or (40, 5)), scene,
                                                                   builtin=scene is None)
        record = {"preset": scene_preset(scene)}
        cfg = get_preset(record["preset"])
    h4, w4 = (imgs2[0].shape[-2] // 4) * 4, (imgs2[0].shape[-1] // 4) * 4  # binnable, even at 1×

    def crop(x: torch.Tensor) -> torch.Tensor:
        return x[:, :h4, :w4]

    peak = max(float(torch.stack([crop(x).reshape(3, -1).max(1).values for x in imgs2]).max()), 1e-6)
    space = RawSpace(0.9 / peak)  # the brightest scene value at 0.9 of white at 1/7 s

    def cam1(c):
        c = replace(c, width=w4, height=h4)
        return replace(c.scaled(0.5), cfa=None)

    clean2 = [space.srgb_to_raw(crop(x)) for x in imgs2]
    test2 = [space.srgb_to_raw(crop(x)) for x in timgs2]
    cams = [cam1(c) for c in cams2]
    return {"name": name, "scene": scene, "cfg": cfg, "record": record, "space": space, "aabb": aabb, "bg": bg,
            "poses": poses, "cues": _depth_cues(poses, cams) if depth_cues else None,
            "cams": cams, "tcams": [cam1(c) for c in tcams2],
            "train_mosaics2": [mosaic(x, "RGGB") for x in clean2],
            "test_mosaics2": [mosaic(x, "RGGB") for x in test2],
            "test_clean": [torch.nn.functional.avg_pool2d(x[None], 2)[0] for x in test2], "size": (w4 // 2, h4 // 2)}


def _depth_cues(poses, cams: list):
    """The sparse points of a posed scene folder's normalised ``poses`` (those its cameras are in, from
    :func:`~rawfield.bench.data.posed_views`) as metric depth cues from the training cameras ``cams``; None
    for lego, the built-in tabletop (``poses`` None) or a layout without points."""
    from rawfield.radiance.cues import DepthCues

    if poses is None or poses.points is None or len(poses.points) < 8:
        return None
    return DepthCues.from_points(cams, poses.points)


def _calibrate(sc: dict, crop: int, target_db: float) -> DarkSensor:
    """Bisect the photo-electrons at white so the noisy input at 1/7 s scores ``target_db``."""
    scorers = [Scorer(sc["space"], c, crop) for c in sc["test_clean"]]

    def db(electrons: float) -> float:
        g = torch.Generator().manual_seed(99)
        s = DarkSensor(electrons)
        return float(np.mean([sco.score(_develop(s.capture(m, g)))[0]
                              for m, sco in zip(sc["test_mosaics2"], scorers, strict=True)]))

    lo, hi = math.log(1.0), math.log(1e6)
    for _ in range(16):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if db(math.exp(mid)) > target_db else (mid, hi)
    return DarkSensor(math.exp(0.5 * (lo + hi)))


def _bm3d_frame(capture: torch.Tensor, est) -> torch.Tensor:
    """The one-frame alternative: BM3D on the variance-stabilised planes of the held-out capture
    (:func:`rawfield.isp.denoise.denoise_bm3d`), with the noise estimated from the training frames
    (binned units ×4 = sensor-pixel units), developed like the noisy input."""
    from rawfield.isp.denoise import denoise_bm3d
    from rawfield.isp.noise import NoiseModel

    noise = NoiseModel(shot=[4 * v for v in est.shot], read=[4 * v for v in est.read])
    h, w = capture.shape[-2:]
    out = capture.clone()
    out[..., : h - h % 2, : w - w % 2] = denoise_bm3d(capture[..., : h - h % 2, : w - w % 2], "RGGB", noise)
    return _develop(out)


def _training_data(sc: dict, sensor: DarkSensor, shutter: float | None, seed: int, steps: int,
                   depth_weight: float | dict[str, float] | None = None,
                   overrides: dict[str, dict[str, float]] | None = None) -> dict:
    """A column's training captures for ``seed`` and each trained row's run: ``{"g", "scale", "capture",
    "scorers", "est", "runs": {method: (cfg, cameras, images, noise)}}``. ``g`` has drawn the training
    captures only, so the caller's next draws (held-out captures) follow them as before. ``depth_weight``:
    one weight for every row, ``{method: weight}``, or None (the preset's); ``overrides``: ``{method:
    {setting: value}}`` on top (e.g. the NLL's ``nll_prior_noise``)."""
    from rawfield.calibration.noise import fit_frames
    from rawfield.capture.burst import bin2x2
    from rawfield.isp.noise import NoiseModel
    from rawfield.metrics import quantise_srgb8

    space, scale = sc["space"], (1.0 if shutter is None else shutter / T_REF)
    g = torch.Generator().manual_seed(10_000 * seed + int(round(1e4 * scale)))  # its own noise per column and seed

    def capture(m2: torch.Tensor) -> torch.Tensor:
        return m2 * scale if shutter is None else sensor.capture(m2 * scale, g)

    caps = [capture(m) for m in sc["train_mosaics2"]]
    scorers = [Scorer(space, c, sc["crop"]) for c in sc["test_clean"]]
    bayer = [replace(c, cfa="RGGB", binning=2, gain=scale) for c in sc["cams"]]
    mosaics = [bin2x2(c, "RGGB") for c in caps]
    ldr_gain = float(np.median([s.gain for s in scorers]))
    ldr = [quantise_srgb8(space.raw_to_srgb(_develop(c) / scale) * ldr_gain) for c in caps]
    fit = fit_frames([m[0].numpy() for m in mosaics], "RGGB", n_bins=8, min_blocks=4,
                     block=2 if max(sc["size"]) < 96 else 4).model()
    q = 1.0 / (sensor.white - sensor.black) / 2  # binned 14-bit quantisation: variance floor (step/2)² / 12·4
    est = NoiseModel(shot=fit.shot, read=[max(r, q * q / 12) for r in fit.read])
    raw_bg = tuple(space.srgb_to_raw(torch.full((3,), float(sc["bg"]))).tolist())
    base = sc["cfg"].replace(steps=steps, seed=seed, background=raw_bg)
    runs = {"LDR NeRF": (base.replace(loss="l2", background=min(sc["bg"] * ldr_gain, 1.0)), sc["cams"], ldr, None),
            "RawNeRF": (base.replace(loss="rawnerf"), bayer, mosaics, None),
            "ours (noise-aware NLL)": (base.replace(loss="nll"), bayer, mosaics, est)}
    if depth_weight is not None:
        w = depth_weight if isinstance(depth_weight, dict) else dict.fromkeys(runs, depth_weight)
        runs = {m: (cfg.replace(depth_weight=w[m]), *rest) for m, (cfg, *rest) in runs.items()}
    for m, kw in (overrides or {}).items():
        cfg, *rest = runs[m]
        runs[m] = (cfg.replace(**kw), *rest)
    return {"g": g, "scale": scale, "capture": capture, "scorers": scorers, "ldr_gain": ldr_gain, "est": est,
            "runs": runs}


ROW_CHOICES = {"nll_prior_noise": (NLL, "nll_prior_noise"), "rawnerf_eps": ("RawNeRF", "rawnerf_eps"),
               "rawnerf_tv_weight": ("RawNeRF", "tv_weight")}
"""The per-row settings :func:`run_scene` can choose on the training frames (module doc, steps 9 and 10): its
record's key → (row, config setting), in the order they are chosen."""


def validation_split(n: int, k: int) -> list[int]:
    """``k`` validation frames of ``n`` training frames, spread evenly over them (the middle of each of
    ``k`` equal runs of the capture order)."""
    if not 0 < k < n:
        raise ValueError(f"need 0 < k < n validation frames, got k={k}, n={n}")
    return [int((i + 0.5) * n / k) for i in range(k)]


SelectOn = Literal["linear", "display"]
"""What a choice on the validation split minimises (``--select-on``): ``linear``, the squared error in the
training data's space (:func:`validation_mse`); ``display``, that error weighted to the display, as the
reported scores see it (:func:`validation_error`)."""


@torch.no_grad()
def validation_render(model, rays, loss: str, chunk: int = 8192) -> torch.Tensor:
    """A trained field's render of frames it did not train on, in its training data's space: ``(R, 3)`` for
    the ``rays`` of a :class:`~rawfield.radiance.RayBatchSource`, brightened by each ray's gain (× the learned
    group gain) as in training; clipped at white (raw losses) or to [0, 1] (``loss`` ``l2``: 8-bit images), as
    the losses clip it. The rays' exposure groups index the learned gains as in training when every frame has
    one gain (each column of the bench)."""
    model.eval()
    dev = next(model.parameters()).device
    r = rays.to(dev)
    parts = []
    for s in range(0, len(r), chunk):
        out = model.render_rays(r.origins[s : s + chunk], r.dirs[s : s + chunk])
        pred = out["rgb"].float() * r.gain[s : s + chunk, None] * model.gains(r.group[s : s + chunk])
        parts.append(pred.clamp(0.0, 1.0) if loss == "l2" else pred.clamp(max=1.0))
    return torch.cat(parts).cpu()


def validation_mse(model, rays, loss: str, chunk: int = 8192) -> float:
    """Mean squared error of :func:`validation_render` against the frames' own data, measured channels only.
    On noisy frames its expectation is the error against the frames' expected value plus the noise variance,
    the same for every model (the noise is independent of a model that never saw the frame: Noise2Noise,
    Lehtinen et al. 2018), so it ranks models as that error would, with no clean image used: for raw data the
    expected value is the clean frame; for 8-bit images (``l2``) it is the expected 8-bit image (clipping at 0
    biases it), which is what that loss fits."""
    pred = validation_render(model, rays, loss, chunk).double()  # on the host, as the rays' data may not be
    m = rays.masks.double().cpu()
    return float((((pred - rays.targets.double().cpu()) * m) ** 2).sum() / m.sum().clamp_min(1.0))


def display_weight(ref: torch.Tensor, to_srgb: torch.Tensor, gain: float) -> torch.Tensor:
    """The first-order weight of a squared error in each raw channel after the scoring's display transform (step
    4 without the affine fit and the 8 bits: ``srgb(clip(gain · to_srgb · x))``, IEC 61966-2-1): at renders ``ref
    (R, 3)`` (camera raw), ``w[r, c] = Σ_j (gain · to_srgb[j, c] · srgb'(v[r, j]))²`` with ``v = gain · to_srgb ·
    ref[r]`` (the Jacobian's column c, its cross terms dropped: a Bayer ray measures one channel). Past display
    white the scoring clips, so there an error counts for nothing; here the curve's slope at white is kept, so a
    render pushed past white is not weightless."""
    m = gain * to_srgb.to(ref)
    v = (ref @ m.T).clamp(0.0, 1.0)
    slope = torch.where(v <= 0.0031308, torch.full_like(v, 12.92),
                        1.055 / 2.4 * v.clamp_min(0.0031308) ** (1 / 2.4 - 1))
    return (slope[:, :, None] * m[None]).square().sum(1)


def validation_error(preds: dict, rays, loss: str, select_on: SelectOn = "linear", noise=None,
                     to_srgb: torch.Tensor | None = None) -> dict:
    """Each candidate's error on the validation frames from its :func:`validation_render` (``preds``:
    ``{candidate: (R, 3)}``, the same ``rays``). ``linear``: :func:`validation_mse`'s. ``display`` (raw
    losses): the squared error weighted by :func:`display_weight` at the candidates' mean render, with the
    scoring's colour matrix ``to_srgb`` (camera raw → linear sRGB; default identity) and its exposure (that
    render's 97th percentile in sRGB at 0.9, step 4). The weight is the same for every candidate and independent
    of the validation frames' noise, which no candidate saw; it does depend on which candidates are compared. On
    noisy frames (``noise``: a :class:`~rawfield.isp.noise.NoiseModel` estimated from the training frames,
    variance ``shot·y + read`` per channel, row ``noise_id``) each sample's variance, ``shot·y + read`` at its own
    datum, is subtracted: its expectation is the variance, so the error estimates the weighted error against the
    clean frame without bias, not only its ranking. ``l2`` rows (8-bit images) are display-referred already: their
    linear error."""
    if select_on not in ("linear", "display"):
        raise ValueError(f"select_on must be linear or display, got {select_on!r}")
    m = rays.masks.cpu() > 0
    y = rays.targets.double().cpu()
    if select_on == "linear" or loss == "l2":
        return {c: float(((p.double() - y)[m] ** 2).mean()) for c, p in preds.items()}
    ref = torch.stack([p.double() for p in preds.values()]).mean(0)
    t = torch.eye(3, dtype=torch.float64) if to_srgb is None else to_srgb.double()
    gain = 0.9 / max(float(torch.quantile((ref @ t.T).reshape(-1), 0.97)), 1e-8)
    w = display_weight(ref, t, gain)
    var = torch.zeros_like(y)
    if noise is not None:
        shot, read = (torch.as_tensor(getattr(noise, a), dtype=torch.float64).reshape(-1, 3) for a in ("shot", "read"))
        row = torch.zeros(len(y), dtype=torch.long) if rays.noise_id is None else rays.noise_id.long().cpu()
        if int(row.max()) >= len(shot):
            raise ValueError(f"noise_id {int(row.max())} has no noise model (of {len(shot)})")
        var = shot[row] * y + read[row]
    return {c: float((w * ((p.double() - y) ** 2 - var))[m].mean()) for c, p in preds.items()}


def _trains_as(cfg, setting: str, value: float, rays, noise) -> float:
    """What ``setting`` = ``value`` changes in a training on ``rays``: the NLL's factor for its prior noise
    (:func:`~rawfield.radiance.train.nll_data_scale`), else the value itself."""
    if setting != "nll_prior_noise" or noise is None:
        return value
    from rawfield.radiance.train import nll_data_scale

    shot, read = (torch.tensor([getattr(noise, k)]) for k in ("shot", "read"))
    return nll_data_scale(cfg.replace(nll_prior_noise=value), rays, shot, read)


def select_cue_weights(sc: dict, sensor: DarkSensor, shutter: float | None, steps: int,
                       candidates: tuple[float, ...], n_val: int | None = None, log=None,
                       setting: str = "depth_weight", methods: tuple[str, ...] | None = None,
                       seconds: float | None = None, fit_steps: bool = False,
                       overrides: dict[str, dict[str, float]] | None = None,
                       select_on: SelectOn = "linear") -> dict:
    """Each trained row's depth-cue weight (or another ``setting`` of its config) for one column, chosen on
    its training data alone: the column's seed-0 training captures split into ``n_val`` validation frames
    (default one in eight) (:func:`validation_split`) and the rest; each candidate trained on the rest (cues
    from those cameras only) and scored on the validation frames' own noisy data: by :func:`validation_mse`
    (``select_on`` ``linear``) or by :func:`validation_error`'s display-weighted error (``display``: the noise
    estimated from the training frames subtracted on a noisy column). ``methods``: those rows only (default
    all); ``seconds``/``fit_steps``: each training's budget, as the cells' (:func:`_cell`); ``overrides``:
    :func:`_training_data`'s (settings chosen before this one). A candidate that leaves the training unchanged
    (a prior noise at or above the frames' own, :func:`~rawfield.radiance.train.nll_data_scale`) takes the error
    of the first that trained the same, without training again; when every candidate trains the same, nothing
    trains (errors NaN, the first kept).
    Returns ``{method: {"weight", "validation_mse": {weight: error} (the MSE, or the display error), "trainings",
    "select_on"}}``; the smallest error wins (ties: the first candidate)."""
    from rawfield.radiance import RayBatchSource, build_training

    d = _training_data(sc, sensor, shutter, 0, steps, overrides=overrides)
    val = validation_split(len(sc["cams"]), n_val or max(1, len(sc["cams"]) // 8))
    fit = [i for i in range(len(sc["cams"])) if i not in val]
    cues = _depth_cues(sc["poses"], [sc["cams"][i] for i in fit]) if sc["cues"] is not None else None
    chosen = {}
    for method, (cfg, cams, ims, noise) in d["runs"].items():
        if methods is not None and method not in methods:
            continue
        train_rays = RayBatchSource.from_frames([cams[i] for i in fit], [ims[i] for i in fit])
        val_rays = RayBatchSource.from_frames([cams[i] for i in val], [ims[i] for i in val])
        keys = {w: _trains_as(cfg, setting, w, train_rays, noise) for w in candidates}
        if len(set(keys.values())) == 1:
            chosen[method] = {"weight": candidates[0], "validation_mse": dict.fromkeys(candidates, float("nan")),
                              "trainings": 0}
            if log:
                log(f"{setting} {method}: every candidate trains the same (data scale {keys[candidates[0]]:.3g}); "
                    f"{candidates[0]} kept, nothing trained")
            continue
        first, preds, scales = {}, {}, {}  # key → the candidate that trained it; candidate → its error or render
        for w in candidates:
            c, key = cfg.replace(**{setting: w}, seed=0), keys[w]
            if key in first:
                if log:
                    log(f"{setting} {method} {w}: trains as {first[key]} (data scale {key:.3g}), not trained again")
                continue
            tr = build_training(c, train_rays, sc["aabb"], noise=noise, cues=cues)
            tr.train(progress=False, seconds=seconds, fit_steps=fit_steps)
            first[key], scales[w] = w, tr.data_scale
            preds[w] = (validation_mse(tr.model, val_rays, cfg.loss) if select_on == "linear"
                        else validation_render(tr.model, val_rays, cfg.loss))
        trained = preds if select_on == "linear" else validation_error(
            preds, val_rays, cfg.loss, select_on, None if shutter is None else d["est"], sc["space"].to_srgb)
        errs = {w: trained[first[keys[w]]] for w in candidates}
        if log:
            for w in preds:
                log(f"{setting} {method} {w}: validation {'MSE' if select_on == 'linear' else 'display error'} "
                    f"{errs[w]:.6g} on frames {val}" + (f" (data scale {scales[w]:.3g})" if cfg.loss == "nll" else ""))
        chosen[method] = {"weight": min(errs, key=errs.get), "validation_mse": errs, "trainings": len(preds),
                          "select_on": select_on}
    return chosen


def _cell(sc: dict, sensor: DarkSensor, shutter: float | None, seed: int, steps: int,
          train: bool = True, depth_weight: float | dict[str, float] | None = None,
          seconds: float | None = None, fit_steps: bool = False,
          overrides: dict[str, dict[str, float]] | None = None) -> dict:
    """One column and seed: every method trained and scored (``train`` False: only the rows that
    need no training, with the same captures); returns ``{method: (psnr, ssim)}``, seconds and steps
    per method and the NLL's estimated noise. ``depth_weight``: the cues' weight, one for every trained
    row or ``{method: weight}`` (None: the preset's). ``seconds``: each training's wall-clock budget
    (``fit_steps``: the budget sets the steps, as ``rawfield train --seconds``; else the first reached).
    ``overrides``: :func:`_training_data`'s."""
    from rawfield.isp.encode import decode
    from rawfield.radiance import build_training, render_view

    d = _training_data(sc, sensor, shutter, seed, steps, depth_weight, overrides)
    space, scale, capture, scorers, est, g = sc["space"], d["scale"], d["capture"], d["scorers"], d["est"], d["g"]
    out: dict = {"noisy input": float("inf") if shutter is None else tuple(
        float(v) for v in np.mean([s.score(_develop(capture(m)) / scale)
                                   for m, s in zip(sc["test_mosaics2"], scorers, strict=True)], 0))}
    small = min(sc["test_mosaics2"][0].shape[-2:]) < 64  # the merge's pyramid needs 64 px
    out["burst merge (HDR+)"] = float("inf") if shutter is None else float("nan") if small else tuple(
        float(v) for v in np.mean([s.score(_merged(sensor, m * scale, len(sc["cams"]), g) / scale)
                                   for m, s in zip(sc["test_mosaics2"], scorers, strict=True)], 0))
    has_bm3d = importlib.util.find_spec("bm3d") is not None  # the denoise extra
    out["BM3D-VST (1 frame)"] = float("inf") if shutter is None else float("nan") if not has_bm3d else tuple(
        float(v) for v in np.mean([s.score(_bm3d_frame(capture(m), est) / scale)
                                   for m, s in zip(sc["test_mosaics2"], scorers, strict=True)], 0))
    if not train:
        out.update({m: float("nan") for m in TRAINED})
        return {"scores": out, "seconds": {}, "steps": {},
                "noise_estimate": {"shot": list(est.shot), "read": list(est.read)}}
    took, reached = {}, {}
    for method, (cfg, cams, ims, noise) in d["runs"].items():
        t0 = time.perf_counter()
        tr = build_training(cfg, (cams, ims), sc["aabb"], noise=noise, cues=sc["cues"])
        tr.train(progress=False, seconds=seconds, fit_steps=fit_steps)
        reached[method] = tr.step
        scores = []
        for cam, s in zip(sc["tcams"], scorers, strict=True):
            pred = render_view(tr.model, cam)["rgb"]
            if method == "LDR NeRF":  # 8-bit sRGB prediction → linear → raw at the reference exposure
                pred = space.srgb_to_raw(decode(pred.clamp(0, 1), "srgb") / d["ldr_gain"])
            scores.append(s.score(pred))
        out[method] = tuple(float(v) for v in np.mean(scores, 0))
        took[method] = time.perf_counter() - t0
    return {"scores": out, "seconds": took, "steps": reached,
            "noise_estimate": {"shot": list(est.shot), "read": list(est.read)}}


def _choice_cell(sel: dict) -> str:
    """A choice's table cell: the chosen value (the validation MSE per candidate), or that none trained."""
    if not sel.get("trainings", 1):
        return f"{sel['weight']} (every candidate trains the same: none trained)"
    return f"{sel['weight']} (" + " / ".join(f"{e:.5g}" for e in sel["validation_mse"].values()) + ")"


def _fmt(vals: list[float]) -> str:
    vals = [v for v in vals if math.isfinite(v)]
    if not vals:
        return "—"
    return f"{np.mean(vals):.2f} ± {np.std(vals):.2f}" if len(vals) > 1 else f"{vals[0]:.2f}"


def run_scene(scene: Path | None, *, size: int, views: tuple[int, int] | None, steps: int, seeds: int,
              shutters: list[tuple[str, float | None]], target_db: float = 23.33, log=None, train: bool = True,
              depth_cues: bool = True, depth_weight: float | tuple[float, ...] | None = None,
              seconds: float | None = None, fit_steps: bool = False,
              nll_prior: float | tuple[float, ...] | None = None,
              rawnerf_eps: float | tuple[float, ...] | None = None,
              rawnerf_tv: float | tuple[float, ...] | None = None, select_on: SelectOn = "linear") -> dict:
    """The experiment on one scene: ``{"name", "sensor", "columns", "rows": {method: [[psnr per seed]
    per column]}, "ssim", "seconds", "noise", "depth_cues", "depth_loss", "depth_weight", "cue_selection"}``.
    ``depth_weight``: one weight for every trained row; a tuple of candidates: each row's weight chosen
    per column on its training frames (:func:`select_cue_weights`; recorded in ``cue_selection``, one
    ``{method: {"weight", "validation_mse"}}`` per column); None: the preset's. ``seconds``/``fit_steps``:
    each training's budget (:func:`_cell`); ``steps_reached``: ``{method: [[steps per seed] per column]}``.
    ``nll_prior``: the NLL row's ``nll_prior_noise`` (the module doc's step 9), ``rawnerf_eps``: the RawNeRF row's
    ε and ``rawnerf_tv`` its TV weight (step 10): each one value, or candidates chosen per column on the training
    frames (recorded in ``prior_selection``, one entry per column and choice, its ``"method"`` and ``"setting"``
    named; in :data:`ROW_CHOICES`' order, each with the choices before it), or None (the preset's). ``select_on``:
    what every choice minimises on the validation split (:data:`SelectOn`)."""
    sc = _scene(scene, size, views, depth_cues=depth_cues)
    sc["crop"] = crop = max(2, min(sc["size"]) // 32)
    sensor = _calibrate(sc, crop, target_db)
    rows = {m: [] for m in METHODS}
    ssims = {m: [] for m in METHODS}
    plain = {m: [] for m in METHODS}
    reached: dict[str, list] = {m: [] for m in TRAINED}
    secs: list[float] = []
    noise, selection, trainings = [], [], 0
    select = isinstance(depth_weight, tuple | list) and train and sc["cues"] is not None
    # each row's settings chosen in this order, a later choice trained with the earlier ones (ROW_CHOICES)
    values = {"nll_prior_noise": nll_prior, "rawnerf_eps": rawnerf_eps, "rawnerf_tv_weight": rawnerf_tv}
    per_row = [(m, setting, key, values[key]) for key, (m, setting) in ROW_CHOICES.items() if values[key] is not None]
    chosen = {key for _, _, key, v in per_row if isinstance(v, tuple | list) and len(v) > 1 and train}
    prior_selection = []
    for label, shutter in shutters:
        overrides: dict[str, dict[str, float]] = {}
        for method, setting, key, value in per_row:
            if key in chosen:
                psel = select_cue_weights(sc, sensor, shutter, steps, tuple(value), log=log, setting=setting,
                                          methods=(method,), seconds=seconds, fit_steps=fit_steps,
                                          overrides={method: dict(overrides.get(method, {}))},
                                          select_on=select_on)[method]
                prior_selection.append({"column": label, "method": method, "setting": setting, **psel})
                trainings += psel["trainings"]
                overrides.setdefault(method, {})[setting] = psel["weight"]
                if log:
                    log(f"shutter {sc['name']} {label}: {method}'s {setting} chosen on validation frames: "
                        f"{psel['weight']}")
            else:
                overrides.setdefault(method, {})[setting] = float(value[0] if isinstance(value, tuple | list)
                                                                  else value)
        weight = depth_weight
        if select:
            sel = select_cue_weights(sc, sensor, shutter, steps, tuple(depth_weight), log=log, seconds=seconds,
                                     fit_steps=fit_steps, select_on=select_on)
            selection.append(sel)
            trainings += sum(v["trainings"] for v in sel.values())
            weight = {m: v["weight"] for m, v in sel.items()}
            if log:
                log(f"shutter {sc['name']} {label}: cue weights chosen on validation frames: "
                    + ", ".join(f"{m} {w}" for m, w in weight.items()))
        elif isinstance(weight, tuple | list):
            weight = None  # nothing to choose: no cues, or no training
            if log and label == shutters[0][0]:
                log(f"shutter {sc['name']}: cue weight candidates {tuple(depth_weight)} not used: "
                    + ("no training (--skip-training)" if not train else "the scene has no depth cues")
                    + "; the preset's weight stands")
        cells = []
        for seed in range(seeds):
            cells.append(_cell(sc, sensor, shutter, seed, steps, train, weight, seconds, fit_steps, overrides))
            trainings += len(TRAINED) if train else 0
            if log:
                log(f"shutter {sc['name']} {label} seed {seed}: " + ", ".join(
                    f"{m} {v if isinstance(v, float) else v[0]:.2f}" for m, v in cells[-1]["scores"].items()))
        for m in METHODS:
            vals = [c["scores"][m] for c in cells]
            rows[m].append([v if isinstance(v, float) else v[0] for v in vals])
            ssims[m].append([v if isinstance(v, float) else v[1] for v in vals])
            plain[m].append([v if isinstance(v, float) else v[2] for v in vals])
        for m in TRAINED:
            reached[m].append([c["steps"].get(m) for c in cells])
        secs += [s for c in cells for s in c["seconds"].values()]
        noise.append(cells[0]["noise_estimate"])
    truth = {"shot": 1 / sensor.electrons, "read": (sensor.read_e / sensor.electrons) ** 2,  # per sensor pixel
             "binned_shot": 0.25 / sensor.electrons, "binned_read": 0.25 * (sensor.read_e / sensor.electrons) ** 2}
    preset_w = sc["cfg"].depth_weight
    return {"name": sc["name"], "size": list(sc["size"]), "train_views": len(sc["cams"]),
            "test_views": len(sc["tcams"]), "crop": crop, "columns": [lbl for lbl, _ in shutters],
            "sensor": {"electrons_at_white": sensor.electrons, "read_e": sensor.read_e, **truth},
            "rows": rows, "ssim": ssims, "plain_psnr": plain, "batch_rays": sc["cfg"].batch_rays,
            "seconds_per_cell": float(np.mean(secs)) if secs else float("nan"),
            "steps": steps, "seconds_budget": seconds, "steps_reached": reached, "seeds": seeds,
            "trainings": trainings, "preset": sc["record"],
            "noise_estimates": noise, "depth_cues": 0 if sc["cues"] is None else len(sc["cues"]),
            "depth_loss": sc["cfg"].depth_loss,
            "depth_weight": ("chosen per row and column" if select else
                             preset_w if depth_weight is None or isinstance(depth_weight, tuple | list)
                             else depth_weight),
            "cue_selection": [{"column": c, **{m: v for m, v in sel.items()}}
                              for c, sel in zip([lbl for lbl, _ in shutters], selection, strict=False)],
            **{key: ("chosen per column" if key in chosen else getattr(sc["cfg"], setting)
                     if values[key] is None else overrides[m][setting]) for key, (m, setting) in ROW_CHOICES.items()},
            "prior_selection": prior_selection, "select_on": select_on}


def time_target(seconds: float, results: list[dict], budget_min: float = 90.0) -> str:
    """The issue's run-time target for what this run measured: ``seconds`` of the whole run, ``results`` the
    scenes' :func:`run_scene` results. Only a run of every column and the control is judged hit or missed; a
    run of some columns states its time and names its columns, so it cannot read as the full run's verdict."""
    cols = "; ".join(f"{r['name']} {', '.join(r['columns'])}" for r in results)
    every = len(results) > 1 and len(results[0]["columns"]) == len(SHUTTERS)
    if not every:
        return (f"target full run ≤ {budget_min:.0f} minutes here: not measured — this run ({cols}) is a part of "
                f"the table and took {seconds / 60:.0f} min")
    return (f"target full run ≤ {budget_min:.0f} minutes here: the full run (every column and the control) took "
            f"{seconds / 60:.0f} min — " + ("hit" if seconds <= 60 * budget_min else "missed"))


def _targets(res: dict) -> list[str]:
    """The issue's targets on the main scene, each stated hit or missed."""
    cols, rows = res["columns"], res["rows"]

    def mean(m: str, c: str) -> float:
        return float(np.mean(rows[m][cols.index(c)]))

    notes = []
    if "1/240" in cols:
        for m in ("RawNeRF", "ours (noise-aware NLL)"):
            d = mean(m, "1/240") - mean("noisy input", "1/240")
            notes.append(f"target {m} ≥ noisy input + 10 dB at 1/240 (paper +20.5): {d:+.2f} dB — "
                         + ("hit" if d >= 10 else "missed"))
    for c in [c for c in ("1/60", "1/120", "1/240") if c in cols]:
        for m in ("RawNeRF", "ours (noise-aware NLL)"):
            d = mean(m, c) - mean("LDR NeRF", c)
            notes.append(f"target {m} ≥ LDR NeRF + 3 dB at {c}: {d:+.2f} dB — " + ("hit" if d >= 3 else "missed"))
    if "∞" in cols and "1/240" in cols:
        for m in ("RawNeRF", "ours (noise-aware NLL)"):
            d = mean(m, "1/240") - mean(m, "∞")
            notes.append(f"target {m} at 1/240 within 4.5 dB of its own ∞ score (paper −4.4 for RawNeRF): "
                         f"{d:+.2f} dB — " + ("hit" if d >= -4.5 else "missed"))
    if "∞" in cols:
        for m in ("RawNeRF", "ours (noise-aware NLL)"):
            d = mean(m, "∞") - mean("LDR NeRF", "∞")
            notes.append(f"target {m} within 1 dB of LDR NeRF at ∞: {d:+.2f} dB — " + ("hit" if d >= -1 else "missed"))
    return notes


def shutter_section(out: Path, quick: bool, scene: Path | None = None, *, size: int | None = None,
                    steps: int | None = None, views: tuple[int, int] | None = None, seeds: int | None = None,
                    target_db: float = 23.33, log=None, train: bool = True,
                    columns: list[str] | None = None, depth_cues: bool = True,
                    depth_weight: float | tuple[float, ...] | None = None,
                    seconds: float | None = None, nll_prior: float | tuple[float, ...] | None = None,
                    rawnerf_eps: float | tuple[float, ...] | None = None,
                    rawnerf_tv: float | tuple[float, ...] | None = None, select_on: SelectOn = "linear") -> Section:
    """The experiment of the module doc: on ``scene`` (else beer, with lego as the synthetic
    control; the built-in tabletop without shared data). Quick mode: the built-in tabletop (unless
    ``scene``) at 64 px, 3 columns, 1 seed. ``columns``: shutter labels to run (default all);
    ``depth_cues``: the module doc's step 7; ``depth_weight``: its weight, the same for every
    trained row, or candidates each row chooses among per column on its training frames (module doc,
    step 8); None: the preset's. ``views``: at most that many training and held-out views (default: a
    scene folder's whole split, ``rawfield train``'s; lego 40 + 5; quick 10 + 2). ``seconds``: each training's
    budget; without ``steps`` it sets the steps (``rawfield train --seconds``), with them the first reached.
    ``nll_prior``: the NLL row's prior noise, ``rawnerf_eps`` and ``rawnerf_tv`` the RawNeRF row's ε and TV weight,
    each one value or candidates chosen per column (module doc, steps 9 and 10); ``select_on``: what those choices
    minimise on the validation split (:data:`SelectOn`)."""
    size = size or (64 if quick else 160)
    fit_steps = seconds is not None and steps is None
    steps = steps or (300 if quick else 1000)
    seeds = seeds or (1 if quick else 3)
    views = views or ((10, 2) if quick else None)
    shutters = [SHUTTERS[0], SHUTTERS[1], SHUTTERS[-1]] if quick else SHUTTERS
    if columns:  # a chosen subset, in the table's order
        shutters = [s for s in SHUTTERS if s[0] in columns]
    if scene is not None:
        scenes = [(scene, shutters)]
    elif quick:
        scenes = [(None, shutters)]
    elif BEER.is_dir():
        scenes = [(BEER, shutters)] + ([] if quick or not LEGO.is_dir() else
                                       [(LEGO, [SHUTTERS[0], SHUTTERS[1], SHUTTERS[-1]])])
    else:
        scenes = [(None, shutters)]
    t_all = time.perf_counter()
    results = [run_scene(s, size=size, views=views, steps=steps, seeds=seeds, shutters=cols,
                         target_db=target_db, log=log, train=train, depth_cues=depth_cues,
                         depth_weight=depth_weight, seconds=seconds, fit_steps=fit_steps, nll_prior=nll_prior,
                         rawnerf_eps=rawnerf_eps, rawnerf_tv=rawnerf_tv, select_on=select_on)
               for s, cols in scenes]
    main = results[0]
    sec = Section("shutter", f"RawNeRF shutter-speed experiment on {main['name']}"
                  + (f" (control: {', '.join(r['name'] for r in results[1:])})" if len(results) > 1 else ""))
    for r in results:
        header = ["method"] + r["columns"]
        caption = (f"{r['name']}: held-out PSNR (dB, mean ± std over {r['seeds']} seeds; {r['test_views']} views "
                   f"at {r['size'][0]}x{r['size'][1]}, border crop {r['crop']} px) after "
                   + (f"{r['seconds_budget']:.0f} s of training per cell (steps reached: below) "
                      if r.get("seconds_budget") else f"{r['steps']} steps per cell ")
                   + f"of ≤ {r.get('batch_rays', '?')} rays, preset {(r.get('preset') or {}).get('preset', '?')}"
                   + (f", space {r['preset']['space']['kind']}" if (r.get("preset") or {}).get("space") else "")
                   + " "
                   + (f"({r['seconds_per_cell']:.0f} s a cell), " if math.isfinite(r["seconds_per_cell"])
                      else "(no training), ")
                   + f"{r['train_views']} training views; sensor (a calibration "
                   f"to 23.33 dB at 1/7 s): {r['sensor']['electrons_at_white']:.0f} e⁻ at white, read 3 e⁻")
        table = [[m] + [_fmt(v) for v in vals] for m, vals in r["rows"].items()]
        if r is main:
            pick = [[lbl for lbl, _ in SHUTTERS].index(c) for c in r["columns"]]  # the paper's values, by column
            table += [[f"paper: {m}"] + ["" if vals[i] is None else vals[i] for i in pick] for m, vals in PAPER.items()]
        sec.tables.append(Table(caption, header, table))
        sec.tables.append(Table(f"{r['name']}: held-out SSIM (mean over seeds)", header,
                                [[m] + [("—" if not any(map(math.isfinite, v)) else round(float(np.mean(v)), 3))
                                        for v in vals] for m, vals in r["ssim"].items()]))
        if "plain_psnr" in r:
            sec.tables.append(Table(f"{r['name']}: held-out plain PSNR (dB, no affine fit: the 8-bit images as "
                                    "rendered, what NeRF papers report; mean over seeds)", header,
                                    [[m] + [_fmt(v) for v in vals] for m, vals in r["plain_psnr"].items()]))
        if r.get("steps_reached") and any(v for vals in r["steps_reached"].values() for v in vals):
            sec.tables.append(Table(f"{r['name']}: training steps reached per cell (mean over seeds)", header[:1]
                                    + r["columns"], [[m] + [("—" if None in v else f"{np.mean(v):.0f}") for v in vals]
                                                     for m, vals in r["steps_reached"].items()]))
        if r["cue_selection"]:
            cands = list(r["cue_selection"][0][TRAINED[0]]["validation_mse"])
            sec.tables.append(Table(
                f"{r['name']}: depth-cue weight chosen per row and column on its training frames (seed 0's captures; "
                f"one in eight held back, validation "
                + ("display-weighted error" if r.get("select_on") == "display" else "MSE")
                + f" on those in the row's own training data, candidates "
                f"{', '.join(map(str, cands))}); cell: chosen weight (validation error per candidate)",
                ["method"] + [c["column"] for c in r["cue_selection"]],
                [[m] + [_choice_cell(c[m]) for c in r["cue_selection"]] for m in TRAINED]))
        by_row: dict[tuple[str, str], list] = {}
        for c in r.get("prior_selection") or []:  # entries before rawnerf_eps are the NLL's prior noise
            by_row.setdefault((c.get("method", NLL), c.get("setting", "nll_prior_noise")), []).append(c)
        for (m, setting), sels in by_row.items():
            what = ("the NLL's prior noise" if setting == "nll_prior_noise" else f"{m}'s {setting}")
            cands = list(sels[0]["validation_mse"])
            sec.tables.append(Table(
                f"{r['name']}: {what} chosen per column on its training frames (the same split; candidates "
                f"{', '.join(map(str, cands))}"
                + ("; a cap at or above the frames' own noise trains as off, once" if setting == "nll_prior_noise"
                   else "") + "); cell: chosen value (validation "
                + ("display-weighted error per candidate, noise variance subtracted)"
                   if sels[0].get("select_on") == "display" else "MSE per candidate)"),
                ["method"] + [c["column"] for c in sels], [[m] + [_choice_cell(c) for c in sels]]))
    xs = [T_REF / t for lbl, t in SHUTTERS if lbl in main["columns"] and t is not None]
    sec.plots.append(plot_lines(out / "shutter_psnr.png",
                                {m: (xs, [float(np.mean(v)) for c, v in zip(main["columns"], vals, strict=True)
                                          if c != "∞"]) for m, vals in main["rows"].items()},
                                title=f"PSNR against shutter speed on {main['name']}",
                                xlabel="light reduction vs 1/7 s (×)", ylabel="PSNR (dB)", logx=True))
    elapsed = time.perf_counter() - t_all  # the trainings' line and the time target read the same clock
    sec.notes += [
        "every row scored the same way: raw-space per-channel affine fit of the estimate on the ground truth, "
        "inverted (multinerf), then white balance + colour matrix, exposure with the clean 97th percentile at 0.9, "
        "clip, sRGB, 8 bits; the noisy input is a held-out capture developed like LDR NeRF's input",
        "dark captures: exact Poisson + read noise + black offset + 14-bit quantisation, clipped only at 0 and "
        "white counts; each frame's exposure is its camera gain (the render is brightened, not the data)",
        "the NLL's noise is estimated from the training frames (calibration.noise.fit_frames), not the simulator's",
        *[f"{r['name']}: every trained row supervised by the same {r['depth_cues']} depth cues (the scene's SfM "
          f"points seen from the training cameras, DS-NeRF; depth_loss {r.get('depth_loss', 'inverse')}, "
          f"weight {r.get('depth_weight')})"
          if r["depth_cues"] else
          f"{r['name']}: no depth cues (" + ("--no-depth-cues" if not depth_cues else "no sparse points") + ")"
          for r in results],
        "BM3D-VST: one held-out frame denoised (bm3d package, σ = 1 after the generalised Anscombe transform of "
        "the noise estimated from the training frames, exact unbiased inverse)",
        f"{sum(r['trainings'] for r in results)} trainings in {elapsed:.0f} s",
        *([] if quick else [time_target(elapsed, results)]),
        *(_targets(main) if train else ["training skipped (--skip-training): the trained rows are not measured"]),
    ]
    sec.data = {"scenes": results, "rows": {m: [float(np.mean(v)) for v in vals] for m, vals in main["rows"].items()},
                "paper": PAPER, "size": size, "steps": steps, "seeds": seeds, "scene": main["name"]}
    return sec
