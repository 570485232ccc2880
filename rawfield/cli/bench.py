"""``rawfield bench [SECTION...] [--quick|--full] -o DIR [--scene DIR]``: the benchmark suite."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, report_errors


@report_errors
def bench_cli(
    sections: Annotated[list[str] | None, typer.Argument(help="Sections to run (default all): demosaic, develop, "
                                                         "radiance, shutter, fourier, calibration.")] = None,
    quick: Annotated[bool, typer.Option("--quick/--full", help="Tiny sizes (minutes) or the real measurement.")] = True,
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder for bench.json, bench.md, plots.")] = Path(
        "bench_output"),
    scene: Annotated[Path | None, typer.Option(help="Multi-view scene (transforms*.json): radiance, shutter.")] = None,
    merge: Annotated[bool, typer.Option(help="Keep the other sections of an existing report in -o.")] = False,
) -> None:
    """Accuracy against time for every method choice: JSON, a markdown report and PNG plots."""
    from rawfield.bench import run_suite

    js, md = run_suite(output, quick=quick, sections=sections, scene=scene, merge=merge,
                       log=lambda m: console.print(f"  {m}"))
    console.print(f"report [bold]{md}[/] (data {js})")
