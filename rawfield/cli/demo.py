"""``rawfield demo``: the main job on a built-in default.

Until the radiance backend lands, this writes a synthetic 14-bit DNG of a test chart (made by the
project itself), decodes it, and develops it with the default, linear and preview presets.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, report_errors


@report_errors
def demo_cli(
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder for the results.")] = Path("demo_output"),
) -> None:
    """Simulate a raw capture of a built-in test chart and develop it (PNG, EXR, JPEG)."""
    from rawfield.batch import develop_batch
    from rawfield.capture.synthetic import write_synthetic_dng
    from rawfield.cli.inspect import describe
    from rawfield.isp.pipeline import get_preset

    output.mkdir(parents=True, exist_ok=True)
    dng = write_synthetic_dng(output / "synthetic_chart.dng")
    info = describe(dng)
    console.print(f"wrote [bold]{dng}[/] ({info['width']}×{info['height']} {info['cfa']}, "
                  f"black {info['black_level'][0]:g}, white {info['white_level']:g})")
    results = []
    results += develop_batch([dng], output, get_preset("default"), "png", overwrite=True)
    results += develop_batch([dng], output / "linear", get_preset("linear"), "exr", overwrite=True)
    results += develop_batch([dng], output / "preview", get_preset("preview"), "jpg", overwrite=True)
    for r in results:
        if r.status != "done":
            console.print(f"[red]{r.path}: {r.error}[/]")
            raise typer.Exit(1)
        console.print(f"  {r.output}  ({r.seconds:.2f} s)")
    console.print(f"results are in [bold]{output.resolve()}[/]")
