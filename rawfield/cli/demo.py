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
    seconds: Annotated[float, typer.Option(help="Training budget in seconds.")] = 180.0,
    iso: Annotated[float, typer.Option(help="ISO of the simulated burst (noise grows with it).")] = 800.0,
) -> None:
    """Simulate a low-light raw burst, pose it from the raws, train RawNeRF, render, refocus, re-expose."""
    from rawfield.workflows.demo import demo

    result = demo(output, frames=frames, seconds=seconds, iso=iso, say=console.print)
    console.print(f"\nresults in [bold]{output.resolve()}[/] ({result['seconds']:.0f} s):")
    for label, p in result["files"].items():
        console.print(f"  {label}: {p}")
