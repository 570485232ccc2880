"""Shared CLI helpers: error reporting without tracebacks, consoles."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from rawfield.errors import RawfieldError

console = Console()
err_console = Console(stderr=True)


def report_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn a :class:`RawfieldError` into a one- or two-line message and a non-zero exit."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except RawfieldError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, markup=True, soft_wrap=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            err_console.print("interrupted")
            raise typer.Exit(130) from None

    return wrapper


# options and helpers shared by the radiance commands (poses, train, render, refocus, reexpose, export)
RunOpt = Annotated[Path, typer.Option("-o", "--run", help="Run folder (poses, checkpoints, logs, renders).")]
Binning = Annotated[int, typer.Option(help="1 = full resolution, 2 = Bayer-aware 2x2 binning for training.")]
MaxSize = Annotated[int, typer.Option(help="Longer side of the previews used for structure from motion.")]
Device = Annotated[str, typer.Option(help="auto (CUDA when present), cpu, cuda, cuda:N or mps.")]
WhiteBalance = Annotated[float | None, typer.Option("--wb", help="White balance in kelvin, e.g. 5500 (default: the "
                                                                 "run's as-shot).")]
View = Annotated[str | None, typer.Option(help='OCIO view instead of --tonemap, e.g. "ACES 2.0 - SDR 100 nits '
                                               '(Rec.709)" (the display: sRGB).')]



def default_run(folder: Path) -> Path:
    return Path("runs") / folder.resolve().name


def parse_focus(value: str | None) -> float | str | None:
    if value is None or value == "auto":
        return value
    try:
        return float(value)
    except ValueError:
        from rawfield.errors import InvalidInputError

        raise InvalidInputError(f"--focus {value!r} is not a distance",
                                hint="give scene units, e.g. 2.5, or auto") from None


def parse_px(value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    try:
        x, y = (int(v) for v in value.split(","))
        return x, y
    except ValueError:
        from rawfield.errors import InvalidInputError

        raise InvalidInputError(f"--at {value!r}", hint="give the pixel as X,Y") from None


def report_files(files: list[Path]) -> None:
    for f in files:
        console.print(f"  {f}")
    if files:
        console.print(f"{len(files)} file(s) in [bold]{files[0].parent}[/]")
