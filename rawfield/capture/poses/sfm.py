"""Poses estimated from the raws themselves: ISP previews → pycolmap structure from motion.

Preview making (:func:`make_previews`): bilinear develop in linear light, each frame scaled by
1 / its relative exposure so a bracket matches, one brightness gain for the whole burst (median
99th percentile of the reference frame to 90%), area downsampling to ``max_size`` and a light
Gaussian blur (σ set from the measured noise, :func:`rawfield.isp.noise.noise_sigma`) against
low-light noise, sRGB 8-bit PNG. Structure from motion: SIFT, exhaustive matching and incremental
mapping (Schönberger & Frahm 2016, COLMAP), one shared camera.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from rawfield.capture.poses.formats import from_colmap
from rawfield.capture.poses.model import Poses
from rawfield.errors import PoseEstimationError


def make_previews(burst, outdir: str | Path, *, max_size: int = 1000, blur_sigma: float | None = None,
                  target_noise: float = 0.01) -> list[Path]:
    """ISP previews of every frame for feature matching (see module doc) → ``outdir/<name>.png``.

    ``blur_sigma`` None: chosen per frame from its measured noise (:func:`noise_sigma` of the
    sRGB preview) so that about ``target_noise`` is left (a Gaussian of σ px divides white noise
    by 2√π·σ), between 0.5 and 3 px."""
    import torch
    import torch.nn.functional as F

    from rawfield.imageio import write_image
    from rawfield.isp.config import get_preset
    from rawfield.isp.encode import encode
    from rawfield.isp.noise import noise_sigma
    from rawfield.isp.process import develop

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    cfg = get_preset("linear").replace(demosaic="bilinear", orient=False)
    gain, paths = None, []
    for frame, raw in zip(burst.frames, burst, strict=True):
        lin = torch.from_numpy(develop(raw, cfg, ev=-math.log2(frame.gain))).permute(2, 0, 1)
        s = min(1.0, max_size / max(lin.shape[-2:]))
        if s < 1:
            size = (max(1, round(lin.shape[-2] * s)), max(1, round(lin.shape[-1] * s)))
            lin = F.interpolate(lin[None], size=size, mode="area")[0]
        if gain is None:  # one gain for the burst: the reference frame's 99th percentile → 0.9
            hi = float(torch.quantile(lin.mean(0).flatten()[::7], 0.99))
            gain = 0.9 / max(hi, 1e-6)
        img = encode((lin * gain).clamp(0, 1), "srgb")
        sigma = blur_sigma
        if sigma is None:
            sigma = min(max(noise_sigma(img) / (target_noise * 2 * math.sqrt(math.pi)), 0.5), 3.0)
        if sigma > 0:
            import kornia

            k = 2 * math.ceil(3 * sigma) + 1
            img = kornia.filters.gaussian_blur2d(img[None], (k, k), (sigma, sigma), "reflect")[0]
        u8 = (img.permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)
        paths.append(write_image(outdir / f"{frame.name}.png", u8))
    return paths


def run_sfm(images: str | Path, workdir: str | Path, *, single_camera: bool = True,
            camera_model: str = "SIMPLE_RADIAL", seed: int = 0, min_registered: float = 0.9, progress=None):
    """SIFT + exhaustive matching + incremental mapping (COLMAP) on the images in ``images``;
    writes ``workdir/database.db`` and ``workdir/sparse/0``. Returns the largest
    ``pycolmap.Reconstruction`` (None when nothing reconstructs); when fewer than
    ``min_registered`` of the images register, the mapping is retried with a relaxed initial pair."""
    import pycolmap

    workdir = Path(workdir)
    db, sparse = workdir / "database.db", workdir / "sparse"
    for p in (db, sparse):
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    sparse.mkdir(parents=True)
    pycolmap.set_random_seed(seed)
    pycolmap.logging.minloglevel = max(pycolmap.logging.minloglevel, 2)  # errors only: COLMAP's INFO is noise here
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    mode = pycolmap.CameraMode.SINGLE if single_camera else pycolmap.CameraMode.PER_IMAGE
    if progress is not None:
        progress("SIFT features")
    pycolmap.extract_features(db, images, camera_mode=mode, reader_options=reader)
    if progress is not None:
        progress("matching")
    pycolmap.match_exhaustive(db)
    n_images = sum(1 for p in Path(images).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".tif", ".tiff"))
    best = None
    # COLMAP's initial pair needs 16° of triangulation angle (wide photo collections); a handheld,
    # forward-facing burst may have less: retry the mapping (features and matches kept) relaxed.
    for angle, inliers in ((16.0, 100), (4.0, 50)):
        opts = pycolmap.IncrementalPipelineOptions()
        opts.min_model_size = 3
        opts.random_seed = seed
        opts.multiple_models = False
        opts.mapper.init_min_tri_angle = angle
        opts.mapper.init_min_num_inliers = inliers
        if progress is not None:
            progress(f"incremental mapping (initial pair ≥ {angle:g}°)")
        shutil.rmtree(sparse, ignore_errors=True)
        sparse.mkdir(parents=True)
        recs = pycolmap.incremental_mapping(db, images, sparse, opts)
        cand = max(recs.values(), key=lambda r: r.num_reg_images(), default=None)
        if cand is not None and (best is None or cand.num_reg_images() > best.num_reg_images()):
            best = cand
        if best is not None and best.num_reg_images() >= min_registered * n_images:
            break
    if best is not None:
        (sparse / "0").mkdir(exist_ok=True)
        best.write(str(sparse / "0"))
    return best


def estimate_poses(burst, workdir: str | Path, *, max_size: int = 1000, min_registered: float = 0.6,
                   camera_model: str = "SIMPLE_RADIAL", seed: int = 0, progress=None) -> Poses:
    """Poses of a :class:`~rawfield.capture.burst.Burst` from its own raws (module doc).

    Writes ``workdir/images/*.png`` (previews), ``workdir/database.db`` and the COLMAP model
    ``workdir/sparse/0``. Intrinsics are at the burst frames' resolution (previews rescaled back).

    Raises:
        PoseEstimationError: fewer than 3 frames, or fewer than ``min_registered`` of the frames
            (and fewer than 3) registered — naming the frames left out and what to try.
    """
    if len(burst) < 3:
        raise PoseEstimationError(f"{len(burst)} frame(s); structure from motion needs at least 3",
                                  path=burst.frames[0].path.parent if len(burst) else None,
                                  hint="capture 3 or more overlapping frames from different viewpoints")
    workdir = Path(workdir)
    images = workdir / "images"
    if images.exists():
        shutil.rmtree(images)

    def step(msg: str) -> None:
        if progress is not None:
            progress(msg)

    step(f"previews of {len(burst)} frames")
    make_previews(burst, images, max_size=max_size)
    rec = run_sfm(images, workdir, single_camera=True, camera_model=camera_model, seed=seed, progress=progress)
    names = burst.names
    registered = {Path(rec.images[i].name).stem for i in rec.reg_image_ids()} if rec is not None else set()
    missing = [n for n in names if n not in registered]
    if len(registered) < 3 or len(registered) < min_registered * len(names):
        raise PoseEstimationError(
            f"structure from motion registered {len(registered)} of {len(names)} frames"
            + (f"; not registered: {', '.join(missing[:8])}" + (" ..." if len(missing) > 8 else "") if missing else ""),
            path=burst.frames[0].path.parent,
            hint="frames need overlap and texture: capture more views with smaller steps, avoid blur, "
                 "try a larger --max-size, or import known poses (--poses COLMAP folder / transforms.json)")
    poses = from_colmap(rec, source="rawfield (pycolmap on ISP previews)")
    poses.stats["not_registered"] = missing
    # previews were downsampled: intrinsics back to the frame size
    for i, n in enumerate(poses.names):
        f = burst.frames[names.index(n)]
        sx, sy = f.width / poses.sizes[i][0], f.height / poses.sizes[i][1]
        poses.intrinsics[i] *= (sx, sy, sx, sy)
        poses.sizes[i] = (f.width, f.height)
    return poses
