"""``rawfield eval RUN [--json]``: a trained run scored on its held-out views (and a few training views)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, report_errors


@report_errors
def eval_cli(
    run: Annotated[Path, typer.Argument(help="A trained run folder.")],
    json_out: Annotated[bool, typer.Option("--json", help="Print eval.json instead of a table.")] = False,
    train_views: Annotated[int, typer.Option(help="Training views scored beside the held-out ones.")] = 4,
    images: Annotated[bool, typer.Option(help="Write render | truth | error PNGs to RUN/eval/.")] = True,
    device: Annotated[str, typer.Option(help="auto (CUDA when present), cpu, cuda, cuda:N or mps.")] = "auto",
) -> None:
    """Score a trained run on its held-out views: PSNR (8-bit sRGB), affine PSNR, SSIM.

    Per view and mean: PSNR of the 8-bit sRGB images (what NeRF papers report), PSNR under multinerf's affine
    protocol (raw and dark inputs), SSIM; the same on a few training views, so the gap (overfitting) shows.
    Writes RUN/eval/eval.json and render | truth | error PNGs."""
    from rich.table import Table

    from rawfield.workflows.evaluate import evaluate

    res = evaluate(run, train_views=train_views, images=images, device=device)
    if json_out:
        print(json.dumps(res, indent=2))
        return
    table = Table(title=f"{run}: held-out and training views")
    for col in ("split", "frame", "PSNR dB", "affine PSNR dB", "SSIM"):
        table.add_column(col)
    for split in ("test", "train"):
        for v in res[split]["views"]:
            table.add_row(split, v["frame"], f"{v['psnr']:.2f}", f"{v['psnr_affine']:.2f}", f"{v['ssim']:.4f}")
        m = res[split]["mean"]
        if m:
            table.add_row(f"[bold]{split} mean[/]", "", f"[bold]{m['psnr']:.2f}[/]", f"{m['psnr_affine']:.2f}",
                          f"{m['ssim']:.4f}")
    console.print(table)
    if "gap_db" in res:
        console.print(f"train − held-out PSNR: {res['gap_db']:.2f} dB; eval.json in [bold]{Path(run) / 'eval'}[/]")
