"""``rawfield poses | train | render | refocus | reexpose``: a folder of raws → a run folder → views.

Thin over :mod:`rawfield.workflows.radiance`; each command can be re-run, and ``train --resume``
continues from the run's last checkpoint.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, report_errors

RunOpt = Annotated[Path, typer.Option("-o", "--run", help="Run folder (poses, checkpoints, logs, renders).")]
Binning = Annotated[int, typer.Option(help="1 = full resolution, 2 = Bayer-aware 2x2 binning for training.")]
MaxSize = Annotated[int, typer.Option(help="Longer side of the previews used for structure from motion.")]
Device = Annotated[str, typer.Option(help="auto (CUDA when present), cpu, cuda, cuda:N or mps.")]


def _default_run(folder: Path) -> Path:
    return Path("runs") / folder.resolve().name


@report_errors
def poses_cli(
    folder: Annotated[Path, typer.Argument(help="Folder of raw files (one camera).")],
    run: Annotated[Path | None, typer.Option("-o", "--run", help="Run folder (default runs/<folder name>).")] = None,
    poses_from: Annotated[Path | None, typer.Option("--from", help="Import instead: COLMAP model folder, "
                                                    "transforms.json or poses_bounds.npy.")] = None,
    max_size: MaxSize = 1000,
) -> None:
    """Estimate camera poses from the raws themselves (ISP previews → pycolmap), or import them."""
    from rawfield.workflows.radiance import Run, poses_for

    r = Run(run or _default_run(folder))
    _, _, poses = poses_for(folder, r, poses_from=poses_from, max_size=max_size, recompute=True,
                         progress=lambda m: console.print(f"  {m}"))
    st = poses.stats
    err = st.get("mean_reprojection_error_px")
    console.print(f"posed [bold]{len(poses)}[/] frames ({poses.source})"
                  + (f", {st.get('points', 0)} points, mean reprojection error {err:.2f} px" if err is not None else "")
                  + (f"; not registered: {', '.join(st['not_registered'])}" if st.get("not_registered") else ""))
    console.print(f"poses in [bold]{r.poses_path}[/]")


@report_errors
def train_cli(
    folder: Annotated[Path, typer.Argument(help="Scene folder: RawNeRF (raw/ + sparse/0), transforms*.json, "
                                          "COLMAP (sparse/0 + images/), LLFF (poses_bounds.npy + images/), "
                                          "or a folder of raw files (posed by structure from motion).")],
    run: RunOpt,
    preset: Annotated[str, typer.Option(
        help="auto (default: fast for image frames with alpha — an object on its background —, unbounded "
             "for every other capture), fast (CPU: factorised grid in a box; samples per ray and grid sized to "
             "the frames above 100 px), unbounded (the same field with scene contraction: real captures whose "
             "walls and floor run past the scene box), paper (the RawNeRF MLP) or sdf (a surface: signed "
             "distance field, eikonal term, SfM points as depth cues; export it with rawfield export).")] = "auto",
    steps: Annotated[int | None, typer.Option(help="Training steps (default: the preset's).")] = None,
    resume: Annotated[bool, typer.Option(help="Continue from the run's last checkpoint.")] = False,
    loss: Annotated[str | None, typer.Option(help="rawnerf (weighted L2), l2, or nll (noise-aware: noise from "
                                             "--profile, else the DNG NoiseProfile, else estimated).")] = None,
    profile: Annotated[Path | None, typer.Option(help="Calibration profile with the camera's noise (nll).")] = None,
    layout: Annotated[str | None, typer.Option(help="Force a scene layout: rawnerf, transforms, colmap, llff, "
                                               "raws (default: detected in that order).")] = None,
    precision: Annotated[str | None, typer.Option(help="Autocast of the field: fp32, bf16, fp16, or auto (bf16 "
                                                  "on CUDA where supported, fp32 on CPU). Default: the preset's.")]
    = None,
    binning: Binning = 1,
    poses_from: Annotated[Path | None, typer.Option("--poses", help="Import poses (COLMAP model, transforms.json, "
                                                    "poses_bounds.npy) instead of estimating.")] = None,
    max_size: MaxSize = 1000,
    device: Device = "auto",
    depth_cues: Annotated[bool | None, typer.Option(help="Supervise the field's depth with the scene's SfM points "
                                                    "where the poses have them (default: on; --resume keeps the "
                                                    "run's choice). Without, a real capture can train to haze.")]
    = None,
    nproc: Annotated[int, typer.Option(help="Processes (ranks): > 1 relaunches under torchrun (one per GPU, or "
                                            "gloo on CPU), as torchrun --nproc_per_node=N -m rawfield train.")] = 1,
) -> None:
    """Train a radiance field on a scene's linear raw frames (or image files).

    The layout is detected in this order: RawNeRF/multinerf (raw/*.dng + *.json, sparse/0; raw/train
    and raw/test for test scenes), transforms*.json (nerfstudio/instant-ngp/Blender; DNG file_paths
    allowed), COLMAP (sparse/0 + images/), LLFF (poses_bounds.npy + images*/), a folder of raws.
    Held-out (test) frames are not trained on. Poses of a plain raw folder are estimated first."""
    import os
    import sys

    from rawfield.workflows.radiance import relaunch_under_torchrun, train

    if nproc > 1 and "WORLD_SIZE" not in os.environ:
        raise typer.Exit(relaunch_under_torchrun(nproc, sys.argv[1:]))

    settings = {k: v for k, v in (("loss", loss), ("precision", precision)) if v} or None
    rank0 = os.environ.get("RANK", "0") == "0"
    summary = train(folder, run, preset=preset, steps=steps, resume=resume, binning=binning, poses_from=poses_from,
                    max_size=max_size, settings=settings, device=device, progress=rank0, layout=layout,
                    profile=profile, depth_cues=depth_cues,
                    log=(lambda m: console.print(f"  {m}")) if rank0 else None)
    if not rank0:
        return
    console.print(f"trained [bold]{summary['steps']}[/] steps on {summary['frames']} frames "
                  f"({summary['rays']} rays) in {summary['seconds']:.0f} s; last loss {summary['loss']:.4g}, "
                  f"train PSNR {summary['psnr']:.2f} dB (observed channels); {summary['steps_per_s']:.1f} steps/s on "
                  f"{summary['device']}" + (f" × {summary['ranks']} ranks" if summary["ranks"] > 1 else ""))
    console.print(f"checkpoint [bold]{summary['checkpoint']}[/]")


def _focus(value: str | None) -> float | str | None:
    if value is None or value == "auto":
        return value
    try:
        return float(value)
    except ValueError:
        from rawfield.errors import InvalidInputError

        raise InvalidInputError(f"--focus {value!r} is not a distance",
                                hint="give scene units, e.g. 2.5, or auto") from None


def _parse_px(value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    try:
        x, y = (int(v) for v in value.split(","))
        return x, y
    except ValueError:
        from rawfield.errors import InvalidInputError

        raise InvalidInputError(f"--at {value!r}", hint="give the pixel as X,Y") from None


@report_errors
def render_cli(
    run: Annotated[Path, typer.Argument(help="A trained run folder.")],
    path: Annotated[str, typer.Option(help="spiral, interpolate, or frame:I (a training view).")] = "frame:0",
    frames: Annotated[int, typer.Option(help="Views along spiral/interpolate paths.")] = 30,
    ev: Annotated[list[float] | None, typer.Option(help="Re-exposure in stops (repeatable).")] = None,
    focus: Annotated[str | None, typer.Option(help="Focus distance (scene units) or auto.")] = None,
    at: Annotated[str | None, typer.Option(help="Autofocus pixel X,Y (default: the centre).")] = None,
    aperture: Annotated[float | None, typer.Option(help="f-number (needs the focal length in the raws).")] = None,
    aperture_radius: Annotated[float | None, typer.Option(help="Thin-lens aperture radius in scene units.")] = None,
    lens_samples: Annotated[int, typer.Option(help="Rays per pixel through the lens when refocusing.")] = 16,
    tonemap: Annotated[str, typer.Option(help="Tonemap for PNG/MP4 (none, reinhard2002, hable, agx ...).")] = "agx",
    fmt: Annotated[list[str] | None, typer.Option("--format", help="exr, png, mp4 (repeatable).")] = None,
    scale: Annotated[float, typer.Option(help="Resolution relative to the training frames.")] = 1.0,
    device: Device = "auto",
) -> None:
    """Render novel views: linear EXR (with depth), tonemapped PNG, MP4; refocus and re-expose."""
    from rawfield.workflows.radiance import aperture_radius_for, render

    files = render(run, path=path, frames=frames, evs=tuple(ev or [0.0]), focus=_focus(focus),
                   focus_pixel=_parse_px(at), aperture_radius=aperture_radius_for(run, aperture, aperture_radius),
                   lens_samples=lens_samples, tonemap=tonemap, formats=tuple(fmt or ["exr", "png"]), scale=scale,
                   device=device)
    _report(files)


@report_errors
def refocus_cli(
    run: Annotated[Path, typer.Argument(help="A trained run folder.")],
    focus: Annotated[str, typer.Option(help="Focus distance (scene units) or auto.")] = "auto",
    at: Annotated[str | None, typer.Option(help="Autofocus pixel X,Y (default: the centre).")] = None,
    aperture: Annotated[float | None, typer.Option(help="f-number (needs the focal length in the raws).")] = None,
    aperture_radius: Annotated[float | None, typer.Option(help="Aperture radius in scene units.")] = None,
    frame: Annotated[int, typer.Option(help="Training view to refocus.")] = 0,
    lens_samples: Annotated[int, typer.Option(help="Rays per pixel through the lens.")] = 16,
    tonemap: Annotated[str, typer.Option(help="Tonemap for the PNG.")] = "agx",
    device: Device = "auto",
) -> None:
    """Post-capture refocus of a view through a thin lens (EXR + PNG)."""
    from rawfield.errors import InvalidInputError
    from rawfield.workflows.radiance import aperture_radius_for, render

    radius = aperture_radius_for(run, aperture, aperture_radius)
    if radius <= 0:
        raise InvalidInputError("refocus needs an aperture", hint="give --aperture F or --aperture-radius R")
    _report(render(run, path=f"frame:{frame}", focus=_focus(focus), focus_pixel=_parse_px(at), aperture_radius=radius,
                   lens_samples=lens_samples, tonemap=tonemap, formats=("exr", "png"), device=device))


@report_errors
def reexpose_cli(
    run: Annotated[Path, typer.Argument(help="A trained run folder.")],
    ev: Annotated[list[float], typer.Option(help="Exposure change in stops (repeatable).")],
    frame: Annotated[int, typer.Option(help="Training view to re-expose.")] = 0,
    tonemap: Annotated[str, typer.Option(help="Tonemap for the PNGs.")] = "agx",
    device: Device = "auto",
) -> None:
    """HDR re-exposure: one linear render, then a PNG per EV (2^EV in linear light, no re-render)."""
    from rawfield.workflows.radiance import render

    _report(render(run, path=f"frame:{frame}", evs=tuple(ev), tonemap=tonemap, formats=("exr", "png"),
                   name=f"frame{frame}_reexpose", device=device))


def _report(files: list[Path]) -> None:
    for f in files:
        console.print(f"  {f}")
    if files:
        console.print(f"{len(files)} file(s) in [bold]{files[0].parent}[/]")


@report_errors
def export_cli(
    run: Annotated[Path, typer.Argument(help="A trained run folder.")],
    mesh: Annotated[Path | None, typer.Option(help="Write the surface as a PLY mesh (vertex colours, normals).")]
    = None,
    points: Annotated[Path | None, typer.Option(help="Write a PLY point cloud from the training views' depth.")]
    = None,
    resolution: Annotated[int, typer.Option(help="Marching-cubes lattice per axis.")] = 256,
    level: Annotated[float | None, typer.Option(help="Level set: SDF value (default 0) or density (default 10).")]
    = None,
    stride: Annotated[int, typer.Option(help="Points: every N-th pixel of each training view.")] = 2,
    device: Device = "auto",
) -> None:
    """Export a trained run: a marching-cubes mesh and/or a depth point cloud (PLY, Blender/MeshLab)."""
    from rawfield.workflows.radiance import export

    summary = export(run, mesh=mesh, points=points, resolution=resolution, level=level, stride=stride, device=device)
    for key in ("mesh", "points"):
        if key in summary:
            s = summary[key]
            console.print(f"  {s['path']}: " + ", ".join(f"{k} {v}" for k, v in s.items() if k != "path"))
