"""Run folders: from a folder of raws to poses, a trained field and renders, re-runnable and resumable.

Layout of a run folder ``RUN``::

    run.json              input folder, frames and exposures, binning, radiance config, scene box,
                          colour (white balance + camera→sRGB matrix of the reference frame)
    poses/poses.json      normalised poses (ours); poses/sparse/0 the COLMAP model; poses/images previews
    checkpoints/last.pt   model, optimiser, RNG and step (exact resume)
    logs/train.jsonl      one line per training step (step, loss, PSNR)
    renders/              EXR (linear Rec.709/sRGB primaries, depth in Z), PNG, MP4

The model learns scene radiance in the camera's raw space at the reference exposure (RawNeRF).
Renders go through the same colour processing as ``develop``: white balance and the camera→sRGB
matrix of the reference frame, then (PNG/MP4) exposure, a tonemap and sRGB encoding.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from rawfield.errors import ConfigError, InvalidInputError
from rawfield.radiance.cameras import Camera


class Run:
    """Paths and metadata of one run folder."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.info_path = self.root / "run.json"
        self.poses_dir = self.root / "poses"
        self.poses_path = self.poses_dir / "poses.json"
        self.checkpoint = self.root / "checkpoints" / "last.pt"
        self.log = self.root / "logs" / "train.jsonl"
        self.renders = self.root / "renders"

    def info(self) -> dict:
        if not self.info_path.is_file():
            raise InvalidInputError("not a run folder (no run.json)", path=self.root,
                                    hint="train first: rawfield train FOLDER -o RUN")
        return json.loads(self.info_path.read_text())

    def write_info(self, info: dict) -> None:
        from rawfield._fs import atomic_path

        self.root.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.info_path, ".json") as tmp:
            Path(tmp).write_text(json.dumps(info, indent=2, default=_jsonable))


def _jsonable(v):
    if isinstance(v, np.ndarray | torch.Tensor):
        return np.asarray(v).tolist()
    if isinstance(v, tuple):
        return list(v)
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v))


def poses_for(folder: str | Path, run: Run, *, binning: int = 1, poses_from: str | Path | None = None,
              max_size: int = 1000, recompute: bool = False, progress=None):
    """The burst of ``folder`` and its normalised poses, estimated from the raws (or imported from
    ``poses_from``) once and kept in ``run/poses/poses.json``."""
    from rawfield.capture.burst import Burst
    from rawfield.capture.poses import Poses, estimate_poses, load_poses
    from rawfield.errors import PoseEstimationError

    try:
        full = Burst.from_folder(folder)  # poses from full-resolution previews, training on ``binning``
    except InvalidInputError as exc:
        raise PoseEstimationError(exc.message, path=exc.path, hint=exc.hint) from None
    burst = full if binning == 1 else Burst.from_folder(folder, binning=binning)
    if run.poses_path.is_file() and not recompute and poses_from is None:
        return burst, Poses.load(run.poses_path)
    if poses_from is not None:
        poses = load_poses(poses_from)
        common = [n for n in burst.names if n in poses.names]
        if len(common) < 3:
            raise PoseEstimationError(f"the imported poses match {len(common)} of the burst's {len(burst)} frames",
                                      path=Path(poses_from), hint="pose names must equal the raw files' stems")
        poses = poses.subset(common)
        for i, n in enumerate(poses.names):  # imported intrinsics are at the source images' size
            f = full.frames[full.names.index(n)]
            c = poses.camera(i, f.width, f.height)
            poses.intrinsics[i] = (c["fx"], c["fy"], c["cx"], c["cy"])
            poses.sizes[i] = (f.width, f.height)
    else:
        if len(burst) < 3:
            raise PoseEstimationError(f"{len(burst)} frame(s); structure from motion needs at least 3",
                                      path=Path(folder), hint="capture 3 or more overlapping frames")
        poses = estimate_poses(full, run.poses_dir, max_size=max_size, progress=progress)
    poses = poses.normalised()
    run.poses_dir.mkdir(parents=True, exist_ok=True)
    poses.save(run.poses_path)
    return burst, poses


def _colour(burst) -> dict:
    """White balance and camera→linear-sRGB matrix of the reference (longest-exposure) frame."""
    from rawfield.isp.pipeline import Pipeline, get_preset

    ref = int(np.argmax(burst.exposures))
    p = Pipeline(get_preset("default")).resolve(burst[ref])
    return {"reference": burst.names[ref], "wb": p.wb_gains.tolist(), "matrix": p.matrix.tolist(),
            "space": "srgb", "notes": p.notes}


def train(folder: str | Path, run_dir: str | Path, *, preset: str = "fast", steps: int | None = None,
          resume: bool = False, binning: int = 1, poses_from: str | Path | None = None, max_size: int = 1000,
          settings: dict | None = None, seconds: float | None = None, progress: bool = True, log=None) -> dict:
    """Poses (if needed), rays, and training of a radiance field on the burst in ``folder``.

    ``resume`` continues from ``run/checkpoints/last.pt`` with the stored config (``steps`` may
    raise the total). Without it, a run that already has a checkpoint is refused. ``seconds`` stops
    training after that wall-clock budget (checkpointed; ``--resume`` continues the schedule).
    Returns a summary (steps, seconds, last loss/PSNR, paths)."""
    from rawfield.radiance.model import get_preset
    from rawfield.radiance.train import RayBatchSource, Trainer

    run = Run(run_dir)
    say = log or (lambda msg: None)
    if resume and not run.checkpoint.is_file():
        raise ConfigError("nothing to resume (no checkpoints/last.pt)", hint="train without --resume first")
    if not resume and run.checkpoint.is_file():
        raise ConfigError(f"{run.root} already holds a trained model",
                          hint="pass --resume to continue it, or choose a new -o folder")
    if resume:
        info = run.info()
        from rawfield.radiance.model import RadianceConfig

        cfg = RadianceConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in info["config"].items()})
        if steps is not None:
            cfg = cfg.replace(steps=steps)
        binning = info["binning"]
        folder = info["input"] if folder is None else folder
    else:
        cfg = get_preset(preset).replace(**(settings or {}))
        if steps is not None:
            cfg = cfg.replace(steps=steps)
    say("poses")
    burst, poses = poses_for(folder, run, binning=binning, poses_from=poses_from, max_size=max_size, progress=say)
    from rawfield.radiance.dataset import burst_frames

    say(f"loading {len(poses)} posed frames")
    cams, images = burst_frames(burst, poses)
    aabb = torch.as_tensor(poses.bounds(), dtype=torch.float32)
    if not resume:
        run.write_info({"input": str(Path(folder).resolve()), "binning": binning, "preset": preset,
                        "config": asdict(cfg), "aabb": aabb.tolist(), "frames": burst.names,
                        "exposures": burst.exposures.tolist(), "camera": burst.camera,
                        "focal_length_mm": burst.frames[0].metadata.focal_length, "colour": _colour(burst),
                        "train_size": [cams[0].width, cams[0].height], "near": poses.near,
                        "far": poses.far, "pose_stats": poses.stats,
                        "created": time.strftime("%Y-%m-%d %H:%M:%S")})
    else:
        info["config"] = asdict(cfg)
        run.write_info(info)
    rays = RayBatchSource.from_frames(cams, images)
    trainer = Trainer(cfg, rays, aabb)
    if resume:
        trainer.load(run.checkpoint)
    t0 = time.perf_counter()
    start = trainer.step
    if seconds is None:
        history = trainer.train(checkpoint=run.checkpoint, progress=progress)
    else:  # a wall-clock budget, with a progress bar in seconds
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(TextColumn("train {task.fields[step]} steps  PSNR {task.fields[psnr]:.2f}"), BarColumn(),
                      TimeRemainingColumn(), transient=True, disable=not progress) as bar:
            task = bar.add_task("train", total=seconds, step=trainer.step, psnr=0.0)
            while trainer.step < cfg.steps and time.perf_counter() - t0 < seconds:
                trainer.train(until=min(trainer.step + 10, cfg.steps), progress=False)
                bar.update(task, completed=time.perf_counter() - t0, step=trainer.step,
                           psnr=trainer.history[-1]["psnr"])
        trainer.save(run.checkpoint)
        history = trainer.history
    run.log.parent.mkdir(parents=True, exist_ok=True)
    with open(run.log, "a") as f:
        for rec in history[start:]:
            f.write(json.dumps(rec) + "\n")
    last = history[-1] if history else {}
    return {"steps": trainer.step, "seconds": time.perf_counter() - t0, "loss": last.get("loss"),
            "psnr": last.get("psnr"), "frames": len(cams), "rays": len(rays), "checkpoint": str(run.checkpoint)}


def load_model(run_dir: str | Path | Run):
    """The trained model of a run (eval mode), its training cameras and ``run.json``."""
    from rawfield.capture.burst import Frame
    from rawfield.capture.poses import Poses
    from rawfield.radiance.dataset import camera_from_pose
    from rawfield.radiance.model import RadianceConfig, RadianceModel

    run = run_dir if isinstance(run_dir, Run) else Run(run_dir)
    info = run.info()
    if not run.checkpoint.is_file():
        raise InvalidInputError("the run has no checkpoint", path=run.root, hint="train it: rawfield train ... -o RUN")
    state = torch.load(run.checkpoint, weights_only=False)
    cfg = RadianceConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in state["config"].items()})
    n_groups = state["model"]["log_gain"].shape[0]
    model = RadianceModel(cfg, torch.tensor(info["aabb"]), n_groups)
    _load_resized(model, state["model"])
    if state.get("grid") is not None and model.grid is not None:
        model.grid.density, model.grid.occupied = state["grid"]
    model.eval()
    poses = Poses.load(run.poses_path)
    cams = []
    for i, n in enumerate(poses.names):
        w, h = info.get("train_size") or [int(v) for v in poses.sizes[i]]
        cams.append(camera_from_pose(poses, i, Frame(Path(n), w, h, None, None)))
    return model, cams, info


def _load_resized(model: torch.nn.Module, state: dict) -> None:
    """``load_state_dict`` that adopts the checkpoint's shape for parameters/buffers that grew
    during training (coarse-to-fine grids)."""
    own = dict(model.named_parameters()) | dict(model.named_buffers())
    for name, value in state.items():
        if name in own and own[name].shape != value.shape:
            mod_name, _, attr = name.rpartition(".")
            mod = model.get_submodule(mod_name) if mod_name else model
            if isinstance(own[name], torch.nn.Parameter):
                setattr(mod, attr, torch.nn.Parameter(torch.empty_like(value), requires_grad=own[name].requires_grad))
            else:
                mod.register_buffer(attr, torch.empty_like(value))
    model.load_state_dict(state)


# ------------------------------------------------------------------------------------------ paths


def _slerp_c2w(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation, Slerp

    rots = Rotation.from_matrix(np.stack([a[:, :3], b[:, :3]]))
    r = Slerp([0, 1], rots)(t).as_matrix()
    return np.concatenate([r, ((1 - t) * a[:, 3] + t * b[:, 3])[:, None]], 1)


def camera_path(cams: list[Camera], path: str, frames: int = 30) -> list[Camera]:
    """``frame:I`` (training camera I), ``between:I`` (the novel view halfway between cameras I
    and I+1), ``interpolate`` (``frames`` views along the training
    cameras in order, rotations slerped) or ``spiral`` (around the mean pose, LLFF-style, radius
    from the cameras' spread, looking at the point they all look at)."""
    from rawfield.capture.poses import look_at_centre

    def like(c: Camera, c2w: np.ndarray) -> Camera:
        return Camera(c.width, c.height, c.fx, c.fy, c.cx, c.cy, c2w, c.distortion, None, 1.0)

    if path.startswith("frame:"):
        try:
            i = int(path.split(":", 1)[1])
            return [like(cams[i], cams[i].c2w)]
        except (ValueError, IndexError):
            raise InvalidInputError(f"bad path {path!r}", hint=f"frame:I with 0 <= I < {len(cams)}") from None
    if path.startswith("between:"):
        try:
            i = int(path.split(":", 1)[1])
            return [like(cams[i], _slerp_c2w(cams[i].c2w, cams[i + 1].c2w, 0.5))]
        except (ValueError, IndexError):
            raise InvalidInputError(f"bad path {path!r}", hint=f"between:I with 0 <= I < {len(cams) - 1}") from None
    if path == "interpolate":
        out = []
        for k in range(frames):
            u = k / max(frames - 1, 1) * (len(cams) - 1)
            i = min(int(u), len(cams) - 2) if len(cams) > 1 else 0
            c2w = _slerp_c2w(cams[i].c2w, cams[min(i + 1, len(cams) - 1)].c2w, u - i)
            out.append(like(cams[i], c2w))
        return out
    if path == "spiral":
        c2ws = np.stack([c.c2w for c in cams])
        centre = c2ws[:, :, 3].mean(0)
        target = look_at_centre(c2ws)
        spread = np.percentile(np.abs(c2ws[:, :, 3] - centre), 70, 0)
        down = c2ws[:, :, 1].mean(0)
        out = []
        for k in range(frames):
            a = 2 * math.pi * k / frames
            pos = centre + spread * np.array([math.cos(a), math.sin(a) * 0.5, math.sin(a)])
            fwd = (target - pos) / np.linalg.norm(target - pos)
            right = np.cross(down, fwd)
            right /= np.linalg.norm(right)
            out.append(like(cams[0], np.stack([right, np.cross(fwd, right), fwd, pos], 1)))
        return out
    raise InvalidInputError(f"unknown path {path!r}", hint="use spiral, interpolate, frame:I or between:I")


# --------------------------------------------------------------------------------------- rendering


def to_display(rgb_raw: torch.Tensor, colour: dict, *, ev: float = 0.0, tonemap: str = "agx",
               linear: bool = False) -> torch.Tensor:
    """Raw-space render ``(H, W, 3)`` → ``(3, H, W)``: white balance and camera→sRGB matrix, then
    (``linear`` False) exposure ``ev``, ``tonemap`` and sRGB encoding; linear keeps scene values."""
    from rawfield.isp.pipeline import Pipeline, get_preset

    cfg = get_preset("linear" if linear else "default").replace(tonemap="none" if linear else tonemap,
                                                               clip_highlights=False)
    x = rgb_raw.permute(2, 0, 1).contiguous()
    with torch.no_grad():
        return Pipeline(cfg).render(x, None, torch.tensor(colour["wb"]), torch.tensor(colour["matrix"]),
                                    0.0 if linear else ev)


def render(run_dir: str | Path, *, path: str = "frame:0", frames: int = 30, evs: tuple[float, ...] = (0.0,),
           focus: float | str | None = None, focus_pixel: tuple[int, int] | None = None,
           aperture_radius: float = 0.0, lens_samples: int = 16, tonemap: str = "agx",
           formats: tuple[str, ...] = ("exr",), scale: float = 1.0, name: str | None = None,
           progress: bool = True) -> list[Path]:
    """Render a camera path of a trained run into ``run/renders/<name>/``.

    Each view is rendered once in linear light; every EV of ``evs`` is a re-exposure of that render
    (``·2^EV``, no re-render). ``focus`` (scene units along the optical axis) or ``"auto"`` (the
    rendered depth at ``focus_pixel``, default the centre) with ``aperture_radius`` > 0 refocuses
    through a thin lens with ``lens_samples`` rays per pixel. ``formats``: exr (linear, depth in Z),
    png (tonemapped sRGB, one per EV), mp4 (one video per EV, needs OpenCV). Returns the files."""
    from rawfield.imageio import write_image
    from rawfield.isp.encode import quantise
    from rawfield.radiance.render import autofocus, render_view, write_exr

    bad = set(formats) - {"exr", "png", "mp4"}
    if bad:
        raise InvalidInputError(f"unknown format(s) {', '.join(sorted(bad))}", hint="use exr, png or mp4")
    run = Run(run_dir)
    model, cams, info = load_model(run)
    views = camera_path(cams, path, frames)
    if scale != 1.0:
        views = [v.scaled(scale) for v in views]
    name = name or _render_name(path, focus, aperture_radius)
    out_dir = run.renders / name
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    videos: dict[float, list[np.ndarray]] = {ev: [] for ev in evs}
    from rich.progress import Progress

    bar = Progress(transient=True, disable=not progress or len(views) < 2)
    bar.start()
    task = bar.add_task(f"render {name}", total=len(views))
    for k, cam in enumerate(views):
        f = None
        if aperture_radius > 0:
            if focus == "auto" or focus is None:
                pin = render_view(model, cam)
                px = focus_pixel or (cam.width // 2, cam.height // 2)
                f = autofocus(pin["depth"], cam, px)
            else:
                f = float(focus)
        out = render_view(model, cam, aperture_radius=aperture_radius, focus_distance=f, lens_samples=lens_samples)
        stem = f"{k:03d}" if len(views) > 1 else "view"
        if "exr" in formats:
            lin = to_display(out["rgb"], info["colour"], linear=True).permute(1, 2, 0)
            written.append(write_exr(out_dir / f"{stem}.exr", lin, out["depth"]))
        for ev in evs:
            if "png" in formats or "mp4" in formats:
                img = quantise(to_display(out["rgb"], info["colour"], ev=ev, tonemap=tonemap), 8).transpose(1, 2, 0)
                if "png" in formats:
                    written.append(write_image(out_dir / f"{stem}_ev{ev:+g}.png", np.ascontiguousarray(img)))
                if "mp4" in formats:
                    videos[ev].append(img)
        bar.advance(task)
    bar.stop()
    for ev, imgs in videos.items():
        if imgs:
            written.append(_write_mp4(out_dir / f"video_ev{ev:+g}.mp4", imgs))
    meta = {"path": path, "views": len(views), "evs": list(evs), "focus": focus, "focus_used": f,
            "aperture_radius": aperture_radius, "lens_samples": lens_samples, "tonemap": tonemap,
            "formats": list(formats), "files": [p.name for p in written]}
    (out_dir / "render.json").write_text(json.dumps(meta, indent=2))
    return written


def _render_name(path: str, focus, aperture_radius: float) -> str:
    base = path.replace(":", "")
    if aperture_radius > 0:
        base += f"_focus{focus if isinstance(focus, str) or focus is None else f'{focus:g}'}_ap{aperture_radius:g}"
    return base


def _write_mp4(path: Path, frames: list[np.ndarray], fps: int = 24) -> Path:
    try:
        import cv2
    except ImportError:
        raise InvalidInputError("mp4 output needs OpenCV", hint="pip install opencv-python-headless, "
                                "or use --format png") from None
    from rawfield._fs import atomic_path

    h, w = frames[0].shape[:2]
    with atomic_path(path, ".mp4") as tmp:
        vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        for f in frames:
            vw.write(np.ascontiguousarray(f[..., ::-1]))
        vw.release()
    return path
