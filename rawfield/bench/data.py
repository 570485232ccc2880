"""What the benchmark sections (and the scripts in ``benchmarks/``) measure on, defined once: the
shared-data folder, the Kodak set and its CPSNR loop, multi-view scenes as cameras + images, budgeted
radiance training with a held-out score, and the timing rule.

Images are ``(3, H, W)`` tensors for the radiance scenes; Kodak images are ``(H, W, 3)`` float32
numpy, the layout the demosaic anchors (colour-demosaicing, OpenCV, LibRaw) take and return.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from rawfield.errors import InvalidInputError

SHARED_DATA = Path(os.environ.get("RAWFIELD_SHARED_DATA",
                                  Path(__file__).resolve().parents[2].parent / "shared" / "data")).resolve()
"""``../shared/data`` beside the checkout (override with ``RAWFIELD_SHARED_DATA``); may not exist."""

KODAK = SHARED_DATA / "demosaic" / "kodak24"
LEGO = SHARED_DATA / "multiview" / "lego"


def best_of(fn: Callable[[], object], repeats: int = 3) -> float:
    """Fastest of ``repeats`` wall-clock timings in seconds (the same rule for ours and anchors)."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def rawpy_postprocess(path: str | Path, algorithm: str = "AHD", wb: list[float] | None = None) -> np.ndarray:
    """The LibRaw anchor as its users call it: ``rawpy.imread(path).postprocess``, 8-bit sRGB, no
    auto-brightening, demosaic ``algorithm`` (AHD, LINEAR, ...), white balance ``wb`` (R, G, B, G;
    default the file's as-shot multipliers)."""
    import rawpy

    with rawpy.imread(str(path)) as r:
        wb = list(r.camera_whitebalance) if wb is None else wb
        return r.postprocess(demosaic_algorithm=getattr(rawpy.DemosaicAlgorithm, algorithm), user_wb=wb,
                             output_bps=8, no_auto_bright=True)


def kodak_images(limit: int = 24) -> list[np.ndarray]:
    """The first ``limit`` Kodak24 images as ``(H, W, 3)`` float32 in [0, 1] (empty without the data)."""
    from rawfield.imageio import read_image

    return [read_image(f)[0][..., :3].astype(np.float32) / 255 for f in sorted(KODAK.glob("kodim*.png"))[:limit]]


def demosaic_cpsnr(methods: dict[str, Callable[[np.ndarray], np.ndarray]], images: list[np.ndarray],
                   cfa: str = "RGGB") -> dict[str, list[float]]:
    """CPSNR (:func:`rawfield.metrics.cpsnr`, 10 px crop) per image of each demosaic ``method``
    (``f(mosaic (H, W) float32) -> (H, W, 3)``) on the ``cfa`` re-mosaic of ``images``."""
    from rawfield.isp.cfa import mosaic
    from rawfield.metrics import cpsnr

    scores: dict[str, list[float]] = {k: [] for k in methods}
    for img in images:
        m = mosaic(torch.from_numpy(img).permute(2, 0, 1), cfa)[0].numpy()
        for name, fn in methods.items():
            scores[name].append(cpsnr(fn(m), img, channels_last=True))
    return scores


def scene_preset(scene: Path | None) -> str:
    """The radiance preset a benchmark scene trains with, the same for every method on it: ``fast`` for
    lego and the built-in tabletop (bounded, plain backgrounds), else the rule of ``rawfield train
    --preset auto`` (:func:`rawfield.workflows.radiance.auto_preset`: ``unbounded`` — scene contraction —
    for a real capture, whose walls and floor run past any box)."""
    if scene is None or Path(scene).resolve() == LEGO.resolve():
        return "fast"
    from rawfield.capture.datasets import load_dataset
    from rawfield.workflows.radiance import auto_preset

    return auto_preset(load_dataset(scene))[0]


def posed_views(folder: Path, size: int, *, holdout: int = 8, views: tuple[int, int] | None = None) -> dict:
    """A posed scene folder as ``rawfield train`` sees it: its split (the layout's test frames, else every
    ``holdout``-th frame held out, LLFF's 1 in 8), normalised poses, and the config, scene box and space
    record :func:`~rawfield.workflows.radiance.resolve_config` chooses for it (preset ``auto``). ``views``
    ``(TRAIN, TEST)``: at most that many of each, spread evenly over the split (None: all). Images
    ``(3, H, W)`` linear at longer side ``size``, over black. Returns ``{"cams", "imgs", "tcams", "timgs",
    "cfg", "aabb", "record", "poses", "name"}``."""
    from rawfield.imageio import load_linear
    from rawfield.radiance.cameras import Camera
    from rawfield.workflows.radiance import load_scene, resolve_config

    ds = load_scene(folder, holdout=holdout, size=size)
    if ds.poses is None or ds.kind != "image":
        raise InvalidInputError("a benchmark scene needs image frames with poses", path=folder,
                                hint="give a transforms, COLMAP or LLFF scene of images")
    poses = ds.poses.normalised()
    train, held = ds.names("train"), ds.names("test")

    def spread(names: list[str], n: int | None) -> list[str]:
        if n is None or n >= len(names):
            return names
        return [names[i] for i in np.linspace(0, len(names) - 1, n).round().astype(int)]

    train, held = spread(train, views and views[0]), spread(held, views and views[1])
    cfg, aabb, record = resolve_config(ds, poses, train)

    def view(n: str):
        im = load_linear(ds.frame(n).path, background=0.0, max_size=size)
        return Camera.from_dict(poses.camera(poses.index(n), im.shape[-1], im.shape[-2])), im

    tr, te = [view(n) for n in train], [view(n) for n in held]
    return {"cams": [c for c, _ in tr], "imgs": [i for _, i in tr], "tcams": [c for c, _ in te],
            "timgs": [i for _, i in te], "cfg": cfg, "aabb": aabb, "record": record, "poses": poses,
            "name": Path(folder).name}


def scene_views(size: int, n_train: int, n_test: int, scene: Path | None = None, *, builtin: bool = False):
    """``(train_cams, train_imgs, test_cams, test_imgs, aabb, name, background)``: a scene folder of
    any posed layout of :mod:`rawfield.capture.datasets` (poses normalised, the scene box from them;
    its test split held out, else ``n_test`` views spread between ``n_train`` over the capture),
    lego by default when present (white
    background, its ±1.5 box), or (``builtin``, or without shared data) the built-in
    :class:`~rawfield.sim.scenes.Tabletop` (black surroundings).
    Images ``(3, H, W)`` linear, cameras :class:`~rawfield.radiance.cameras.Camera` without a CFA."""
    from rawfield.radiance.cameras import Camera

    folder = scene or LEGO
    if scene is not None and folder.resolve() != LEGO.resolve():  # any posed layout, normalised poses
        from rawfield.capture.datasets import load_dataset
        from rawfield.imageio import load_linear

        ds = load_dataset(folder)
        if ds.poses is None or ds.kind != "image":
            raise InvalidInputError("a benchmark scene needs image frames with poses", path=folder,
                                    hint="give a transforms, COLMAP or LLFF scene of images")
        poses = ds.poses.normalised()
        held, train = ds.names("test")[:n_test], ds.names("train")
        if not held:  # no test split: views spread over the whole capture, every k-th held out (as LLFF's 1 in 8)
            pick = np.linspace(0, len(train) - 1, min(n_train + n_test, len(train))).round().astype(int)
            train = [train[i] for i in pick]
            k = max(min(n_test, len(train) - 3), 1)
            held_idx = set(np.linspace(1, len(train) - 2, k).round().astype(int).tolist())
            held = [n for i, n in enumerate(train) if i in held_idx]
            train = [n for i, n in enumerate(train) if i not in held_idx]
        names = train[:n_train] + held

        def view(n: str):
            im = load_linear(ds.frame(n).path, background=0.0, max_size=size)  # RGBA over black, the returned bg
            return Camera.from_dict(poses.camera(poses.index(n), im.shape[-1], im.shape[-2])), im

        tr, te = [view(n) for n in names[: len(names) - len(held)]], [view(n) for n in held]
        aabb = torch.as_tensor(poses.bounds(), dtype=torch.float32)
        return ([c for c, _ in tr], [i for _, i in tr], [c for c, _ in te], [i for _, i in te], aabb, folder.name,
                0.0)
    if folder.exists() and not builtin:
        from rawfield.sim.sources import load_scene

        views = load_scene(folder, background=1.0, max_size=size, frames=n_train + n_test)
        cams = [Camera.from_dict(v.camera) for v in views]
        imgs = [v.radiance for v in views]
        n_test = min(n_test, max(len(cams) - 3, 1))
        aabb = torch.tensor([[-1.5] * 3, [1.5] * 3])
        return cams[:-n_test], imgs[:-n_test], cams[-n_test:], imgs[-n_test:], aabb, folder.name, 1.0
    from rawfield.sim.scenes import Tabletop, arc_cameras, render_truth

    sc = Tabletop()
    cams = arc_cameras(n_train + n_test, size, size * 3 // 4, arc_deg=100, cfa=None)
    test_idx = set(np.linspace(1, len(cams) - 2, n_test).round().astype(int).tolist())
    imgs = [render_truth(sc, c)[0] for c in cams]
    tr = [i for i in range(len(cams)) if i not in test_idx]
    te = sorted(test_idx)
    aabb = torch.tensor([[-1.5, -1.0, -1.5], [1.5, 0.6, 1.5]])
    return ([cams[i] for i in tr], [imgs[i] for i in tr], [cams[i] for i in te], [imgs[i] for i in te], aabb,
            "built-in tabletop", 0.0)


def train_curve(cfg, cams, imgs, aabb, test_cams, test_imgs, budgets: list[float], *, unit: str = "steps",
                log: Callable[[dict], None] | None = None, device: str | None = None, cues=None) -> list[dict]:
    """Train one field (``cfg``) to cumulative ``budgets`` — step counts (``unit="steps"``: the
    schedule is set to decay over the last one, so every row of a table gets the same steps) or
    wall-clock seconds (``unit="seconds"``); after each, the held-out 8-bit sRGB PSNR
    (:func:`rawfield.metrics.srgb8_psnr`) over ``test_cams``, steps, seconds, steps/s and render
    time per view. The last point also holds the trained ``model``. ``device``: the Trainer's (auto:
    CUDA when present); on CUDA the seconds are taken after a synchronise. ``cues``: depth cues for the
    Trainer (:class:`~rawfield.radiance.cues.DepthCues`)."""
    from rawfield.metrics import srgb8_psnr
    from rawfield.radiance import build_training, render_view

    if unit == "steps":
        cfg = cfg.replace(steps=int(budgets[-1]))
    tr = build_training(cfg, (cams, imgs), aabb, device=device, cues=cues)

    def sync() -> None:
        if tr.device.type == "cuda":
            torch.cuda.synchronize(tr.device)

    curve, spent = [], 0.0
    for b in budgets:
        sync()
        t = time.perf_counter()
        if unit == "steps":
            tr.train(int(b), progress=False)
        else:
            tr.train(seconds=b - spent, progress=False)
        sync()
        spent += time.perf_counter() - t
        t = time.perf_counter()
        scores = [srgb8_psnr(render_view(tr.model, c)["rgb"], im) for c, im in zip(test_cams, test_imgs, strict=True)]
        curve.append({"seconds": round(spent, 2), "steps": tr.step, "steps_per_s": tr.step / max(spent, 1e-9),
                      "psnr": float(np.mean(scores)), "views": len(test_cams),
                      "render_s": (time.perf_counter() - t) / len(test_cams)})
        if log:
            log(curve[-1])
    curve[-1]["model"] = tr.model
    return curve


def seconds_to(curve: list[dict], target: float) -> float | None:
    """Seconds a training curve needs to reach ``target`` dB (linear between its points; None if never)."""
    prev = {"seconds": 0.0, "psnr": -np.inf}
    for p in curve:
        if p["psnr"] >= target:
            if not np.isfinite(prev["psnr"]):
                return float(p["seconds"])
            f = (target - prev["psnr"]) / max(p["psnr"] - prev["psnr"], 1e-12)
            return float(prev["seconds"] + f * (p["seconds"] - prev["seconds"]))
        prev = p
    return None
