"""``rawfield reexpose RUN --ev E``: HDR re-exposure of one linear render."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import Device, View, WhiteBalance, report_errors, report_files


@report_errors
def reexpose_cli(
    run: Annotated[Path, typer.Argument(help="A trained run folder.")],
    ev: Annotated[list[float], typer.Option(help="Exposure change in stops (repeatable).")],
    frame: Annotated[int, typer.Option(help="Training view to re-expose.")] = 0,
    tonemap: Annotated[str, typer.Option(help="Tonemap for the PNGs (auto: the default look, as rawfield "
                                         "develop).")] = "auto",
    wb: WhiteBalance = None,
    view: View = None,
    device: Device = "auto",
) -> None:
    """HDR re-exposure: one linear render, then a PNG per EV (2^EV in linear light, no re-render)."""
    from rawfield.workflows.radiance import render

    report_files(render(run, path=f"frame:{frame}", evs=tuple(ev), tonemap=tonemap, formats=("exr", "png"),
                   name=f"frame{frame}_reexpose", white_balance=wb, view=view, device=device))
