"""``rawfield refocus RUN``: post-capture refocus of a view through a thin lens."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import Device, View, WhiteBalance, parse_focus, parse_px, report_errors, report_files


@report_errors
def refocus_cli(
    run: Annotated[Path, typer.Argument(help="A trained run folder.")],
    focus: Annotated[str, typer.Option(help="Focus distance (scene units) or auto.")] = "auto",
    at: Annotated[str | None, typer.Option(help="Autofocus pixel X,Y (default: the centre).")] = None,
    aperture: Annotated[float | None, typer.Option(help="f-number (needs the focal length in the raws).")] = None,
    aperture_radius: Annotated[float | None, typer.Option(help="Aperture radius in scene units.")] = None,
    frame: Annotated[int, typer.Option(help="Training view to refocus.")] = 0,
    lens_samples: Annotated[int, typer.Option(help="Rays per pixel through the lens.")] = 16,
    tonemap: Annotated[str, typer.Option(help="Tonemap for the PNG (auto: the default look, as rawfield "
                                         "develop).")] = "auto",
    wb: WhiteBalance = None,
    view: View = None,
    device: Device = "auto",
) -> None:
    """Post-capture refocus of a view through a thin lens (EXR + PNG)."""
    from rawfield.errors import InvalidInputError
    from rawfield.workflows.radiance import aperture_radius_for, render

    radius = aperture_radius_for(run, aperture, aperture_radius)
    if radius <= 0:
        raise InvalidInputError("refocus needs an aperture", hint="give --aperture F or --aperture-radius R")
    report_files(render(run, path=f"frame:{frame}", focus=parse_focus(focus), focus_pixel=parse_px(at),
                        aperture_radius=radius, lens_samples=lens_samples, tonemap=tonemap, formats=("exr", "png"),
                        white_balance=wb, view=view, device=device))
