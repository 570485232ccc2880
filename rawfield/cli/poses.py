"""``rawfield poses FOLDER``: camera poses from the raws themselves (ISP previews → pycolmap), or imported."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import MaxSize, console, default_run, report_errors


@report_errors
def poses_cli(
    folder: Annotated[Path, typer.Argument(help="Folder of raw files (one camera).")],
    run: Annotated[Path | None, typer.Option("-o", "--run", help="Run folder (default runs/<folder name>).")] = None,
    poses_from: Annotated[Path | None, typer.Option("--from", help="Import instead: COLMAP model folder, "
                                                    "transforms.json or poses_bounds.npy.")] = None,
    max_size: MaxSize = 1000,
) -> None:
    """Estimate camera poses from the raws themselves (ISP previews → pycolmap), or import them."""
    from rawfield.workflows.radiance import Run, poses_for

    r = Run(run or default_run(folder))
    _, _, poses = poses_for(folder, r, poses_from=poses_from, max_size=max_size, recompute=True,
                         progress=lambda m: console.print(f"  {m}"))
    st = poses.stats
    err = st.get("mean_reprojection_error_px")
    console.print(f"posed [bold]{len(poses)}[/] frames ({poses.source})"
                  + (f", {st.get('points', 0)} points, mean reprojection error {err:.2f} px" if err is not None else "")
                  + (f"; not registered: {', '.join(st['not_registered'])}" if st.get("not_registered") else ""))
    console.print(f"poses in [bold]{r.poses_path}[/]")
