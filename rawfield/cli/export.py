"""``rawfield export RUN``: a marching-cubes mesh and/or a depth point cloud of a trained run (PLY)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import Device, console, report_errors


@report_errors
def export_cli(
    run: Annotated[Path, typer.Argument(help="A trained run folder.")],
    mesh: Annotated[Path | None, typer.Option(help="Write the surface as a PLY mesh (vertex colours, normals).")]
    = None,
    points: Annotated[Path | None, typer.Option(help="Write a PLY point cloud from the training views' depth.")]
    = None,
    resolution: Annotated[int, typer.Option(help="Marching-cubes lattice per axis.")] = 256,
    level: Annotated[float | None, typer.Option(help="Level set: SDF value (default 0) or density (default 10).")]
    = None,
    stride: Annotated[int, typer.Option(help="Points: every N-th pixel of each training view.")] = 2,
    device: Device = "auto",
) -> None:
    """Export a trained run: a marching-cubes mesh and/or a depth point cloud (PLY, Blender/MeshLab)."""
    from rawfield.workflows.radiance import export

    summary = export(run, mesh=mesh, points=points, resolution=resolution, level=level, stride=stride, device=device)
    for key in ("mesh", "points"):
        if key in summary:
            s = summary[key]
            console.print(f"  {s['path']}: " + ", ".join(f"{k} {v}" for k, v in s.items() if k != "path"))
