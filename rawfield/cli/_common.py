"""Shared CLI helpers: error reporting without tracebacks, consoles."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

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
