"""``rawfield bench [SECTION...] [--quick|--full] -o DIR [--scene DIR]``: the benchmark suite."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rawfield.cli._common import console, report_errors


@report_errors
def bench_cli(
    sections: Annotated[list[str] | None, typer.Argument(
        help="Sections to run (default all): demosaic, develop, radiance, shutter, fourier, calibration, merge, "
             "surface.")] = None,
    quick: Annotated[bool, typer.Option("--quick/--full", help="Tiny sizes (minutes) or the real measurement.")] = True,
    output: Annotated[Path, typer.Option("-o", "--output", help="Folder for bench.json, bench.md, plots.")] = Path(
        "bench_output"),
    scene: Annotated[Path | None, typer.Option(help="Posed scene of images, any layout (transforms, COLMAP, "
                                               "LLFF): radiance, shutter.")] = None,
    merge: Annotated[bool, typer.Option(help="Keep the other sections of an existing report in -o.")] = False,
    size: Annotated[int | None, typer.Option(help="shutter: image size (longer side, px).")] = None,
    steps: Annotated[int | None, typer.Option(help="shutter: training steps per cell (the same for every method).")]
    = None,
    seconds: Annotated[float | None, typer.Option(help="shutter: each training's wall-clock budget, the same for "
                                                "every method; without --steps it sets the steps (as rawfield "
                                                "train --seconds), with them the first reached wins.")] = None,
    seeds: Annotated[int | None, typer.Option(help="shutter: seeds per cell (noise and training).")] = None,
    views: Annotated[str | None, typer.Option(help="shutter: at most TRAIN,TEST views (e.g. 40,4; default: a "
                                              "scene's whole split as rawfield train holds it out, 1 in 8; lego "
                                              "40,5).")] = None,
    columns: Annotated[str | None, typer.Option(help="shutter: the shutter columns to run, e.g. '∞,1/60,1/240' "
                                                "(default: all seven; lego's control keeps ∞, 1/7, 1/240).")] = None,
    skip_training: Annotated[bool, typer.Option(help="shutter: score only the rows that need no training (noisy "
                                                "input, BM3D-VST, burst merge), on the same captures.")] = False,
    depth_cues: Annotated[bool, typer.Option(help="shutter: supervise every trained row's depth with the scene's "
                                             "SfM points, where it has them.")] = True,
    depth_weight: Annotated[str | None, typer.Option(help="shutter: the depth cues' weight, one for every "
                                                     "trained row (default: the preset's); several, e.g. "
                                                     "'0.03,0.1,0.3': each row's chosen per column on its "
                                                     "training frames (one in eight held back).")] = None,
    nll_prior: Annotated[str | None, typer.Option(help="shutter: the NLL row's prior noise (RadianceConfig."
                                                  "nll_prior_noise; 0: off, the default); several, e.g. "
                                                  "'0,1e-2,1e-3,1e-4': chosen per column on its training frames (the "
                                                  "same split as --depth-weight's).")] = None,
    rawnerf_eps: Annotated[str | None, typer.Option(help="shutter: the RawNeRF row's ε (RadianceConfig.rawnerf_eps;"
                                                    " default the paper's 1e-3); several, e.g. '1e-3,1e-2,1e-1': "
                                                    "chosen per column on its training frames (the same split).")]
    = None,
    rawnerf_tv: Annotated[str | None, typer.Option(help="shutter: the RawNeRF row's TV weight (its prior's strength;"
                                                   " default the preset's); several, e.g. '0.05,120,500,2000': "
                                                   "chosen per column after its ε, with it.")] = None,
    select_on: Annotated[str, typer.Option(help="shutter: what those choices minimise on the validation "
                                                "frames: linear (the squared error in the training data's space) "
                                                "or display (weighted to the sRGB display the scores see, the "
                                                "noise variance subtracted).")] = "linear",
) -> None:
    """Accuracy against time for every method choice: JSON, a markdown report and PNG plots."""
    from rawfield.bench import run_suite
    from rawfield.errors import InvalidInputError

    if select_on not in ("linear", "display"):
        raise InvalidInputError(f"--select-on {select_on!r}", hint="give linear or display")
    if seconds is not None and not seconds > 0:
        raise InvalidInputError(f"--seconds {seconds}", hint="give a positive number of seconds per training")
    shutter: dict = {"size": size, "steps": steps, "seconds": seconds, "seeds": seeds,
                     "train": False if skip_training else None,
                     "depth_cues": None if depth_cues else False,
                     "select_on": None if select_on == "linear" else select_on}
    if depth_weight is not None:
        shutter["depth_weight"] = _candidates("--depth-weight", depth_weight,
                                              "give a weight ≥ 0, or several to choose among, e.g. 0.03,0.1,0.3")
    if nll_prior is not None:
        shutter["nll_prior"] = _candidates("--nll-prior", nll_prior, "give a noise variance ≥ 0 (0: off), or "
                                           "several to choose among, e.g. 0,1e-2,1e-3,1e-4")
    if rawnerf_eps is not None:
        shutter["rawnerf_eps"] = _candidates("--rawnerf-eps", rawnerf_eps, "give an ε ≥ 0, or several to choose "
                                             "among, e.g. 1e-3,1e-2,1e-1")
    if rawnerf_tv is not None:
        shutter["rawnerf_tv"] = _candidates("--rawnerf-tv", rawnerf_tv, "give a TV weight ≥ 0, or several to "
                                            "choose among, e.g. 0.05,120,500,2000")
    if views is not None:
        parts = views.split(",")
        if len(parts) != 2 or not all(p.strip().isdigit() and int(p) > 0 for p in parts):
            raise InvalidInputError(f"--views {views!r}", hint="give TRAIN,TEST view counts, e.g. 40,4")
        shutter["views"] = (int(parts[0]), int(parts[1]))
    if columns is not None:
        from rawfield.bench.shutter import SHUTTERS

        labels = [c.strip() for c in columns.split(",") if c.strip()]
        known = [lbl for lbl, _ in SHUTTERS]
        if not labels or any(lbl not in known for lbl in labels):
            raise InvalidInputError(f"--columns {columns!r}", hint=f"give shutter labels among {', '.join(known)}")
        shutter["columns"] = labels
    js, md = run_suite(output, quick=quick, sections=sections, scene=scene, merge=merge,
                       shutter={k: v for k, v in shutter.items() if v is not None},
                       log=lambda m: console.print(f"  {m}"))
    console.print(f"report [bold]{md}[/] (data {js})")


def _candidates(option: str, text: str, hint: str) -> float | tuple[float, ...]:
    """``"a,b,…"`` → one finite value ≥ 0, or a tuple of distinct candidates (in order) to choose among;
    anything else is an :class:`~rawfield.errors.InvalidInputError` naming ``option`` with ``hint``."""
    from rawfield.errors import InvalidInputError

    try:
        vals = tuple(dict.fromkeys(float(w) for w in text.split(",") if w.strip()))
    except ValueError:
        vals = ()
    if not vals or any(not (0 <= w < float("inf")) for w in vals):
        raise InvalidInputError(f"{option} {text!r}", hint=hint)
    return vals[0] if len(vals) == 1 else vals
