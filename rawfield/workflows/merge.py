"""The merge workflow (``rawfield merge``): a folder of raws → one merged DNG (or linear EXR) and a
JSON sidecar, with :mod:`rawfield.isp.merge` doing the maths.

Burst (default): one exposure, handheld; the reference's metadata, a NoiseProfile for the merged
noise (the frame's divided by the number of frames: the static-scene limit), the reference's black
and white levels. Bracket (``hdr=True``): frames of different exposures (shutter × ISO / N² from the
files); the float merge (reference units, values above 1 where the reference clipped) is stored
scaled into 16 bits with ``BaselineExposure`` raised by the scale, so a raw editor shows it at the
reference's brightness. The noise model comes from a calibration profile, else the reference's DNG
NoiseProfile, else an estimate from the reference frame (Immerkær 1996 per CFA plane, taken as
signal-independent — stated in the sidecar).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from rawfield.errors import BurstError, InvalidInputError
from rawfield.isp.merge.hdrplus import SPATIAL


def _site_noise(raw, profile: str | Path | None) -> tuple[torch.Tensor, torch.Tensor, str]:
    """Per 2×2 site (row-major) shot/read variances of one frame, and where they came from."""
    from rawfield.isp.cfa import channel_index_np

    cidx = channel_index_np(raw.cfa).reshape(-1)
    md = raw.metadata
    if profile is not None:
        from rawfield.calibration.profile import load_profile, noise_model

        m = noise_model(load_profile(profile), md.iso)
        source = f"calibration profile {profile}"
        shot, read = np.asarray(m.shot)[cidx], np.asarray(m.read)[cidx]
    elif md.noise_profile:
        pairs = md.noise_profile if len(md.noise_profile) >= 3 else md.noise_profile * 3
        shot = np.array([pairs[c][0] for c in cidx])
        read = np.array([pairs[c][1] for c in cidx])
        source = "DNG NoiseProfile of the reference"
    else:
        from rawfield.isp.merge.align import to_planes
        from rawfield.isp.noise import noise_sigma

        planes = to_planes(raw.normalised()[0])
        read = np.array([noise_sigma(planes[i : i + 1]) ** 2 for i in range(4)])
        shot = np.zeros(4)
        source = "estimated from the reference frame (Immerkær 1996, signal-independent)"
    return torch.as_tensor(shot, dtype=torch.float32), torch.as_tensor(read, dtype=torch.float32), source


def merge(folder: str | Path, output: str | Path, *, reference: int | str = "auto", tile: int = 16,
          robustness: float = 64.0, warp: str = "demosaic", spatial: float = SPATIAL, hdr: bool = False,
          fmt: str | None = None, profile: str | Path | None = None, super_resolution: int | None = None,
          device: str | None = None, progress=None) -> dict:
    """Merge the raws of ``folder`` into ``output`` (``.dng``, or ``.exr`` / ``fmt="exr"`` for the
    scene-linear developed image). ``super_resolution`` s (1, 2, ...): the Bayer samples accumulated
    straight into linear RGB at s× the sensor's size (:mod:`rawfield.isp.merge.superres`), written as a
    LinearRaw DNG with the reference's metadata or as scene-linear EXR. Returns the sidecar record (also
    written beside the output).

    Raises:
        BurstError: fewer than 2 frames, mixed cameras/sizes/CFAs (naming the file), a bracket without
            exposure metadata, LinearRaw frames (nothing to merge in the mosaic domain).
    """
    from rawfield._fs import atomic_path
    from rawfield.capture.burst import Burst
    from rawfield.isp.merge import merge_bracket, merge_burst
    from rawfield.radiance.train import resolve_device

    folder, output = Path(folder), Path(output)
    fmt = fmt or ("exr" if output.suffix.lower() == ".exr" else "dng")
    if fmt not in ("dng", "exr"):
        raise InvalidInputError(f"unknown format {fmt!r}", hint="use dng or exr")
    say = progress or (lambda m: None)
    t0 = time.perf_counter()
    burst = Burst.from_folder(folder)
    if len(burst) < 2:
        raise BurstError(f"{len(burst)} frame(s): a merge needs at least 2", path=folder,
                         hint="capture a burst of 2 or more frames")
    if burst.frames[0].cfa is None:
        raise BurstError("LinearRaw frames have no mosaic to merge", path=burst.frames[0].path,
                         hint="merge Bayer raws; develop LinearRaw files directly")
    gains = burst.gains
    if hdr and (np.allclose(gains, 1.0) or any(f.metadata.exposure_time is None for f in burst.frames)):
        raise BurstError("a bracket merge needs frames of different exposures, with shutter/ISO in their metadata",
                         path=folder, hint="merge without --hdr for a burst of one exposure")
    dev = resolve_device(device)
    say(f"reading {len(burst)} frames")
    raws = [burst[i] for i in range(len(burst))]
    frames = torch.stack([r.normalised()[0] for r in raws]).to(dev)
    ref = None if reference == "auto" else int(reference)
    if ref is not None and not 0 <= ref < len(raws):
        raise InvalidInputError(f"--reference {ref}", hint=f"use auto or 0..{len(raws) - 1}")
    noise_raw = raws[ref if ref is not None else 0]
    shot, read, noise_source = _site_noise(noise_raw, profile)
    if super_resolution is not None and (hdr or int(super_resolution) != super_resolution or super_resolution < 1):
        raise InvalidInputError(f"--super-resolution {super_resolution}" + (" with --hdr" if hdr else ""),
                                hint="use a whole scale of 1 or more, on a burst of one exposure")
    say("aligning and merging" + (" the bracket" if hdr else "")
        + (f" at {super_resolution}x (super-resolution)" if super_resolution else ""))
    with torch.no_grad():
        if super_resolution:
            from rawfield.isp.merge.superres import merge_super_resolution

            merged, stats = merge_super_resolution(frames, shot=shot, read=read, cfa=raws[0].cfa,
                                                   scale=int(super_resolution), reference=ref, tile=tile)
        elif hdr:
            merged, stats = merge_bracket(frames, torch.as_tensor(gains), shot=shot, read=read, reference=ref,
                                          tile=tile)
        else:
            merged, stats = merge_burst(frames, shot=shot, read=read, reference=ref, tile=tile,
                                        robustness=robustness, cfa=raws[0].cfa, warp=warp,
                                        spatial=spatial)
    rraw = raws[stats["reference"]]
    m = merged.cpu().numpy().astype(np.float64)
    scale = max(float(m.max()), 1.0) if hdr else 1.0
    n = len(raws)
    record = {"input": str(folder), "output": str(output), "format": fmt, "mode": "bracket" if hdr else "burst",
              "reference": burst.names[stats["reference"]], "reference_index": stats["reference"],
              "frames": [{**s, "name": burst.names[s["frame"]]} for s in stats["frames"]],
              "tile": tile, "robustness": None if hdr else robustness, "warp": None if hdr else warp,
              "spatial": None if hdr else spatial,
              "noise_source": noise_source,
              "noise_shot_per_site": shot.tolist(), "noise_read_per_site": read.tolist(),
              "hdr_scale": scale, "baseline_exposure_added": math.log2(scale), "device": str(dev)}
    record["super_resolution"] = super_resolution
    if super_resolution:
        record["size"] = [int(m.shape[-1]), int(m.shape[-2])]
        if fmt == "dng":
            _write_linear_dng(output, m, rraw, shot / n, read / n)
        else:
            _write_exr(output, m, rraw)
    elif fmt == "dng":
        _write_dng(output, m / scale, rraw, shot / (n if not hdr else scale), read / (n if not hdr else scale**2),
                   math.log2(scale), hdr)
    else:
        _write_exr(output, m, rraw)
    record["seconds"] = time.perf_counter() - t0
    sidecar = output.with_suffix(".json")
    with atomic_path(sidecar, ".json") as tmp:
        Path(tmp).write_text(json.dumps(record, indent=2))
    return record


def _write_dng(path: Path, x: np.ndarray, raw, shot: torch.Tensor, read: torch.Tensor, extra_ev: float,
               hdr: bool) -> None:
    """The merged normalised mosaic ``x (H, W)`` as a 16-bit DNG with the reference's metadata."""
    from rawfield.capture.dng import write_dng
    from rawfield.isp.cfa import channel_index_np

    black = np.reshape(raw.black_level_2x2(), (2, 2))
    white = 65535 if hdr else int(round(raw.white_level_max()))
    if hdr:
        black = np.zeros((2, 2))
    h, w = x.shape
    bmap = np.tile(black, (h // 2, w // 2))
    # clipped at white: a reader takes counts above it for rescaled data (a merge's ringing near white)
    counts = np.clip(np.round(bmap + x * (white - bmap)), 0, white).astype(np.uint16)
    md = raw.metadata
    cidx = channel_index_np(raw.cfa).reshape(-1)
    per_channel = [(float(np.mean(shot.numpy()[cidx == c])), float(np.mean(read.numpy()[cidx == c]))) for c in range(3)]
    kw = _dng_kw(raw)
    write_dng(path, counts, cfa=raw.cfa, black_level=black, white_level=white,
              as_shot_neutral=None if md.as_shot_wb is None else 1.0 / np.asarray(md.as_shot_wb),
              exposure_time=md.exposure_time, iso=md.iso, f_number=md.f_number, focal_length=md.focal_length,
              noise_profile=per_channel, baseline_exposure=(md.baseline_exposure or 0.0) + extra_ev,
              make=md.make or "rawfield", model=md.model or "merged", orientation=md.orientation, **kw)


def _dng_kw(raw) -> dict:
    """The reference's colour calibration as :func:`rawfield.capture.dng.write_dng` keywords."""
    cal = raw.metadata.calibration
    kw = {}
    if cal is not None:
        kw["color_matrix"] = cal.colour_matrices[0]
        kw["calibration_illuminant"] = 21 if abs(cal.illuminant_cct[0] - 6504) < 300 else 17
        if len(cal.colour_matrices) > 1:
            kw["color_matrix2"] = cal.colour_matrices[1]
            kw["calibration_illuminant2"] = 21 if abs(cal.illuminant_cct[1] - 6504) < 300 else 17
    return kw


def _write_linear_dng(path: Path, rgb: np.ndarray, raw, shot: torch.Tensor, read: torch.Tensor) -> None:
    """A super-resolved linear camera RGB ``(3, H, W)`` (normalised) as a 16-bit LinearRaw DNG with the
    reference's metadata (its black level kept, one value for all channels)."""
    from rawfield.capture.dng import write_dng

    black = float(np.mean(raw.black_level_2x2()))
    white = int(round(raw.white_level_max()))
    # clipped at white: a reader takes counts above it for rescaled data (and they would be highlights)
    counts = np.clip(np.round(black + rgb.transpose(1, 2, 0) * (white - black)), 0, white).astype(np.uint16)
    md = raw.metadata
    per_site = list(zip(shot.tolist(), read.tolist(), strict=True))
    per_channel = [per_site[0], per_site[1], per_site[3]]
    write_dng(path, counts, cfa=None, black_level=black, white_level=white,
              as_shot_neutral=None if md.as_shot_wb is None else 1.0 / np.asarray(md.as_shot_wb),
              exposure_time=md.exposure_time, iso=md.iso, f_number=md.f_number, focal_length=md.focal_length,
              noise_profile=per_channel, baseline_exposure=md.baseline_exposure or 0.0,
              make=md.make or "rawfield", model=md.model or "merged", orientation=md.orientation, **_dng_kw(raw))


def _write_exr(path: Path, x: np.ndarray, raw) -> None:
    """The merged mosaic ``(H, W)`` — or super-resolved camera RGB ``(3, H, W)`` — developed scene-linear
    (the reference's white balance and colour) as EXR."""
    from rawfield.capture.raw import RawImage
    from rawfield.isp.config import get_preset
    from rawfield.isp.process import develop
    from rawfield.workflows.develop import _chromaticities

    linear = x.ndim == 3
    img = RawImage((x if linear else x[None]).astype(np.float32), np.zeros((1, 1, 1), np.float32),
                   np.ones((1, 1, 1), np.float32), None if linear else raw.cfa, raw.metadata, None)
    lin = develop(img, get_preset("linear"), baseline_exposure=False)
    from rawfield.imageio import write_image

    write_image(path, lin, attributes={"chromaticities": _chromaticities("srgb")})
