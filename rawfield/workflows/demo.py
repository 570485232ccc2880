"""The demo workflow (``rawfield demo``): the main job on a built-in default, end to end, at real size.

Simulates a dark, noisy raw burst (ISO 6400 DNGs, 1280×960) of the textured still life of
:mod:`rawfield.sim.scenes` with its true cameras beside the DNGs (``transforms.json``), trains the
``fast`` radiance preset on the 2×2-binned linear Bayer data (640×480) for a wall-clock budget, and
writes a novel view (640×480) as linear EXR and PNG, re-exposures (+2 / −2 EV), a thin-lens refocus
and a contact sheet. The scene is ours, so the novel view has a ground truth: its noise-free
capture. The demo scores the render against it, next to a noisy input frame developed the same way
(demosaiced, 2× area-downsampled to the render's size, same colour and tonemap) against its own
noise-free capture: PSNR in dB on the 8-bit display images.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(-10 * np.log10(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2) / 255.0**2))


def _ground_truth(cam, iso: float, shutter: float):
    """The noise-free linear camera RGB ``(3, H, W)`` of a camera of the scene at the demo's
    exposure, in the units the model learns (normalised raw at the reference exposure)."""
    import dataclasses

    from rawfield.isp.noise import NoiseModel
    from rawfield.sim.scenes import Tabletop, render_truth
    from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, simulate_capture

    sensor = dataclasses.replace(Sensor(), cfa=None, noise=NoiseModel())
    img, _ = render_truth(Tabletop(), cam)
    return simulate_capture(Scene(img), sensor, CaptureSettings(shutter=shutter, iso=iso), normalised=True).counts


def demo(output: str | Path = "demo_output", *, frames: int = 16, steps: int = 12000, seconds: float = 420.0,
         iso: float = 6400.0,
         width: int = 1280, height: int = 960, say: Callable[[str], None] = lambda m: None) -> dict:
    """Run the demo into ``output`` (its ``raws/`` and ``run/`` are replaced). ``width × height``
    is the sensor size; training and renders are at half of it; ``steps`` of training, stopped
    early at ``seconds``. ``say`` receives progress lines. Writes ``output/demo.json`` and returns
    ``{"seconds", "train", "psnr": {"render", "input", "gain"}, ..., "files": {label: path}}``."""
    import dataclasses

    import torch

    from rawfield.capture.raw import read_raw
    from rawfield.imageio import read_image, write_image
    from rawfield.isp.demosaic import menon2007
    from rawfield.isp.encode import quantise
    from rawfield.radiance.camera_paths import camera_path
    from rawfield.sim.scenes import write_tabletop_burst
    from rawfield.workflows.radiance import Run, render, to_display, train

    t0 = time.perf_counter()
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    raws, run_dir = output / "raws", output / "run"
    for old in (raws, run_dir):
        if old.exists():
            shutil.rmtree(old)
    say(f"[bold]1/4[/] simulating {frames} dark raw frames ({width}x{height}, ISO {iso:g}) of the built-in scene")
    paths, true_cams, _ = write_tabletop_burst(raws, frames=frames, width=width, height=height, iso=iso,
                                               true_cameras=True)
    shutter = 1 / 100 * 100 / iso  # write_tabletop_burst's default: the scene at the reference brightness
    say(f"[bold]2/4[/] training on the 2x2-binned mosaics ({width // 2}x{height // 2}) for {seconds:g} s "
        "(poses: the simulator's true cameras, transforms.json)")
    # the thumbnail sampling (64 samples, a 96³ grid; ``size_reference`` 0): sized to 640 px, each step would
    # cost ~3× and the demo would leave its 5-minute budget
    summary = train(raws, run_dir, preset="fast", binning=2, steps=steps, seconds=seconds,
                    settings={"size_reference": 0}, log=lambda m: say(f"    {m}"))
    say(f"    {summary['steps']} steps, train PSNR {summary['psnr']:.2f} dB (linear raw, observed channels)")
    say("[bold]3/4[/] rendering a novel view, re-exposures and a refocus")
    mid = f"between:{frames // 2 - 1}"
    novel = render(run_dir, path=mid, evs=(0.0, 2.0, -2.0), formats=("exr", "png"), name="novel_view",
                   progress=False)
    refocus = render(run_dir, path=mid, focus="auto", aperture_radius=0.08, lens_samples=6, formats=("exr", "png"),
                     name="refocused", progress=False)
    say("[bold]4/4[/] scoring against the noise-free captures, contact sheet")
    colour = Run(run_dir).info()["colour"]

    def display(rgb: torch.Tensor) -> np.ndarray:
        return quantise(to_display(rgb.float(), colour, ev=0.0), 8).transpose(1, 2, 0)

    half = [dataclasses.replace(c.scaled(0.5), cfa=None) for c in true_cams]
    truth_novel = display(torch.as_tensor(_ground_truth(camera_path(half, mid)[0], iso, shutter)))
    rendered = np.asarray(read_image(novel[1])[0])[..., :3]
    k = frames // 2  # a training frame next to the novel view, developed the same way
    raw = read_raw(paths[k])
    rgb = menon2007(raw.normalised(), raw.cfa)
    rgb = torch.nn.functional.avg_pool2d(rgb[None], 2)[0]  # to the render's size (averages 4: like binning)
    noisy = display(rgb)
    truth_input = display(torch.as_tensor(_ground_truth(half[k], iso, shutter)))
    psnr = {"render": _psnr(rendered, truth_novel), "input": _psnr(noisy, truth_input)}
    psnr["gain"] = psnr["render"] - psnr["input"]
    say(f"    novel view vs its noise-free capture: [bold]{psnr['render']:.2f} dB[/]; noisy input frame, developed "
        f"the same way: {psnr['input']:.2f} dB ([bold]{psnr['gain']:+.2f} dB[/])")
    write_image(output / "ground_truth_novel_view.png", np.ascontiguousarray(truth_novel))

    def load(p: Path) -> np.ndarray:
        return np.asarray(read_image(p)[0])[..., :3]

    top = np.concatenate([noisy, rendered, truth_novel], 1)
    bottom = np.concatenate([load(novel[2]), load(novel[3]), load(refocus[1])], 1)
    sheet = write_image(output / "contact_sheet.png", np.ascontiguousarray(np.concatenate([top, bottom], 0)))
    files = {"noisy raw frames (DNG) + true cameras": raws, "novel view, linear EXR (+depth)": novel[0],
             "novel view PNG": novel[1], "re-exposed +2 EV": novel[2], "re-exposed -2 EV": novel[3],
             "refocused (thin lens, autofocus)": refocus[1], "ground truth of the novel view": output /
             "ground_truth_novel_view.png",
             "contact sheet: noisy input | render | ground truth / +2 EV | -2 EV | refocused": sheet}
    result = {"seconds": time.perf_counter() - t0, "train": summary, "psnr": psnr, "iso": iso,
              "sensor": [width, height], "render_size": [int(rendered.shape[1]), int(rendered.shape[0])]}
    (output / "demo.json").write_text(json.dumps(result, indent=2))
    return {**result, "files": files}
