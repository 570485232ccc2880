"""The radiance workflow: run folders from a folder of raws to poses, a trained field and renders,
re-runnable and resumable (``rawfield poses / train / render / refocus / reexpose``).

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
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from rawfield.errors import ConfigError, InvalidInputError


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


def hold_out(ds, every: int) -> list[str]:
    """Mark every ``every``-th frame of ``ds`` (0, K, 2K, ... in file order: LLFF's ``llffhold``) as held out
    when its layout has no test split of its own; returns the held-out names (``every`` 0: none)."""
    if ds.names("test") or every <= 0 or len(ds.frames) < 2:
        return ds.names("test")
    for i, f in enumerate(ds.frames):
        if i % every == 0:
            f.split = "test"
    return ds.names("test")


def binning_for(ds, size: int) -> int:
    """The Bayer-aware binning of a raw scene's frames for a longer side of ``size`` px: 2 where half the
    frame is still at least ``size``, else 1."""
    from rawfield.capture.raw import read_raw

    first = next(f for f in ds.frames if f.split == "train")
    h, w = read_raw(first.path).data.shape[-2:]
    return 2 if max(h, w) // 2 >= size else 1


def load_scene(folder: str | Path, *, layout: str | None = None, holdout: int = 8, size: int | None = None):
    """The dataset of ``folder`` with its held-out split (:func:`hold_out`) and, for LLFF, the ``images_N/``
    folder at ``size``."""
    from rawfield.capture.datasets import load_dataset

    ds = load_dataset(folder, layout, size=size)
    hold_out(ds, holdout)
    return ds


def poses_for(folder: str | Path, run: Run, *, binning: int = 1, poses_from: str | Path | None = None,
              max_size: int = 1000, recompute: bool = False, progress=None, layout: str | None = None,
              holdout: int = 0, size: int | None = None):
    """The scene in ``folder`` (any layout of :mod:`rawfield.capture.datasets`, detected unless
    ``layout`` is given), its training frames (a burst at ``binning``, image frames at most ``size`` px;
    every ``holdout``-th frame held out where the layout has no test split) and the normalised poses of
    all its frames, kept in ``run/poses/poses.json``. Poses come from the layout, else are imported
    from ``poses_from``, else estimated from the raws by structure from motion. Returns
    ``(dataset, burst, poses)``."""
    from rawfield.capture.poses import Poses, estimate_poses, load_poses
    from rawfield.errors import PoseEstimationError

    ds = load_scene(folder, layout=layout, holdout=holdout, size=size)
    if size and ds.kind == "raw":  # raw frames keep their Bayer samples: 2×2 binning where that still fits
        binning = binning_for(ds, size)
    burst = ds.burst("train", binning, size)
    if run.poses_path.is_file() and not recompute and poses_from is None:
        return ds, burst, Poses.load(run.poses_path)
    full = ds.burst(None, 1)  # poses and previews of every frame (held-out ones too) at full resolution
    if poses_from is not None:
        poses = load_poses(poses_from)
        common = [n for n in full.names if n in poses.names]
        if len(common) < 3:
            raise PoseEstimationError(f"the imported poses match {len(common)} of the burst's {len(burst)} frames",
                                      path=Path(poses_from), hint="pose names must equal the raw files' stems")
        poses = poses.subset(common)
        for i, n in enumerate(poses.names):  # imported intrinsics are at the source images' size
            f = full.frames[full.names.index(n)]
            c = poses.camera(i, f.width, f.height)
            poses.intrinsics[i] = (c["fx"], c["fy"], c["cx"], c["cy"])
            poses.sizes[i] = (f.width, f.height)
    elif ds.poses is not None:
        poses = ds.poses
    else:
        if len(burst) < 3:
            raise PoseEstimationError(f"{len(burst)} frame(s); structure from motion needs at least 3",
                                      path=Path(folder), hint="capture 3 or more overlapping frames")
        poses = estimate_poses(full, run.poses_dir, max_size=max_size, progress=progress)
    poses = poses.normalised()
    run.poses_dir.mkdir(parents=True, exist_ok=True)
    poses.save(run.poses_path)
    return ds, burst, poses


def _colour(burst) -> dict:
    """White balance and camera→linear-sRGB matrix of the reference (longest-exposure) frame
    (identity for image frames, which are linear sRGB already)."""
    from rawfield.capture.datasets import ImageFrames

    if isinstance(burst, ImageFrames):
        return {"reference": burst.names[0], "wb": [1.0, 1.0, 1.0], "matrix": np.eye(3).tolist(), "space": "srgb",
                "notes": ["image frames: linear sRGB, no white balance or colour matrix"]}
    from rawfield.isp.config import get_preset
    from rawfield.isp.pipeline import Pipeline

    ref = int(np.argmax(burst.gains))
    p = Pipeline(get_preset("default")).resolve(burst[ref])
    return {"reference": burst.names[ref], "wb": p.wb_gains.tolist(), "matrix": p.matrix.tolist(),
            "space": "srgb", "notes": p.notes}


def auto_preset(ds, capture: str | None = None) -> tuple[str, str]:
    """The radiance preset ``preset="auto"`` trains the dataset ``ds`` with, and why: ``fast`` (a bounded
    box) when its frames are images with an alpha channel — an object cut out from its background, as
    Blender's synthetic scenes —; ``forward`` (LLFF's NDC) for a forward-facing capture (``capture``, the
    kind :func:`rawfield.radiance.space.classify_capture` found); ``unbounded`` (scene contraction, mip-NeRF
    360) for every other capture: raw frames and opaque photographs see walls and floors that run past any box."""
    from rawfield.imageio import has_alpha

    train = [f for f in ds.frames if f.split == "train"] or ds.frames
    if ds.kind == "image" and train and has_alpha(train[0].path):
        return "fast", "image frames with alpha: an object on its background, a bounded box"
    if capture == "forward":
        return "forward", f"a forward-facing capture of {ds.kind} frames: NDC"
    return "unbounded", (f"{ds.kind} frames without alpha, an {capture or 'unclassified'} capture: "
                         "surroundings that run past any box")


def loss_for(ds) -> str:
    """The loss a dataset trains with unless one is given: ``srgb`` (L2 of sRGB encodings, NeRF's loss on 8-bit
    photographs) for display-referred image frames (8/16-bit files), else ``rawnerf`` (raw and linear EXR frames:
    RawNeRF's weighted L2)."""
    from rawfield.imageio import is_display_referred

    train = [f for f in ds.frames if f.split == "train"] or ds.frames
    return "srgb" if ds.kind == "image" and train and is_display_referred(train[0].path) else "rawnerf"


SPACE_FOR_CAPTURE = {"forward": "ndc", "inward": "contract", "360": "contract"}
"""The scene space each kind of capture trains in where the preset does not fix a bounded box."""


def scene_space(cfg, poses, train_names: list[str], space: str | None = None):
    """``cfg`` with its scene space made concrete (``space`` overrides the preset's), the scene box
    ``(2, 3)`` and a record for ``run.json``: NDC gets its frame from the training cameras
    (:meth:`~rawfield.radiance.space.NDCSpace.for_cameras`, near plane from the poses' near bound); the box
    and the contraction's inner box come from :meth:`~rawfield.capture.poses.Poses.scene_box`."""
    from rawfield.radiance.space import NDCSpace

    kind = space or cfg.space_kind
    if kind not in ("box", "contract", "ndc"):
        from rawfield.errors import unknown_method

        raise unknown_method("scene space", kind, ["box", "contract", "ndc"])
    cfg = cfg.replace(space=kind, contract=kind == "contract")
    aabb = torch.as_tensor(poses.scene_box(), dtype=torch.float32)
    record: dict = {"kind": kind}
    if kind == "ndc":
        idx = [poses.index(n) for n in train_names if n in poses.names]
        near = poses.near if poses.near else float(np.percentile(poses.camera_depths(), 5))
        ndc = NDCSpace.for_cameras(poses.c2w[idx], poses.intrinsics[idx], poses.sizes[idx], near)
        cfg = cfg.replace(ndc_frame=ndc.frame)
        record.update(ndc.describe())
    else:
        record["box"] = aabb.tolist()
        record["near"] = cfg.near
    return cfg, aabb, record


def resolve_config(ds, poses, train_names: list[str], *, preset: str = "auto", settings: dict | None = None,
                   steps: int | None = None, space: str | None = None, log=None):
    """What ``rawfield train`` trains on a scene, before sizing: ``(cfg, aabb, record)``. The capture
    classified from its cameras (:func:`~rawfield.radiance.space.classify_capture`), the preset
    (``auto``: :func:`auto_preset`), ``settings`` over it, the loss for the frames unless ``settings``
    names one (:func:`loss_for`), ``steps``, and the scene space (:func:`scene_space`; ``space``
    overrides). ``record``: ``{"preset", "preset_chosen", "capture", "space"}`` for ``run.json``. The
    benchmarks call this too, so what they train is what a user trains."""
    from rawfield.radiance.config import get_preset
    from rawfield.radiance.space import classify_capture

    say = log or (lambda msg: None)
    capture, measures = classify_capture(poses.c2w)
    chosen = None
    if preset == "auto":
        preset, why = auto_preset(ds, capture)
        chosen = f"auto: {why}"
        say(f"preset {preset} ({why}; --preset chooses another)")
    given = dict(settings or {})
    cfg = get_preset(preset).replace(**given)
    if "loss" not in given and (loss := loss_for(ds)) != cfg.loss:
        cfg = cfg.replace(loss=loss)
        say(f"loss {loss} (8-bit image frames: the error of their sRGB values; --loss chooses another)")
    if steps is not None:
        cfg = cfg.replace(steps=steps)
    cfg, aabb, space_record = scene_space(cfg, poses, train_names, space)
    say(f"capture {capture} ({measures['axis_spread_deg']:.0f}° between optical axes); space {cfg.space_kind}")
    return cfg, aabb, {"preset": preset, "preset_chosen": chosen, "capture": {"kind": capture, **measures},
                       "space": space_record}


def train(folder: str | Path, run_dir: str | Path, *, preset: str = "auto", steps: int | None = None,
          resume: bool = False, binning: int = 1, poses_from: str | Path | None = None, max_size: int = 1000,
          settings: dict | None = None, seconds: float | None = None, progress: bool = True, log=None,
          device: str | None = None, layout: str | None = None, profile: str | Path | None = None,
          depth_cues: bool | None = None, holdout: int = 8, size: int | None = None, space: str | None = None,
          config: str | Path | None = None) -> dict:
    """Poses (if needed), rays, and training of a radiance field on the scene in ``folder`` (any
    layout of :mod:`rawfield.capture.datasets`; its training split; ``layout`` forces one).

    The ``nll`` loss takes each frame's noise from the calibration ``profile``, else the frames' DNG
    NoiseProfile, else an estimate from the frames (:func:`rawfield.calibration.noise.frame_noise_models`:
    one model per ISO); ``run.json`` records the source under ``noise``.

    ``device``: auto (CUDA when present), cpu, cuda[:N], mps. Under ``torchrun`` every rank runs
    this: rank 0 estimates or imports the poses and writes the run folder, the others wait for it
    and train their slice of every batch (:class:`~rawfield.radiance.train.Trainer`).

    ``preset``: a name of :data:`~rawfield.radiance.model.PRESETS`, or ``auto`` (:func:`auto_preset`:
    ``fast`` for cut-out objects, ``forward`` (NDC) for forward-facing captures, ``unbounded`` for the
    others); ``config``: a TOML file of settings over the preset; ``space`` (``box``, ``contract``, ``ndc``)
    overrides the preset's scene space; ``run.json`` records the preset, the capture's kind and the space.

    ``holdout``: every K-th frame is held out (LLFF's 1 in 8; 0: train on all) where the layout has no test
    split; ``size``: frames at that longer side (an LLFF ``images_N/`` folder at that size as it is, image
    frames area-resized; raw frames 2×2-binned, Bayer-aware, where half the frame still reaches it).
    ``seconds`` with no ``steps``: the step count is set from the rate measured as it trains, so the
    learning-rate schedule ends with the budget; with both, training stops at the first reached.

    ``resume`` continues from ``run/checkpoints/last.pt`` with the stored config (``steps`` may
    raise the total). Without it, a run that already has a checkpoint is refused. ``seconds`` stops
    training after that wall-clock budget (checkpointed; ``--resume`` continues the schedule).

    ``depth_cues`` (default: on; a resumed run keeps its own choice): where the poses carry ≥ 8 scene
    points (a COLMAP scene, or a raw folder posed by structure from motion; LLFF's poses_bounds.npy has
    none), the points seen from the training cameras supervise the field's depth
    (:meth:`~rawfield.radiance.cues.DepthCues.from_points`; an SDF field by ``point_weight``, a density
    field's rendered depth by ``depth_weight``). Without them a contracted field can explain a real
    capture's views with a backdrop far behind the scene and render haze at new views (beer: README,
    the shutter table). ``run.json`` records the cue count.
    Returns a summary (steps, seconds, last loss/PSNR, paths)."""
    from rawfield.errors import unknown_method
    from rawfield.radiance.config import PRESETS, resolve_sdf_render, sized_for
    from rawfield.radiance.setup import build_training
    from rawfield.radiance.train import RayBatchSource, init_distributed

    rank, world, dev = init_distributed(device)
    run = Run(run_dir)
    say = log or (lambda msg: None)
    if resume and not run.checkpoint.is_file():
        raise ConfigError("nothing to resume (no checkpoints/last.pt)", hint="train without --resume first")
    if not resume and run.checkpoint.is_file():
        raise ConfigError(f"{run.root} already holds a trained model",
                          hint="pass --resume to continue it, or choose a new -o folder")
    if resume:
        info = run.info()
        from rawfield.radiance.config import RadianceConfig

        cfg = RadianceConfig.from_saved(info["config"])
        if steps is not None:
            cfg = cfg.replace(steps=steps)
        binning = info["binning"]
        holdout, size = info.get("holdout", 0), info.get("size")
        folder = info["input"] if folder is None else folder
        if depth_cues is None:
            depth_cues = bool(info.get("depth_cues", cfg.field == "sdf"))
    elif preset != "auto" and preset not in PRESETS:  # refused before any pose work
        raise unknown_method("radiance preset", preset, ["auto", *PRESETS])
    file_settings = {}
    if config is not None and not resume:
        from rawfield.radiance.presets import load_settings

        file_settings = load_settings(config)
    say("poses")
    if rank == 0:
        ds, burst, poses = poses_for(folder, run, binning=binning, poses_from=poses_from, max_size=max_size,
                                     progress=say, layout=layout, holdout=holdout, size=size)
    if world > 1:
        import torch.distributed as dist

        dist.barrier()  # rank 0 has written poses.json
        if rank != 0:
            ds, burst, poses = poses_for(folder, run, binning=binning, max_size=max_size, layout=layout,
                                         holdout=holdout, size=size)
    binning = burst.binning  # --size may have chosen it (raw frames)
    if not resume:
        cfg, aabb, chosen_record = resolve_config(ds, poses, burst.names, preset=preset,
                                                  settings={**file_settings, **(settings or {})}, steps=steps,
                                                  space=space, log=say)
        preset = chosen_record["preset"]
    else:
        aabb = torch.tensor(info["aabb"], dtype=torch.float32)
    from rawfield.radiance.dataset import burst_frames

    say(f"loading {len(burst)} posed frames")
    cams, images = burst_frames(burst, poses)
    noise, noise_ids, noise_record = None, None, None
    if cfg.loss == "nll":
        from rawfield.calibration.noise import frame_noise_models

        models, ids, noise_record = frame_noise_models(burst, profile)
        by_name = dict(zip(burst.names, ids, strict=True))
        noise, noise_ids = models, [by_name[n] for n in burst.names if n in poses.names]
        say(f"noise for the nll loss: {noise_record['source']} ({len(models)} model(s))")
    cues = None
    weight = cfg.point_weight if cfg.field == "sdf" else cfg.depth_weight
    if depth_cues is not False and weight > 0 and poses.points is not None and len(poses.points) >= 8:
        from rawfield.radiance.cues import DepthCues  # the capture's sparse structure as depth cues

        cues = DepthCues.from_points(cams, poses.points)
        say(f"depth cues: {len(cues)} rays through the {len(poses.points)} scene points (--no-depth-cues: none)")
    cfg = resolve_sdf_render(cfg, cues is not None)  # the saved config names the renderer the run trains with
    # sized as the Trainer would (RayBatchSource.image_size): the saved config holds the sampling it trains with
    cfg = sized_for(cfg, max(max(c.width, c.height) for c in cams))
    budget_steps = steps is None and seconds is not None and not resume
    if rank == 0 and not resume:
        run.write_info({"input": str(Path(folder).resolve()), "layout": ds.layout, "binning": binning,
                        **chosen_record, "holdout": holdout, "size": size,
                        "budget": {"steps": steps, "seconds": seconds},
                        "test_frames": ds.names("test"),
                        "ground_truth": None if ds.ground_truth is None else str(ds.ground_truth),
                        "config": asdict(cfg), "aabb": aabb.tolist(), "frames": burst.names,
                        "gains": burst.gains.tolist(), "camera": burst.camera,
                        "focal_length_mm": burst.frames[0].metadata.focal_length, "colour": _colour(burst),
                        "train_size": [cams[0].width, cams[0].height], "near": poses.near,
                        "far": poses.far, "pose_stats": poses.stats,
                        "noise": noise_record, "depth_cues": 0 if cues is None else len(cues),
                        "created": time.strftime("%Y-%m-%d %H:%M:%S")})
        _write_config(run, cfg)
    elif rank == 0:
        info["config"] = asdict(cfg)
        run.write_info(info)
    rays = RayBatchSource.from_frames(cams, images, noise_ids)
    trainer = build_training(cfg, rays, aabb, noise=noise, device=dev, cues=cues)
    if resume:
        trainer.load(run.checkpoint)
    t0 = time.perf_counter()
    start = trainer.step
    history = trainer.train(seconds=seconds, checkpoint=run.checkpoint, progress=progress, fit_steps=budget_steps)
    if budget_steps and rank == 0:  # the steps the budget reached: what a rerun with --steps reproduces
        info = run.info()
        info["config"] = asdict(trainer.cfg)
        run.write_info(info)
        _write_config(run, trainer.cfg)
    if rank == 0:
        run.log.parent.mkdir(parents=True, exist_ok=True)
        with open(run.log, "a") as f:
            for rec in history[start:]:
                f.write(json.dumps(rec) + "\n")
    last = history[-1] if history else {}
    return {"steps": trainer.step, "seconds": time.perf_counter() - t0, "loss": last.get("loss"),
            "psnr": last.get("psnr"), "frames": len(cams), "rays": len(rays), "checkpoint": str(run.checkpoint),
            "steps_per_s": (trainer.step - start) / max(time.perf_counter() - t0, 1e-9), "device": str(dev),
            "ranks": world}


def _write_config(run: Run, cfg) -> None:
    """``RUN/config.toml``: the run's resolved settings by component, which ``rawfield train --config`` reads."""
    from rawfield._fs import atomic_path
    from rawfield.radiance.presets import to_toml

    with atomic_path(run.root / "config.toml", ".toml") as tmp:
        Path(tmp).write_text("# the resolved settings of this run (rawfield train --config reads this file)\n"
                             + to_toml(cfg))


def relaunch_under_torchrun(nproc: int, argv: list[str]) -> int:
    """Run ``rawfield ARGV`` as ``nproc`` ranks under torchrun (standalone rendezvous on this
    machine); returns its exit code. Each rank sees ``WORLD_SIZE`` and so does not relaunch."""
    import subprocess
    import sys

    args, skip = [], False
    for a in argv:  # the ranks need no --nproc (torchrun's parser would also claim it)
        if skip:
            skip = False
        elif a == "--nproc":
            skip = True
        elif not a.startswith("--nproc="):
            args.append(a)
    return subprocess.call([sys.executable, "-m", "torch.distributed.run", "--standalone",
                            f"--nproc_per_node={nproc}", "-m", "rawfield", *args])


def load_model(run_dir: str | Path | Run, device: str | None = None):
    """The trained model of a run (eval mode) on ``device`` (auto: CUDA when present), its training
    cameras and ``run.json``."""
    from rawfield.capture.poses import Poses
    from rawfield.radiance.cameras import Camera
    from rawfield.radiance.config import RadianceConfig
    from rawfield.radiance.model import RadianceModel

    run = run_dir if isinstance(run_dir, Run) else Run(run_dir)
    info = run.info()
    if not run.checkpoint.is_file():
        raise InvalidInputError("the run has no checkpoint", path=run.root, hint="train it: rawfield train ... -o RUN")
    from rawfield.radiance.train import resolve_device

    dev = resolve_device(device)
    state = torch.load(run.checkpoint, weights_only=False, map_location=dev)
    cfg = RadianceConfig.from_saved(state["config"])
    with dev:
        frames = state["model"].get("frame_log_gain", torch.zeros(1, 3)).shape[0]
        model = RadianceModel(cfg, torch.tensor(info["aabb"], device=dev), state["model"]["log_gain"].shape[0], frames)
    model.load_checkpoint_state(state["model"], state.get("grid"))
    model.eval()
    poses = Poses.load(run.poses_path)
    cams = []
    for i in range(len(poses)):
        w, h = info.get("train_size") or [int(v) for v in poses.sizes[i]]
        cams.append(Camera.from_dict(poses.camera(i, w, h)))
    return model, cams, info


def aperture_radius_for(run_dir: str | Path, f_number: float | None, radius: float | None = None) -> float:
    """Thin-lens aperture radius in scene units: ``radius`` as given, or from an f-number with the
    frames' focal length (EXIF, mm) and the poses' scale (source units taken as metres); 0 when
    neither is given (a pinhole)."""
    from rawfield.radiance.views import aperture_radius

    if radius is not None:
        return radius
    if f_number is None:
        return 0.0
    run = Run(run_dir)
    focal_mm = run.info().get("focal_length_mm")
    if not focal_mm:
        raise InvalidInputError("the frames record no focal length", path=run.info_path,
                                hint="give --aperture-radius in scene units instead")
    from rawfield.capture.poses import Poses

    return aperture_radius(f_number, focal_mm / 1000.0) * Poses.load(run.poses_path).scale


# --------------------------------------------------------------------------------------- rendering


def kelvin_gains(colour: dict, kelvin: float) -> list[float]:
    """White-balance gains (R, G, B; G as the run's) that neutralise a Planckian light of ``kelvin`` for the
    run's ``colour`` (as-shot ``wb`` and camera→linear-sRGB ``matrix``): that light's white in linear sRGB,
    taken back through the matrix to the raw response it gives, inverted. A lower temperature than the
    scene's light renders it cooler, as in a raw editor."""
    from rawfield.isp.colorimetry import cct_to_xy, xy_to_xyz, xyz_to_rgb_matrix

    white = xyz_to_rgb_matrix("sRGB") @ xy_to_xyz(cct_to_xy(float(kelvin)))
    g0 = np.asarray(colour["wb"], dtype=np.float64)
    raw = np.linalg.solve(np.asarray(colour["matrix"], dtype=np.float64), white) / g0
    gains = 1.0 / np.maximum(raw, 1e-9)
    return (gains / gains[1] * g0[1]).tolist()


def to_display(rgb_raw: torch.Tensor, colour: dict, *, ev: float = 0.0, tonemap: str = "auto",
               linear: bool = False, white_balance: float | None = None, view: str | None = None,
               display: str | None = None) -> torch.Tensor:
    """Raw-space render ``(3, H, W)`` → ``(3, H, W)``: white balance (the run's as-shot, or
    ``white_balance`` kelvin: :func:`kelvin_gains`) and camera→sRGB matrix of the run's ``colour``, then
    (``linear`` False) exposure ``ev`` (stops) and either ``tonemap`` with sRGB encoding or the OCIO
    ``view`` (of ``display``, the built-in studio config; values in [0, 1]); ``linear`` keeps scene values
    (for EXR) — the same ISP functions ``rawfield develop`` uses."""
    from rawfield.isp.config import get_preset
    from rawfield.isp.pipeline import Pipeline

    gains = colour["wb"] if white_balance is None else kelvin_gains(colour, white_balance)
    if view is not None and not linear:
        from rawfield.isp.display import DEFAULT_DISPLAY, apply_view

        lin = to_display(rgb_raw, colour, ev=0.0, linear=True, white_balance=white_balance) * (2.0 ** ev)
        img = apply_view(lin.permute(1, 2, 0).cpu().numpy().astype(np.float32), view, display or DEFAULT_DISPLAY,
                         "srgb", bits=32)
        return torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).clamp(0, 1)
    cfg = get_preset("linear" if linear else "default").replace(tonemap="none" if linear else tonemap,
                                                               clip_highlights=False)
    with torch.no_grad():
        return Pipeline(cfg).render(rgb_raw, None, torch.tensor(gains, dtype=torch.float32),
                                    torch.tensor(colour["matrix"]), 0.0 if linear else ev)


def _path_frames(run: Run, cams, path: str, frames: int, *, fps: float | None, seconds: float | None,
                 focus, aperture_radius: float):
    """The render's frames (:class:`rawfield.radiance.keyframes.PathFrame`), its name, whether they came from
    a path file, and the video's frame rate: a path file, or a named path (spiral, interpolate, frame:I,
    between:I), written out as ``RUN/paths/<name>.json``."""
    from rawfield.radiance.camera_paths import camera_path
    from rawfield.radiance.keyframes import frame_times, from_cameras, interpolate, load_path

    if path.endswith(".json") or Path(path).is_file():
        cp = load_path(path)
        return interpolate(cp, frame_times(cp, fps, seconds)), Path(path).stem, True, fps or cp.fps
    views = camera_path(cams, path, frames)
    look = {"focus": None if focus in (None, "auto") else float(focus), "aperture": float(aperture_radius)}
    cp = from_cameras(views, fps or 30.0, **look)
    cp.extra["source"] = path
    cp.save(run.root / "paths" / f"{path.replace(':', '')}.json")
    return interpolate(cp, np.array([k.time for k in cp.keyframes])), None, False, fps or 24.0


def render(run_dir: str | Path, *, path: str = "frame:0", frames: int = 30, evs: tuple[float, ...] = (0.0,),
           focus: float | str | None = None, focus_pixel: tuple[int, int] | None = None,
           aperture_radius: float = 0.0, lens_samples: int = 16, tonemap: str = "auto",
           formats: tuple[str, ...] = ("exr",), scale: float = 1.0, name: str | None = None,
           fps: float | None = None, seconds: float | None = None, white_balance: float | None = None,
           view: str | None = None, display: str | None = None,
           progress: bool = True, device: str | None = None) -> list[Path]:
    """Render a camera path of a trained run into ``run/renders/<name>/``.

    ``path``: a path file (``RUN/paths/NAME.json``, :mod:`rawfield.radiance.keyframes`: its keyframes'
    cameras, EV, focus, aperture and white balance interpolated at ``fps`` × ``seconds`` frames, the file's
    own by default), or ``spiral``, ``interpolate`` (``frames`` views), ``frame:I``, ``between:I`` (written out
    as path files in ``RUN/paths/``). Each view is rendered once in linear light; every EV of ``evs`` (added
    to a path file's own) is a re-exposure of that render (``·2^EV``, no re-render). ``focus`` (scene units
    along the optical axis) or ``"auto"`` (the rendered depth at ``focus_pixel``, default the centre) with
    ``aperture_radius`` > 0 refocuses through a thin lens with ``lens_samples`` rays per pixel (a path file's
    keyframes carry their own). ``white_balance`` kelvin, ``view``/``display`` an OCIO view instead of
    ``tonemap`` (:func:`to_display`). ``formats``: exr (linear, depth in Z), png (one per EV), mp4 (one video
    per EV, from the PNGs, which are kept). A re-run with the same settings resumes: frames already written
    are kept. Returns the files."""
    from rawfield.imageio import read_image, write_image, write_video
    from rawfield.isp.encode import quantise
    from rawfield.radiance.views import autofocus, render_view, write_exr

    bad = set(formats) - {"exr", "png", "mp4"}
    if bad:
        raise InvalidInputError(f"unknown format(s) {', '.join(sorted(bad))}", hint="use exr, png or mp4")
    if (fps is not None and not fps > 0) or (seconds is not None and not seconds > 0):
        raise InvalidInputError("--fps and --seconds must be positive", hint="e.g. --fps 30 --seconds 4")
    run = Run(run_dir)
    model, cams, info = load_model(run, device)
    views, file_name, from_file, fps_out = _path_frames(run, cams, path, frames, fps=fps, seconds=seconds, focus=focus,
                                               aperture_radius=aperture_radius)
    if scale != 1.0:
        for v in views:
            v.camera = v.camera.scaled(scale)
    name = name or file_name or _render_name(path, focus, aperture_radius)
    out_dir = run.renders / name
    out_dir.mkdir(parents=True, exist_ok=True)
    settings = {"path": path, "path_file": (Path(path).read_text() if from_file else None), "views": len(views),
                "evs": list(evs), "focus": focus, "aperture_radius": aperture_radius, "lens_samples": lens_samples,
                "tonemap": tonemap, "formats": sorted(formats), "scale": scale, "white_balance": white_balance,
                "view": view, "display": display, "fps": fps, "seconds": seconds}
    meta_path = out_dir / "render.json"
    try:
        resume = json.loads(meta_path.read_text()).get("settings") == settings
    except (OSError, ValueError):
        resume = False
    meta_path.write_text(json.dumps({"settings": settings, "complete": False}, indent=2))
    written: list[Path] = []
    videos: dict[float, list[np.ndarray]] = {ev: [] for ev in evs}
    pngs = "png" in formats or "mp4" in formats
    from rich.progress import Progress

    bar = Progress(transient=True, disable=not progress or len(views) < 2)
    bar.start()
    task = bar.add_task(f"render {name}", total=len(views))
    f = None
    kept = 0
    for k, fr in enumerate(views):
        cam = fr.camera
        stem = (f"{k:04d}" if from_file else f"{k:03d}") if len(views) > 1 else "view"
        targets = ([out_dir / f"{stem}.exr"] if "exr" in formats else []) + (
            [out_dir / f"{stem}_ev{ev:+g}.png" for ev in evs] if pngs else [])
        if resume and targets and all(t.is_file() for t in targets):  # written by an earlier, interrupted run
            kept += 1
            for ev in evs:
                if "mp4" in formats:
                    videos[ev].append(read_image(out_dir / f"{stem}_ev{ev:+g}.png")[0][..., :3])
            written += [t for t in targets if t.suffix == ".exr" or "png" in formats]
            bar.advance(task)
            continue
        radius = fr.aperture  # a named path's keyframes carry the options' focus and aperture
        f = None
        if radius > 0:
            want = fr.focus
            if want is None:
                pin = render_view(model, cam)
                px = focus_pixel or (cam.width // 2, cam.height // 2)
                f = autofocus(pin["depth"], cam, px)
            else:
                f = float(want)
        out = render_view(model, cam, aperture_radius=radius, focus_distance=f, lens_samples=lens_samples)
        wb = white_balance if white_balance is not None else fr.white_balance
        if "exr" in formats:
            lin = to_display(out["rgb"], info["colour"], linear=True, white_balance=wb)
            written.append(write_exr(out_dir / f"{stem}.exr", lin, out["depth"]))
        for ev in evs:
            if pngs:
                img = quantise(to_display(out["rgb"], info["colour"], ev=ev + fr.ev,
                                          tonemap=tonemap, white_balance=wb, view=view, display=display),
                               8).transpose(1, 2, 0)
                png = write_image(out_dir / f"{stem}_ev{ev:+g}.png", np.ascontiguousarray(img))
                if "png" in formats:
                    written.append(png)
                if "mp4" in formats:
                    videos[ev].append(img)
        bar.advance(task)
    bar.stop()
    for ev, imgs in videos.items():
        if imgs:
            written.append(write_video(out_dir / f"video_ev{ev:+g}.mp4", imgs, fps=fps_out))
    meta = {"settings": settings, "complete": True, "path": path, "views": len(views), "evs": list(evs),
            "focus": focus, "focus_used": f, "aperture_radius": aperture_radius, "lens_samples": lens_samples,
            "tonemap": tonemap, "formats": list(formats), "kept_from_earlier_run": kept,
            "files": [p.name for p in written]}
    meta_path.write_text(json.dumps(meta, indent=2))
    return written


def _render_name(path: str, focus, aperture_radius: float) -> str:
    base = path.replace(":", "")
    if aperture_radius > 0:
        base += f"_focus{focus if isinstance(focus, str) or focus is None else f'{focus:g}'}_ap{aperture_radius:g}"
    return base


# ------------------------------------------------------------------------------------------ export


def export(run_dir: str | Path, *, mesh: str | Path | None = None, points: str | Path | None = None,
           resolution: int = 256, level: float | None = None, stride: int = 2, device: str | None = None,
           tonemap: str = "auto") -> dict:
    """Surfaces and points of a trained run (``ns-export``'s convention): ``mesh`` a PLY of the
    field's marching-cubes surface (the zero level of an SDF field, a density level of the others;
    vertex colours: the field's appearance straight on, developed through the run's white balance,
    colour matrix, ``tonemap`` and sRGB), ``points`` a PLY of the rendered depth of the training
    views (every ``stride``-th pixel, opaque ones only) with their colours. Returns a summary."""
    from rawfield.isp.encode import quantise
    from rawfield.radiance.export import depth_points, extract_mesh, vertex_colours, write_ply

    if mesh is None and points is None:
        raise InvalidInputError("nothing to export", hint="give --mesh FILE.ply and/or --points FILE.ply")
    model, cams, info = load_model(run_dir, device)

    def developed(rgb: torch.Tensor) -> np.ndarray:  # (P, 3) raw linear → (P, 3) uint8 sRGB
        img = to_display(rgb.T.reshape(3, -1, 1).contiguous(), info["colour"], tonemap=tonemap)
        return quantise(img, 8).reshape(3, -1).T

    out: dict = {"run": str(run_dir), "field": model.cfg.field}
    if mesh is not None:
        field = model.world_field()  # world points in (contracted first for an unbounded run)
        verts, faces, normals = extract_mesh(field, model.box, resolution=resolution, level=level)
        cols = developed(vertex_colours(field, verts, normals))
        write_ply(mesh, verts, faces=faces, colours=cols, normals=normals)
        out["mesh"] = {"path": str(mesh), "vertices": len(verts), "faces": len(faces), "resolution": resolution}
    if points is not None:
        pts, rgb = depth_points(model, cams, stride=stride)
        write_ply(points, pts, colours=developed(rgb))
        out["points"] = {"path": str(points), "points": len(pts), "views": len(cams), "stride": stride}
    return out
