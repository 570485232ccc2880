"""``rawfield merge BURST_DIR -o merged.dng``: align-and-merge a handheld burst, or an exposure bracket."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, report_errors


@report_errors
def merge_cli(
    burst: Annotated[Path, typer.Argument(help="Folder of raw frames of one camera.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="merged.dng (or .exr: developed scene-linear).")],
    reference: Annotated[str, typer.Option(help="auto (sharpest of the first 3) or a frame index.")] = "auto",
    tile: Annotated[int, typer.Option(help="Tile size in 2x2-binned pixels (alignment and merge).")] = 16,
    robustness: Annotated[float, typer.Option(help="Wiener robustness c: larger averages more, ghosts more.")] = 64.0,
    warp: Annotated[str, typer.Option(help="How frames are moved: demosaic (accurate on fine detail) or planes "
                                           "(HDR+'s per-plane shift, faster).")] = "demosaic",
    spatial: Annotated[float, typer.Option(help="Spatial denoising after the merge (HDR+ §5): the largest strength "
                                                "a tile may take (each tile's chosen by its risk estimate), 0 = off.")]
    = 8.0,
    hdr: Annotated[bool, typer.Option("--hdr", help="Exposure-bracket HDR merge (frames of different exposures).")]
    = False,
    fmt: Annotated[str | None, typer.Option("--format", help="dng or exr (default: from the output suffix).")] = None,
    profile: Annotated[Path | None, typer.Option(help="Calibration profile with the camera's noise.")] = None,
    super_resolution: Annotated[int | None, typer.Option(
        "--super-resolution", help="Multi-frame super-resolution at this scale (1: demosaic-free, 2: twice the "
                                   "sensor's size): linear RGB, as a LinearRaw DNG or EXR.")] = None,
    device: Annotated[str, typer.Option(help="auto, cpu, cuda[:N], mps.")] = "auto",
) -> None:
    """Merge a burst in the raw domain (HDR+ align-and-merge, or --hdr bracket merge) into one DNG."""
    from rawfield.workflows.merge import merge

    rec = merge(burst, output, reference=reference, tile=tile, robustness=robustness, warp=warp, spatial=spatial,
                hdr=hdr, fmt=fmt, profile=profile, super_resolution=super_resolution,
                device=device, progress=lambda m: console.print(f"  {m}"))
    shifts = [f["max_shift_px"] for f in rec["frames"] if "max_shift_px" in f]
    console.print(f"merged {len(rec['frames'])} frames ({rec['mode']}, reference {rec['reference']}) into "
                  f"[bold]{output}[/] in {rec['seconds']:.1f} s"
                  + (f"; largest tile shift {max(shifts):.1f} px" if shifts else ""))
