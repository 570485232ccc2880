"""``rawfield train SCENE -o RUN``: a radiance field on a scene's linear raw frames (or image files).

Thin over :func:`rawfield.workflows.radiance.train`; ``--resume`` continues from the run's last checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import Binning, Device, MaxSize, RunOpt, console, report_errors


@report_errors
def train_cli(
    folder: Annotated[Path, typer.Argument(help="Scene folder: RawNeRF (raw/ + sparse/0), transforms*.json, "
                                          "COLMAP (sparse/0 + images/), LLFF (poses_bounds.npy + images/), "
                                          "or a folder of raw files (posed by structure from motion).")],
    run: RunOpt,
    preset: Annotated[str, typer.Option(help=(
        "auto (default: fast for image frames with alpha, an object on its background; forward for a "
        "forward-facing capture; unbounded for every other), fast (a factorised grid in a box; samples and grid "
        "sized to the frames above 100 px), forward (the same field in LLFF's NDC, with TensoRF's total "
        "variation), unbounded (the same field with scene contraction: captures whose walls and floor run past "
        "any box), paper (the RawNeRF MLP) or sdf (a surface: signed distance field, eikonal term, SfM points "
        "as depth cues; export it with rawfield export)."))] = "auto",
    steps: Annotated[int | None, typer.Option(help="Training steps (default: the preset's, or set by --seconds). "
                                              "With --seconds too, training stops at the first reached.")] = None,
    seconds: Annotated[float | None, typer.Option(help="Wall-clock budget: without --steps it sets the steps "
                                                  "(the rate measured as it trains), so the schedule ends with "
                                                  "the budget.")] = None,
    size: Annotated[int | None, typer.Option(help="Train on frames at this longer side in px (an LLFF images_N/ "
                                             "folder of that size as it is, image frames area-resized, raw "
                                             "frames 2x2-binned where half still reaches it). Wins over "
                                             "--binning.")]
    = None,
    holdout: Annotated[int, typer.Option(help="Hold out every K-th frame for rawfield eval where the layout has "
                                         "no test split (LLFF's 8; 0: train on all).")] = 8,
    space: Annotated[str | None, typer.Option(help="Scene space, over the preset's and the capture's: ndc "
                                              "(forward-facing), box (an object), contract (unbounded).")]
    = None,
    config: Annotated[Path | None, typer.Option(help="TOML file of radiance settings over the preset, a table "
                                                "per component ([field], [sampler], [loss], [optimiser], ...); "
                                                "the run writes its resolved settings as RUN/config.toml.")] = None,
    resume: Annotated[bool, typer.Option(help="Continue from the run's last checkpoint.")] = False,
    loss: Annotated[str | None, typer.Option(help="rawnerf (weighted L2), l2, srgb (L2 of sRGB encodings: 8-bit "
                                             "images), or nll (noise-aware: noise from --profile, else the DNG "
                                             "NoiseProfile, else estimated). Default: the preset's.")] = None,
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
                    profile=profile, depth_cues=depth_cues, seconds=seconds, size=size, holdout=holdout,
                    space=space, config=config,
                    log=(lambda m: console.print(f"  {m}")) if rank0 else None)
    if not rank0:
        return
    console.print(f"trained [bold]{summary['steps']}[/] steps on {summary['frames']} frames "
                  f"({summary['rays']} rays) in {summary['seconds']:.0f} s; last loss {summary['loss']:.4g}, "
                  f"train PSNR {summary['psnr']:.2f} dB (observed channels); {summary['steps_per_s']:.1f} steps/s on "
                  f"{summary['device']}" + (f" × {summary['ranks']} ranks" if summary["ranks"] > 1 else ""))
    console.print(f"checkpoint [bold]{summary['checkpoint']}[/]")
