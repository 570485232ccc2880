"""``rawfield simulate IMAGE_OR_SCENE -o DIR``: a real DNG burst of an image or a multi-view scene."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, report_errors


@report_errors
def simulate_cli(
    source: Annotated[Path, typer.Argument(help="An image (PNG/JPEG/EXR) or a scene folder with transforms*.json.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder for the DNGs.")],
    frames: Annotated[int, typer.Option(help="Frames of an image; views of a scene (0 = all).")] = 8,
    shutter: Annotated[float, typer.Option(help="Exposure time in seconds.")] = 1 / 100,
    iso: Annotated[float, typer.Option(help="ISO (gain relative to base ISO 100).")] = 100.0,
    seed: Annotated[int, typer.Option(help="Seed of the first frame (frame i uses seed + i).")] = 0,
    cfa: Annotated[str, typer.Option(help="Bayer layout of the simulated sensor.")] = "RGGB",
    profile: Annotated[Path | None, typer.Option(help="Camera profile (TOML/JSON) with the noise to use.")] = None,
    max_size: Annotated[int, typer.Option(help="Downscale so the longer side is at most this (0 = keep).")] = 0,
    background: Annotated[float, typer.Option(help="Linear grey behind transparent pixels.")] = 1.0,
    json_out: Annotated[bool, typer.Option("--json", help="Print the sensor parameters and files as JSON.")] = False,
) -> None:
    """Simulate raw captures (unprocess, exposure, sensor noise, mosaic) and write them as DNGs.

    The scene's linear value 1.0 reaches the white level at 1/100 s and ISO 100; other shutter
    speeds and ISOs scale the light and the noise accordingly.
    """
    from rawfield.calibration.profile import load_profile, noise_entry, noise_model
    from rawfield.capture.scenes import load_scene
    from rawfield.capture.synthetic import simulate_burst
    from rawfield.isp.simulate import Camera, CaptureSettings, Scene, noise_at_iso, plan

    views = load_scene(source, frames=None if frames == 0 else frames, background=background,
                       max_size=max_size or None)
    cam = Camera(cfa=cfa)
    if profile is not None:
        cam = Camera(cfa=cfa, noise=noise_model(load_profile(profile), 100.0))
    settings = CaptureSettings(shutter=shutter, iso=iso, seed=seed)
    paths = simulate_burst(views, output, cam, settings, frames=max(frames, 1))
    used = noise_at_iso(cam, settings)
    record = {"camera": f"{cam.make} {cam.model}", "profiles": [noise_entry(used, iso, len(paths))],
              "plan": plan(Scene(views[0].radiance), cam, settings), "shutter": shutter,
              "files": [str(p) for p in paths]}
    if json_out:
        typer.echo(json.dumps(record, indent=2))
    else:
        console.print(f"wrote {len(paths)} DNG(s) to [bold]{output}[/] "
                      f"(ISO {iso:g}, {shutter:g} s; effects: {', '.join(record['plan'])})")
