"""The demo workflow (``rawfield demo``): the main job on a built-in default, end to end.

Simulates a low-light raw burst (ISO 800 DNGs) of the textured still life of
:mod:`rawfield.sim.scenes`, estimates the poses from the raws themselves, trains the ``fast``
radiance preset on the 2×2-binned linear Bayer data for a wall-clock budget, and writes a novel view
as linear EXR and PNG, re-exposures (+2 / −2 EV), a thin-lens refocus, and a contact sheet: a
developed noisy input frame next to the renders.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np


def demo(output: str | Path = "demo_output", *, frames: int = 16, seconds: float = 180.0, iso: float = 800.0,
         say: Callable[[str], None] = lambda m: None) -> dict:
    """Run the demo into ``output`` (its ``run/`` is replaced). ``say`` receives progress lines.
    Returns ``{"seconds", "pose_stats", "train", "files": {label: path}}``."""
    from rawfield.imageio import read_image, write_image
    from rawfield.isp.config import get_preset
    from rawfield.sim.scenes import write_tabletop_burst
    from rawfield.workflows.develop import develop_batch
    from rawfield.workflows.radiance import Run, render, train

    t0 = time.perf_counter()
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    raws, run_dir = output / "raws", output / "run"
    if run_dir.exists():
        shutil.rmtree(run_dir)
    say(f"[bold]1/4[/] simulating {frames} raw frames (ISO {iso:g}) of the built-in scene")
    paths, _, _ = write_tabletop_burst(raws, frames=frames, iso=iso)
    say(f"[bold]2/4[/] poses from the raws, then training for {seconds:g} s")
    summary = train(raws, run_dir, preset="fast", binning=2, steps=3000, seconds=seconds,
                    log=lambda m: say(f"    {m}"))
    stats = Run(run_dir).info()["pose_stats"]
    say(f"    posed {stats['registered']}/{frames} frames (reprojection error "
        f"{stats['mean_reprojection_error_px']:.2f} px); {summary['steps']} steps, train PSNR {summary['psnr']:.2f} dB")
    say("[bold]3/4[/] rendering a novel view, re-exposures and a refocus")
    mid = f"between:{frames // 2 - 1}"
    novel = render(run_dir, path=mid, evs=(0.0, 2.0, -2.0), formats=("exr", "png"), name="novel_view")
    refocus = render(run_dir, path=mid, focus="auto", aperture_radius=0.08, lens_samples=12, formats=("exr", "png"),
                     name="refocused")
    say("[bold]4/4[/] contact sheet")
    dev = develop_batch([paths[frames // 2]], output / "input_developed", get_preset("default"), "png",
                        overwrite=True)[0]

    def load(p: Path) -> np.ndarray:
        return np.asarray(read_image(p)[0])[..., :3]

    tiles = [load(dev.output), load(novel[1]), load(novel[2]), load(refocus[1])]
    h, w = tiles[1].shape[:2]
    noisy = tiles[0][:: tiles[0].shape[0] // h, :: tiles[0].shape[1] // w][:h, :w]  # same size as the renders
    sheet = write_image(output / "contact_sheet.png", np.concatenate([noisy] + tiles[1:], 1))
    files = {"noisy raw frames (DNG)": raws, "novel view, linear EXR (+depth)": novel[0], "novel view PNG": novel[1],
             "re-exposed +2 EV": novel[2], "re-exposed -2 EV": novel[3],
             "refocused (thin lens, autofocus)": refocus[1],
             "contact sheet: noisy input | render | +2 EV | refocused": sheet}
    return {"seconds": time.perf_counter() - t0, "pose_stats": stats, "train": summary, "files": files}
