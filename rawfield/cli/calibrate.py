"""``rawfield calibrate noise|color``: fit a camera's noise and colour from captures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, report_errors

app = typer.Typer(help="Fit a camera: noise (photon transfer) and colour (ColorChecker).", no_args_is_help=True)


@app.command("noise")
@report_errors
def noise_cli(
    inputs: Annotated[list[Path], typer.Argument(help="Raw frames of a static scene, or folders of them.")],
    json_out: Annotated[bool, typer.Option("--json", help="Print the fit as JSON.")] = False,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Write a profile (.toml or .json).")] = None,
) -> None:
    """Shot and read noise per CFA channel and ISO, from bursts of a static scene (frames grouped
    by ISO; at least 2 per ISO, 8+ recommended)."""
    from rawfield.calibration.noise import calibrate_files
    from rawfield.calibration.profile import save_profile
    from rawfield.capture.burst import collect_inputs

    profile = calibrate_files(collect_inputs(inputs))
    if output is not None:
        save_profile(output, profile)
    if json_out:
        typer.echo(json.dumps(profile, indent=2))
        return
    from rich.table import Table

    table = Table(title=f"noise of {profile['camera']}")
    for col in ("ISO", "frames", "channel", "shot (var per unit)", "read (var)"):
        table.add_column(col)
    for p in profile["profiles"]:
        for c, v in p["noise"].items():
            table.add_row(f"{p['iso']}", str(p["frames"]), c, f"{v['shot']:.4g}", f"{v['read']:.4g}")
    console.print(table)


@app.command("color")
@report_errors
def color_cli(
    raw_file: Annotated[Path, typer.Argument(help="A raw capture of an X-Rite ColorChecker (24 patches).")],
    patches: Annotated[Path | None, typer.Option(help="JSON list of 24 [x, y] patch centres, row-major.")] = None,
    grid: Annotated[str | None, typer.Option(
        help="Centres of the 4 corner patches 'x,y;x,y;x,y;x,y' (top-left, top-right, bottom-left, "
             "bottom-right); the others are interpolated.")] = None,
    detect: Annotated[bool, typer.Option("--detect", help="Find the chart automatically.")] = False,
    method: Annotated[str, typer.Option(help="cheung2004 (3x3) or finlayson2015 (root-polynomial).")] = "cheung2004",
    json_out: Annotated[bool, typer.Option("--json", help="Print the fit and ΔE2000 per patch as JSON.")] = False,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Write/extend a profile with the CCM.")] = None,
) -> None:
    """Fit a colour-correction matrix from a ColorChecker capture; ΔE2000 per patch (and leave-one-out).

    Patches are located by --patches, --grid or --detect (colour-checker-detection's segmentation).
    """
    from rawfield.calibration.colour import calibrate_raw

    report = calibrate_raw(raw_file, patches=patches, grid=grid, detect=detect, method=method, profile=output)
    if json_out:
        typer.echo(json.dumps(report, indent=2))
        return
    console.print(f"{method}: mean ΔE2000 {report['mean_delta_e2000']:.2f} (max {report['max_delta_e2000']:.2f}), "
                  f"leave-one-out mean {report['loo_mean_delta_e2000']:.2f}")
