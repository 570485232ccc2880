"""``rawfield eval RUN``: score a trained run on its held-out views (nerfstudio's ``ns-eval``).

For each held-out frame (``run.json``'s ``test_frames``) and a few training frames (so the gap between
them, overfitting, shows): the render at the training size, in linear sRGB, against the frame itself —

- ``psnr``: PSNR of the 8-bit sRGB images (:func:`rawfield.metrics.srgb8_psnr`: what NeRF papers report on
  LLFF and Blender scenes);
- ``psnr_affine``: the same after multinerf's per-channel affine fit of the render on the truth
  (:func:`rawfield.metrics.align_affine`: the protocol for raw and dark inputs, where a global gain and
  offset are not the field's to know);
- ``ssim``: SSIM of the 8-bit sRGB images (:func:`rawfield.metrics.ssim`, kornia).

Truth: image runs score against the held-out images (linear sRGB, area-resized to the training size as
training read them); raw runs against their held-out frames developed through the run's own colour
pipeline (Menon 2007 demosaic, the run's white balance and camera→sRGB matrix), scaled to the reference
exposure. Writes ``RUN/eval/eval.json`` and ``RUN/eval/<frame>.png`` (render | truth | 4× absolute error).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch


def _truth(ds, name: str, info: dict, size: tuple[int, int]) -> torch.Tensor:
    """Frame ``name`` of the dataset as linear sRGB ``(3, H, W)`` at the training ``size`` (W, H)."""
    import torch.nn.functional as F

    from rawfield.workflows.radiance import to_display

    frame = ds.frame(name)
    if frame.kind == "image":
        from rawfield.imageio import load_linear

        x = load_linear(frame.path, background=0.0, max_size=info.get("size"))
    else:
        from rawfield.capture import read_raw
        from rawfield.isp import demosaic

        raw = read_raw(frame.path)
        mosaic = raw.normalised()
        rgb = demosaic(torch.as_tensor(mosaic)[None].float(), raw.cfa, method="menon2007")[0] if raw.cfa else \
            torch.as_tensor(mosaic).float()
        gain = 1.0
        if frame.exposure and info.get("gains"):
            ref = max(ds.frame(n).exposure or 0 for n in info["frames"])
            gain = frame.exposure / ref if ref else 1.0
        x = to_display(rgb / gain, info["colour"], linear=True)
    if tuple(x.shape[-2:]) != (size[1], size[0]):
        x = F.interpolate(x[None], size=(size[1], size[0]), mode="area")[0]
    return x.clamp_min(0)


def _score(pred: torch.Tensor, truth: torch.Tensor) -> dict:
    from rawfield.metrics import affine_srgb8_psnr, quantise_srgb8, srgb8_psnr, ssim

    return {"psnr": srgb8_psnr(pred, truth), "psnr_affine": affine_srgb8_psnr(pred, truth),
            "ssim": ssim(quantise_srgb8(pred), quantise_srgb8(truth))}


def evaluate(run_dir: str | Path, *, train_views: int = 4, images: bool = True, device: str | None = None,
             progress=None) -> dict:
    """Score the run in ``run_dir`` on its held-out frames and on ``train_views`` training frames spread over
    the capture (module doc). Returns (and writes to ``RUN/eval/eval.json``) ``{"test": {"views": [...],
    "mean": {...}}, "train": {...}, "gap_db", ...}``.

    Raises:
        InvalidInputError: not a trained run folder, or a run with no held-out frames (train with
            ``--holdout K``).
    """
    from rawfield.capture.poses import Poses
    from rawfield.errors import InvalidInputError
    from rawfield.imageio import write_image
    from rawfield.metrics import quantise_srgb8
    from rawfield.radiance.views import render_view
    from rawfield.workflows.radiance import Run, load_model, load_scene, to_display

    run = Run(run_dir)
    info = run.info()
    test = list(info.get("test_frames") or [])
    if not test:
        raise InvalidInputError("the run has no held-out frames to score", path=run.root,
                                hint="train with --holdout K (every K-th frame held out; LLFF's 8)")
    model, cams, _ = load_model(run, device)
    poses = Poses.load(run.poses_path)
    ds = load_scene(info["input"], layout=info.get("layout"), holdout=info.get("holdout", 0), size=info.get("size"))
    train = [n for n in info["frames"] if n in poses.names]
    pick = sorted(set(np.linspace(0, len(train) - 1, min(train_views, len(train))).round().astype(int).tolist()))
    image_run = ds.kind == "image"
    out_dir = run.root / "eval"
    out_dir.mkdir(parents=True, exist_ok=True)
    result: dict = {"run": str(run.root), "created": time.strftime("%Y-%m-%d %H:%M:%S"),
                    "protocol": "8-bit sRGB PSNR; affine-aligned PSNR (multinerf); SSIM (kornia), training size"}
    for split, names in (("test", [n for n in test if n in poses.names]), ("train", [train[i] for i in pick])):
        views = []
        for n in names:
            cam = cams[poses.index(n)]
            t0 = time.perf_counter()
            with torch.no_grad():
                raw_rgb = render_view(model, cam)["rgb"].cpu()
            pred = raw_rgb if image_run else to_display(raw_rgb, info["colour"], linear=True)
            truth = _truth(ds, n, info, (cam.width, cam.height))
            views.append({"frame": n, **_score(pred.clamp_min(0), truth), "render_s": time.perf_counter() - t0})
            if progress:
                progress(f"{split} {n}: {views[-1]['psnr']:.2f} dB")
            if images:
                a, b = quantise_srgb8(pred.clamp_min(0)), quantise_srgb8(truth)
                panel = torch.cat([a, b, ((a - b).abs() * 4).clamp(0, 1)], -1)
                write_image(out_dir / f"{split}_{n}.png",
                            (panel.permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8))
        mean = {k: float(np.mean([v[k] for v in views])) for k in ("psnr", "psnr_affine", "ssim")} if views else {}
        result[split] = {"views": views, "mean": mean}
    if result["test"]["mean"] and result["train"]["mean"]:
        result["gap_db"] = result["train"]["mean"]["psnr"] - result["test"]["mean"]["psnr"]
    import json

    from rawfield._fs import atomic_path

    with atomic_path(out_dir / "eval.json", ".json") as tmp:
        Path(tmp).write_text(json.dumps(result, indent=2))
    return result
