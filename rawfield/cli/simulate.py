"""``rawfield simulate IMAGE_OR_SCENE -o DIR``: a real DNG burst of an image or a multi-view scene."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, report_errors


@report_errors
def simulate_cli(
    source: Annotated[Path, typer.Argument(help="An image (PNG/JPEG/EXR) or a posed scene folder of images "
                                          "(transforms*.json, COLMAP sparse/0 + images/, LLFF).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder for the DNGs.")],
    frames: Annotated[int, typer.Option(help="Frames of an image; views of a scene (0 = all).")] = 8,
    shutter: Annotated[str, typer.Option(help='Exposure time: 1/60, 0.5, 2 or 2" (seconds), or auto: the '
                                              'exposure of 1/100 s at ISO 100 at any ISO.')] = "auto",
    iso: Annotated[float, typer.Option(help="ISO (gain relative to base ISO 100).")] = 100.0,
    seed: Annotated[int, typer.Option(help="Seed of the first frame (frame i uses seed + i).")] = 0,
    cfa: Annotated[str, typer.Option(help="Bayer layout of the simulated sensor.")] = "RGGB",
    profile: Annotated[Path | None, typer.Option(help="Camera profile (TOML/JSON) with the noise to use.")] = None,
    max_size: Annotated[int, typer.Option(help="Downscale so the longer side is at most this (0 = keep).")] = 0,
    background: Annotated[float, typer.Option(help="Linear grey behind transparent pixels.")] = 1.0,
    shake: Annotated[float, typer.Option(help="Handheld shake: per-frame translation σ in px (and a small roll).")]
    = 0.0,
    moving: Annotated[bool, typer.Option("--moving", help="Add a square that moves between frames.")] = False,
    clean: Annotated[bool, typer.Option("--clean", help="Also write each frame's noise-free capture to OUTPUT/clean/.")]
    = False,
    downsample: Annotated[int, typer.Option(help="Move each frame at full size, then area-downsample by this before "
                                                 "the mosaic; writes the full-size truth to OUTPUT/truth/ "
                                                 "(super-resolution tests).")] = 1,
    json_out: Annotated[bool, typer.Option("--json", help="Print the sensor parameters and files as JSON.")] = False,
) -> None:
    """Simulate raw captures (unprocess, exposure, sensor noise, mosaic) and write them as DNGs.

    The scene's linear value 1.0 reaches the white level at 1/100 s and ISO 100; other shutter
    speeds and ISOs scale the light and the noise accordingly. The default, --shutter auto, meters as a
    camera would: 1/100 × 100/ISO s, so a higher ISO is a darker scene with more noise, not a brighter frame.
    """
    from rawfield.workflows.simulate import simulate

    record = simulate(source, output, frames=frames, shutter=shutter, iso=iso, seed=seed, cfa=cfa, profile=profile,
                      max_size=max_size or None, background=background, shake=shake, moving=moving, clean=clean,
                      downsample=downsample)
    if json_out:
        typer.echo(json.dumps(record, indent=2))
    else:
        console.print(f"wrote {len(record['files'])} DNG(s) to [bold]{output}[/] "
                      f"(ISO {iso:g}, {record['shutter']:.4g} s; effects: {', '.join(record['plan'])})")
