"""The ``rawfield`` command line: one module per command, each a thin layer over the library."""

from __future__ import annotations

import typer

from rawfield.cli import bench as _bench
from rawfield.cli import calibrate as _calibrate
from rawfield.cli import demo as _demo
from rawfield.cli import develop as _develop
from rawfield.cli import inspect as _inspect
from rawfield.cli import merge as _merge
from rawfield.cli import radiance as _radiance
from rawfield.cli import simulate as _simulate

app = typer.Typer(
    name="rawfield",
    help="Camera ISP and RawNeRF toolkit: inspect and develop raw files, simulate captures, train radiance fields.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("inspect")(_inspect.inspect_cli)
app.command("develop")(_develop.develop_cli)
app.command("simulate")(_simulate.simulate_cli)
app.command("merge")(_merge.merge_cli)
app.add_typer(_calibrate.app, name="calibrate")
app.command("poses")(_radiance.poses_cli)
app.command("train")(_radiance.train_cli)
app.command("render")(_radiance.render_cli)
app.command("refocus")(_radiance.refocus_cli)
app.command("reexpose")(_radiance.reexpose_cli)
app.command("export")(_radiance.export_cli)
app.command("demo")(_demo.demo_cli)
app.command("bench")(_bench.bench_cli)


def main() -> None:
    """Console-script entry point."""
    app()
