"""``rawfield develop INPUT... -o OUTDIR``: colour-managed batch development of raw files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, err_console, report_errors


@report_errors
def develop_cli(
    inputs: Annotated[list[Path], typer.Argument(help="Raw files or folders of raw files.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Output folder.")],
    recursive: Annotated[bool, typer.Option("--recursive", "-r", help="Descend into sub-folders.")] = False,
    preset: Annotated[str, typer.Option(help="Preset: default, linear, preview.")] = "default",
    config: Annotated[Path | None, typer.Option(help="TOML file of settings (over the preset).")] = None,
    fmt: Annotated[str, typer.Option("--format", help="exr (linear float), tiff (16-bit), png, jpg.")] = "png",
    demosaic: Annotated[str | None, typer.Option(
        help="bilinear, malvar2004, menon2007, mlri2016 (~1.5 s/MP), ari2017 (sharper, ~6 s/MP), gharbi2016 "
             "(the learned extra).")] = None,
    denoise: Annotated[str | None, typer.Option(
        help="none, or bm3d (the denoise extra): BM3D on the raw planes, noise from --profile, else the DNG "
             "NoiseProfile, else estimated from the frame.")] = None,
    wb: Annotated[str | None, typer.Option(help="as-shot, grey-world, white-patch, or kelvin (e.g. 5500).")] = None,
    ev: Annotated[float | None, typer.Option(help="Exposure change in stops.")] = None,
    tonemap: Annotated[str | None, typer.Option(
        help="auto (default: local, highlights compressed with their texture kept, nothing clipped), none "
             "(clip at white), shoulder, reinhard2002, hable, aces_narkowicz2015, agx, local.")] = None,
    space: Annotated[str | None, typer.Option(help="srgb, rec2020, display-p3, acescg, ...")] = None,
    view: Annotated[str | None, typer.Option(help='OCIO view, e.g. "ACES 2.0 - SDR 100 nits (Rec.709)".')] = None,
    display: Annotated[str, typer.Option(help="OCIO display for --view.")] = "sRGB - Display",
    profile: Annotated[Path | None, typer.Option(
        help="Camera profile (rawfield calibrate): its calibrated CCM and its noise (for --denoise).")] = None,
    quality: Annotated[int, typer.Option(help="JPEG quality.")] = 95,
    half: Annotated[bool, typer.Option(help="Store EXR as 16-bit half float.")] = False,
    jobs: Annotated[int, typer.Option(help="Parallel files (default: CPU cores).")] = 0,
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler tcp://HOST:PORT.")] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace existing outputs.")] = False,
) -> None:
    """Develop raw files to images, with a JSON sidecar of every setting used.

    A file that fails is reported and the batch goes on; the exit code is 1 if any failed.
    Existing outputs are skipped unless --overwrite, so re-running resumes a batch.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from rawfield.workflows.develop import collect_inputs, develop_batch, develop_config

    cfg = develop_config(preset, config=config, profile=profile, demosaic=demosaic, denoise=denoise, wb=wb, ev=ev,
                         tonemap=tonemap, space=space, view=view, display=display)
    files = collect_inputs(inputs, recursive)
    if not files:
        err_console.print("no raw files found in the inputs")
        raise typer.Exit(1)
    import os
    import time

    jobs = jobs if jobs > 0 else (os.cpu_count() or 1)
    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[rate]}"), TimeRemainingColumn()]
    start = time.perf_counter()
    with Progress(*columns, console=err_console, transient=False) as bar:
        task = bar.add_task("developing", total=len(files), rate="")

        def tick(r) -> None:
            n = bar.tasks[task].completed + 1
            bar.update(task, advance=1, rate=f"{n / max(time.perf_counter() - start, 1e-9):.2f} files/s")

        results = develop_batch(files, output, cfg, fmt, overwrite=overwrite, quality=quality, half=half,
                                jobs=min(jobs, len(files)), scheduler=scheduler, progress=tick)
    from rich.table import Table

    table = Table(title=f"developed into {output}")
    for col in ("file", "status", "seconds", "detail"):
        table.add_column(col)
    for r in results:
        style = {"done": "green", "skipped": "yellow", "failed": "red"}[r.status]
        detail = r.error if r.error else (r.output.name if r.output else "")
        table.add_row(r.path.name, f"[{style}]{r.status}[/]", f"{r.seconds:.2f}", detail)
    console.print(table)
    failed = sum(r.status == "failed" for r in results)
    if failed:
        err_console.print(f"{failed} of {len(results)} file(s) failed")
        raise typer.Exit(1)
