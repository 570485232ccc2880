"""``rawfield view RUN``: a live web viewer of a trained run (viser), the look as sliders."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import Device, console, report_errors


@report_errors
def view_cli(
    run: Annotated[Path, typer.Argument(help="A trained run folder.")],
    port: Annotated[int, typer.Option(help="Port of the web page.")] = 8080,
    host: Annotated[str, typer.Option(help="Address to bind (0.0.0.0 to reach it from other machines).")]
    = "127.0.0.1",
    max_size: Annotated[int | None, typer.Option(help="Longer side of the full-size render in px (default: the "
                                                      "training frames').")] = None,
    device: Device = "auto",
) -> None:
    """Orbit a trained scene in the browser: EV, focus (click to focus), aperture, white balance, tone curve or
    OCIO view as sliders, the same functions render uses; save PNG/EXR, add keyframes to RUN/paths/viewer.json.

    A coarse image while the camera moves, refined when it stops. Needs the viewer extra (pip install
    'rawfield[viewer]'). Ctrl-C stops it.
    """
    from rawfield.errors import InvalidInputError

    try:
        import viser  # noqa: F401
    except ImportError:
        raise InvalidInputError("the viewer needs viser", hint="pip install 'rawfield[viewer]'") from None
    from rawfield.workflows.viewer import view

    v = view(run, host=host, port=port, device=device, max_size=max_size, block=False)
    console.print(f"viewing [bold]{run}[/] at http://{host}:{v.port} (Ctrl-C stops)")
    try:
        import time

        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        v.stop()
