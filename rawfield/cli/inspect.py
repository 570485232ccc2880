"""``rawfield inspect FILE...``: what the toolkit reads from raw files (rich table or JSON)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from rawfield.cli._common import console, err_console, report_errors


@report_errors
def inspect_cli(
    files: Annotated[list[Path], typer.Argument(help="Raw files (DNG, CR2, NEF, ARW, KDC, ...) or folders of them.")],
    json_out: Annotated[bool, typer.Option("--json", help="Print a JSON list instead of a table.")] = False,
) -> None:
    """Print the CFA, levels, white balance, exposure and colour calibration of raw files.

    A file that cannot be read is reported (in JSON as {"path", "error"}) and the exit code is 1.
    """
    from rawfield.capture.burst import collect_inputs
    from rawfield.capture.raw import describe
    from rawfield.errors import RawfieldError

    # a folder stands for its raw files; a file is described (or reported) as given
    files = [p for f in files for p in (collect_inputs([f]) if f.is_dir() else [f])]
    records: list[dict[str, Any]] = []
    failed = 0
    for f in files:
        try:
            records.append(describe(f))
        except RawfieldError as exc:
            failed += 1
            records.append({"path": str(f), "error": exc.message, "error_type": type(exc).__name__, "fix": exc.hint})
    if json_out:
        typer.echo(json.dumps(records, indent=2))
    else:
        from rich.table import Table

        table = Table(title="raw files", show_lines=False)
        for col in ("file", "camera", "size", "CFA", "black", "white", "as-shot WB", "ISO", "shutter", "f/"):
            table.add_column(col)
        for r in records:
            if "error" in r:
                continue
            wb = "—" if r["as_shot_wb"] is None else " ".join(f"{v:.3f}" for v in r["as_shot_wb"])
            shutter = "—" if not r["exposure_time"] else (
                f"1/{1 / r['exposure_time']:.0f}" if r["exposure_time"] < 1 else f"{r['exposure_time']:g}s")
            table.add_row(Path(r["path"]).name, r["model"] or r["make"] or "—",
                          f"{r['width']}×{r['height']}", r["cfa"] or "linear",
                          " ".join(f"{v:g}" for v in r["black_level"]), f"{r['white_level']:g}", wb,
                          f"{r['iso']:g}" if r["iso"] else "—", shutter,
                          f"{r['f_number']:g}" if r["f_number"] else "—")
        console.print(table)
        for r in records:
            if "error" in r:
                err_console.print(f"[red]{r['path']}[/]: {r['error_type']}: {r['error']}", highlight=False,
                                  soft_wrap=True)  # a path never wraps
    if failed:
        err_console.print(f"{failed} of {len(files)} file(s) could not be read")
        raise typer.Exit(1)
