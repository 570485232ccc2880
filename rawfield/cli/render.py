"""``rawfield render RUN``: novel views of a trained run (linear EXR with depth, PNG, MP4), refocused and re-exposed."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import Device, View, WhiteBalance, parse_focus, parse_px, report_errors, report_files


@report_errors
def render_cli(
    run: Annotated[Path, typer.Argument(help="A trained run folder.")],
    path: Annotated[str, typer.Option(help="A path file (RUN/paths/NAME.json: keyframed cameras, EV, focus, "
                                           "aperture, white balance), or spiral, interpolate, frame:I (written "
                                           "out as path files).")] = "frame:0",
    frames: Annotated[int, typer.Option(help="Views along spiral/interpolate paths.")] = 30,
    ev: Annotated[list[float] | None, typer.Option(help="Re-exposure in stops (repeatable).")] = None,
    focus: Annotated[str | None, typer.Option(help="Focus distance (scene units) or auto.")] = None,
    at: Annotated[str | None, typer.Option(help="Autofocus pixel X,Y (default: the centre).")] = None,
    aperture: Annotated[float | None, typer.Option(help="f-number (needs the focal length in the raws).")] = None,
    aperture_radius: Annotated[float | None, typer.Option(help="Thin-lens aperture radius in scene units.")] = None,
    lens_samples: Annotated[int, typer.Option(help="Rays per pixel through the lens when refocusing.")] = 16,
    tonemap: Annotated[str, typer.Option(help="Tonemap for PNG/MP4: auto (the default look, as rawfield develop: "
                                         "local highlight compression), none, agx, hable, ...")] = "auto",
    fmt: Annotated[list[str] | None, typer.Option("--format", help="exr, png, mp4 (repeatable).")] = None,
    scale: Annotated[float, typer.Option(help="Resolution relative to the training frames.")] = 1.0,
    fps: Annotated[float | None, typer.Option(help="Frames a second of a path file (default: the file's).")] = None,
    seconds: Annotated[float | None, typer.Option(help="Length of a path file's render: frames = fps x seconds "
                                                      "(default: the file's).")] = None,
    wb: WhiteBalance = None,
    view: View = None,
    device: Device = "auto",
) -> None:
    """Render novel views: linear EXR (with depth), tonemapped PNG, MP4; refocus and re-expose."""
    from rawfield.workflows.radiance import aperture_radius_for, render

    files = render(run, path=path, frames=frames, evs=tuple(ev or [0.0]), focus=parse_focus(focus),
                   focus_pixel=parse_px(at), aperture_radius=aperture_radius_for(run, aperture, aperture_radius),
                   lens_samples=lens_samples, tonemap=tonemap, formats=tuple(fmt or ["exr", "png"]), scale=scale,
                   fps=fps, seconds=seconds, white_balance=wb, view=view, device=device)
    report_files(files)
