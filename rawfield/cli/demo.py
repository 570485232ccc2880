"""``rawfield demo``: the main job on a built-in default (:mod:`rawfield.workflows.demo`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, report_errors


@report_errors
def demo_cli(
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder for the results.")] = Path("demo_output"),
    frames: Annotated[int, typer.Option(help="Frames in the simulated burst.")] = 16,
    steps: Annotated[int, typer.Option(help="Training steps.")] = 12000,
    seconds: Annotated[float, typer.Option(help="Training budget in seconds (stops early).")] = 420.0,
    iso: Annotated[float, typer.Option(help="ISO of the simulated burst (noise grows with it).")] = 6400.0,
    width: Annotated[int, typer.Option(help="Sensor width in pixels (training and renders: half).")] = 1280,
    height: Annotated[int, typer.Option(help="Sensor height in pixels.")] = 960,
) -> None:
    """Simulate a dark raw burst, train RawNeRF on it, render a novel view, refocus, re-expose, and
    score the render against the scene's noise-free ground truth next to a noisy input frame."""
    from rawfield.workflows.demo import demo

    result = demo(output, frames=frames, steps=steps, seconds=seconds, iso=iso, width=width, height=height,
                  say=console.print)
    console.print(f"\nresults in [bold]{output.resolve()}[/] ({result['seconds']:.0f} s):")
    p = result["psnr"]
    console.print(f"novel view {p['render']:.2f} dB vs noisy input {p['input']:.2f} dB against the noise-free truth "
                  f"({p['gain']:+.2f} dB)")
    for label, p in result["files"].items():
        console.print(f"  {label}: {p}")
