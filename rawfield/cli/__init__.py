"""The ``rawfield`` command line: one module per command, each a thin layer over the library."""

from __future__ import annotations

import typer

from rawfield.cli import bench as _bench
from rawfield.cli import calibrate as _calibrate
from rawfield.cli import demo as _demo
from rawfield.cli import develop as _develop
from rawfield.cli import eval as _eval
from rawfield.cli import export as _export
from rawfield.cli import inspect as _inspect
from rawfield.cli import merge as _merge
from rawfield.cli import poses as _poses
from rawfield.cli import reexpose as _reexpose
from rawfield.cli import refocus as _refocus
from rawfield.cli import render as _render
from rawfield.cli import simulate as _simulate
from rawfield.cli import train as _train
from rawfield.cli import view as _view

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
app.command("poses")(_poses.poses_cli)
app.command("train")(_train.train_cli)
app.command("eval")(_eval.eval_cli)
app.command("render")(_render.render_cli)
app.command("refocus")(_refocus.refocus_cli)
app.command("reexpose")(_reexpose.reexpose_cli)
app.command("view")(_view.view_cli)
app.command("export")(_export.export_cli)
app.command("demo")(_demo.demo_cli)
app.command("bench")(_bench.bench_cli)


def main() -> None:
    """Console-script entry point."""
    app()
