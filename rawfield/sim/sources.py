"""Sources for ``rawfield simulate``: a single image, or a multi-view set (NeRF ``transforms_*.json``),
and :func:`simulate_burst`, which writes DNG bursts of them.

Images are read with OpenImageIO; 8/16-bit files are taken as sRGB-encoded and decoded to linear,
float files (EXR) as linear. RGBA images are alpha-composited over ``background`` in linear light.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rawfield.errors import InvalidInputError
from rawfield.imageio import load_linear as load_image
from rawfield.isp.noise import NoiseModel
from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, simulate_capture, write_capture


@dataclass
class SceneView:
    """One view: linear sRGB radiance ``(3, H, W)``, its name, and (multi-view sets) its camera
    from the transforms file: ``width height fx fy cx cy`` (pixels, at ``radiance``'s size),
    ``c2w (3, 4)`` OpenCV and ``distortion``, as :meth:`rawfield.capture.poses.Poses.camera` gives."""

    name: str
    radiance: torch.Tensor
    camera: dict | None = None


def load_scene(path: str | Path, *, frames: int | None = None, background: float = 1.0,
               max_size: int | None = None) -> list[SceneView]:
    """An image file → one view; a scene folder of image files with poses (any posed layout of
    :mod:`rawfield.capture.datasets`: ``transforms*.json``, COLMAP, LLFF) → its training views in
    order with their cameras at the loaded size, at most ``frames`` views."""
    from rawfield.capture.datasets import load_dataset

    path = Path(path)
    if path.is_file() and path.suffix.lower() != ".json":
        return [SceneView(path.stem, load_image(path, background=background, max_size=max_size))]
    ds = load_dataset(path.parent if path.is_file() else path)
    if ds.poses is None or ds.kind != "image":
        raise InvalidInputError(f"a {ds.layout} scene of {ds.kind} files without poses cannot be simulated", path=path,
                                hint="give an image, or a scene of images with poses (transforms, COLMAP, LLFF)")
    views = []
    for name in ds.names("train")[:frames]:
        fr = ds.frame(name)
        img = load_image(fr.path, background=background, max_size=max_size)
        h, w = img.shape[-2:]
        views.append(SceneView(name, img, ds.poses.camera(ds.poses.index(name), w, h)))
    return views


def handheld_motion(frames: int, shake: float, seed: int = 0) -> list[dict]:
    """Per-frame camera motion of a handheld burst: translations ``dy, dx`` ~ N(0, shake²) pixels and a
    roll ``angle`` ~ N(0, (0.05°·shake)²), frame 0 still (the reference). Seeded."""
    g = np.random.default_rng(seed)
    out = [{"dy": 0.0, "dx": 0.0, "angle_deg": 0.0}]
    for _ in range(frames - 1):
        dy, dx = g.normal(0.0, shake, 2)
        out.append({"dy": float(dy), "dx": float(dx), "angle_deg": float(g.normal(0.0, 0.05 * shake))})
    return out


def moved(radiance: torch.Tensor, dy: float, dx: float, angle_deg: float = 0.0) -> torch.Tensor:
    """``radiance (3, H, W)`` seen by a camera moved by ``(dy, dx)`` pixels and rolled by ``angle``
    about the centre (bicubic, borders replicated; kornia ``warp_affine``)."""
    import kornia

    h, w = radiance.shape[-2:]
    centre = torch.tensor([[w / 2 - 0.5, h / 2 - 0.5]])
    m = kornia.geometry.transform.get_rotation_matrix2d(centre, torch.tensor([float(angle_deg)]), torch.ones(1, 2))
    m[:, 0, 2] += float(dx)
    m[:, 1, 2] += float(dy)
    return kornia.geometry.transform.warp_affine(radiance[None], m, (h, w), mode="bicubic",
                                                 padding_mode="border", align_corners=True)[0]


def motion_displacement(motion: dict, ys: np.ndarray, xs: np.ndarray, h: int, w: int) -> np.ndarray:
    """Where the points ``(ys, xs)`` (pixels, any equal shapes) of the reference view appear in a frame
    :func:`moved` by ``motion`` (``dy, dx, angle_deg``; an ``h × w`` image), as displacements ``(..., 2)``
    (dy, dx, pixels): the truth an alignment of that frame onto the reference should find."""
    a = np.radians(motion["angle_deg"])
    c, s = np.cos(a), np.sin(a)
    cx, cy = w / 2 - 0.5, h / 2 - 0.5  # kornia's rotation about the centre, counter-clockwise on screen
    x = c * (xs - cx) + s * (ys - cy) + cx + motion["dx"]
    y = -s * (xs - cx) + c * (ys - cy) + cy + motion["dy"]
    return np.stack([y - ys, x - xs], -1)


def with_moving_square(radiance: torch.Tensor, frame: int, step: float) -> torch.Tensor:
    """A bright square (a sixth of the height) crossing the scene by ``step`` pixels per frame: a
    moving object the camera motion does not explain (a ghosting test)."""
    out = radiance.clone()
    h, w = out.shape[-2:]
    s = max(h // 6, 4)
    x0 = int(round(w / 4 + frame * step)) % max(w - s, 1)
    y0 = h // 2 - s // 2
    out[:, y0 : y0 + s, x0 : x0 + s] = torch.tensor([0.9, 0.2, 0.1])[:, None, None]
    return out


def simulate_burst(views: list[SceneView], outdir: str | Path, sensor: Sensor, settings: CaptureSettings, *,
                   frames: int = 1, motion: list[dict] | None = None, moving_step: float = 0.0,
                   clean: bool = False, downsample: int = 1) -> list[Path]:
    """Write DNGs of scene ``views``: one frame per view of a multi-view set, or ``frames`` frames
    (new noise each, seeds ``settings.seed + i``) of a single view, each moved by ``motion[i]``
    (:func:`handheld_motion`) and with a square moving ``moving_step`` px per frame when given. Files
    are ``outdir/<view>_<i>.dng`` (one view) or ``outdir/<n>_<view>.dng`` (a set), in capture order.
    A set's true cameras go beside them in ``outdir/transforms.json`` (``file_path``s = the DNGs),
    so ``rawfield train outdir`` uses them instead of estimating poses. ``clean``: each frame's
    noise-free capture too (the same exposure, motion and quantisation, no noise), as
    ``outdir/clean/<name>.dng`` — the truth a merge or a denoiser is scored against. ``downsample`` k > 1:
    each frame is moved at the view's full size (its motion × k: ``motion`` is in the burst's pixels), then
    area-downsampled k× and mosaiced, so detail above the mosaic's Nyquist aliases differently in each
    frame; its full-size noise-free linear camera RGB (normalised: 1 = white, not clipped) goes to
    ``outdir/truth/<name>.exr`` — the truth of a super-resolution."""
    outdir = Path(outdir)
    jobs = [(v, i) for v in views for i in range(frames if len(views) == 1 else 1)]
    paths = []
    for n, (view, i) in enumerate(jobs):
        st = dataclasses.replace(settings, seed=settings.seed + n)
        radiance = view.radiance
        if moving_step:
            radiance = with_moving_square(radiance, i, moving_step)
        if motion is not None and len(views) == 1:
            mv = motion[i]
            radiance = moved(radiance, mv["dy"] * downsample, mv["dx"] * downsample, mv["angle_deg"])
        name = f"{view.name}_{i:03d}.dng" if len(views) == 1 else f"{n:03d}_{view.name}.dng"
        if downsample > 1:
            from rawfield.imageio import write_image

            linear = dataclasses.replace(sensor, cfa=None, noise=NoiseModel(shot=[0.0] * 3, read=[0.0] * 3))
            truth = simulate_capture(Scene(radiance), linear, st, normalised=True).counts
            (outdir / "truth").mkdir(parents=True, exist_ok=True)
            write_image(outdir / "truth" / f"{Path(name).stem}.exr", truth.permute(1, 2, 0).numpy())
            h, w = radiance.shape[-2] // downsample, radiance.shape[-1] // downsample
            radiance = torch.nn.functional.avg_pool2d(radiance[None, :, : h * downsample, : w * downsample],
                                                      downsample)[0]
        cap = simulate_capture(Scene(radiance), sensor, st)
        paths.append(write_capture(outdir / name, cap, sensor))
        if clean:
            quiet = dataclasses.replace(sensor, noise=NoiseModel(shot=[0.0] * 3, read=[0.0] * 3))
            write_capture(outdir / "clean" / name, simulate_capture(Scene(radiance), quiet, st), quiet)
    if len(views) > 1 and all(v.camera is not None for v in views):
        from rawfield.capture.poses import Poses, to_transforms

        cams = [v.camera for v in views]
        poses = Poses([p.stem for p in paths], np.stack([c["c2w"] for c in cams]),
                      np.asarray([(c["width"], c["height"]) for c in cams], dtype=np.int64),
                      np.asarray([(c["fx"], c["fy"], c["cx"], c["cy"]) for c in cams]),
                      np.asarray([c["distortion"] for c in cams]))
        to_transforms(poses, outdir / "transforms.json", [p.name for p in paths],
                      {"rawfield": {"simulated": True, "shutter": settings.shutter, "iso": settings.iso}})
    return paths
