"""Radiance sections: PSNR against training seconds per field and sampler configuration, render
time per frame, refocus quality and time against lens samples; Fourier features on a 2D image
(Tancik et al. 2020: no encoding, positional encoding, random Fourier features at several σ)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from rawfield.bench.data import KODAK, scene_preset, scene_views, seconds_to, train_curve
from rawfield.bench.report import Section, Table, plot_lines
from rawfield.metrics import psnr, srgb8_psnr


def radiance_section(out: Path, quick: bool, scene: Path | None = None) -> Section:
    from rawfield.radiance import get_preset, render_view
    from rawfield.radiance.views import autofocus

    size = 32 if quick else 100
    cams, imgs, tcams, timgs, aabb, name, bg = scene_views(size, 20 if quick else 90, 2 if quick else 10, scene)
    budgets = [20, 40] if quick else [250, 500, 1000, 2000, 4000]  # steps: the same budget for every row
    sec = Section("radiance", f"Radiance fields on {name} at {size} px: PSNR against training steps and time")
    base = {"loss": "l2", "background": bg}
    mlp = "paper MLP (256 rays × 64+64 samples, transparent start)"
    configs = {
        "fast (planes + occupancy grid)": get_preset("fast").replace(**base),
        "fast, no occupancy grid": get_preset("fast").replace(**base, occupancy=False),
        "fast + importance pass": get_preset("fast").replace(**base, fine_samples=32),
        "hash grid + occupancy grid": get_preset("fast").replace(**base, field="hash"),
        # the baseline set up to train: a per-step cost it can afford, the grids' nearly transparent start
        mlp: get_preset("paper").replace(**base, batch_rays=256, coarse_samples=64, fine_samples=64,
                                         density_shift=-5.0),
    }
    if scene_preset(scene) == "unbounded":  # a real capture: the preset for it beside the bounded one
        configs["unbounded (planes + scene contraction)"] = get_preset("unbounded").replace(**base)
    if quick:
        configs.pop("fast + importance pass")
    curves, models = {}, {}
    for label, cfg in configs.items():
        c = train_curve(cfg, cams, imgs, aabb, tcams, timgs, budgets)
        models[label] = c[-1].pop("model")
        curves[label] = c
    sec.tables.append(Table(f"Held-out PSNR (sRGB 8-bit, the same {len(tcams)} views for every row) after equal step "
                            "budgets (learning rate decaying over the last); seconds and steps/s in brackets",
                            ["configuration"] + [f"{b} steps" for b in budgets] + ["render s/frame"],
                            [[k] + [f"{p['psnr']:.2f} ({p['seconds']:.0f} s, {p['steps_per_s']:.1f}/s)" for p in c]
                             + [c[-1]["render_s"]] for k, c in curves.items()]))
    sec.plots.append(plot_lines(out / "radiance_psnr_time.png",
                                {k: ([p["seconds"] for p in c], [p["psnr"] for p in c]) for k, c in curves.items()},
                                title=f"{name} {size}px: held-out PSNR", xlabel="training seconds",
                                ylabel="PSNR (dB)", logx=True))
    sec.plots.append(plot_lines(out / "radiance_psnr_steps.png",
                                {k: ([p["steps"] for p in c], [p["psnr"] for p in c]) for k, c in curves.items()},
                                title=f"{name} {size}px: held-out PSNR", xlabel="training steps",
                                ylabel="PSNR (dB)", logx=True))
    fast, base_curve = curves["fast (planes + occupancy grid)"], curves[mlp]
    target = max(p["psnr"] for p in base_curve)
    t_fast, t_mlp = seconds_to(fast, target), seconds_to(base_curve, target)
    sec.notes.append(f"the MLP's best held-out PSNR is {target:.2f} dB, reached after {t_mlp:.0f} s on its own curve; "
                     + (f"the fast field reaches it after {t_fast:.1f} s ({t_mlp / t_fast:.0f}× sooner)"
                        if t_fast else "the fast field does not reach it within its budget"))

    # refocus: quality and time against lens samples, against a many-sample reference
    model, cam = models["fast (planes + occupancy grid)"], tcams[0]
    depth = render_view(model, cam)["depth"]
    focus = autofocus(depth, cam, (cam.width // 2, cam.height // 2))
    radius = 0.05 * float(np.linalg.norm(cam.c2w[:, 3]))
    ref = render_view(model, cam, aperture_radius=radius, focus_distance=focus, lens_samples=64 if quick else 256,
                      seed=99)["rgb"]
    rows, xs, ys = [], [], []
    for n in (1, 2, 4, 8) if quick else (1, 2, 4, 8, 16, 32, 64):
        t = time.perf_counter()
        img = render_view(model, cam, aperture_radius=radius, focus_distance=focus, lens_samples=n)["rgb"]
        dt = time.perf_counter() - t
        p = srgb8_psnr(img, ref)
        rows.append([n, p, dt])
        xs.append(n)
        ys.append(p)
    sec.tables.append(Table(f"Refocus (thin lens, aperture radius {radius:.3g}, autofocus at the centre): PSNR "
                            f"against a {64 if quick else 256}-sample render, and render time",
                            ["lens samples", "PSNR dB", "seconds"], rows))
    sec.plots.append(plot_lines(out / "refocus_samples.png", {"refocus": (xs, ys)}, title="Refocus quality",
                                xlabel="lens samples per pixel", ylabel="PSNR vs reference (dB)", logx=True))
    sec.data = {"curves": curves, "refocus": rows, "scene": name, "size": size}
    return sec


def fourier_section(out: Path, quick: bool) -> Section:
    """Regress an image ``f(x, y) → RGB`` with a 4-layer ReLU MLP (Tancik 2020, Fig. 2): trained on
    every other pixel, scored on the others, so σ too small under-fits and too large over-fits."""
    from rawfield.radiance.encodings import FourierFeatures, PositionalEncoding

    sec = Section("fourier", "Fourier features: 2D image regression against the bandwidth σ")
    img = _fourier_image(64 if quick else 128)
    width = 128
    h, w = img.shape[:2]
    ys, xs = torch.meshgrid(torch.linspace(0, 1, h), torch.linspace(0, 1, w), indexing="ij")
    coords = torch.stack([xs, ys], -1)
    train_m = torch.zeros(h, w, dtype=torch.bool)
    train_m[::2, ::2] = True
    steps = 100 if quick else 1000
    encs = {"none": None, "positional (L=8)": PositionalEncoding(2, 8)}
    for s in (1.0, 10.0, 100.0) if quick else (1.0, 3.0, 10.0, 30.0, 100.0):
        encs[f"Fourier σ={s:g}"] = FourierFeatures(2, 256, s)
    rows, sig_x, sig_tr, sig_te = [], [], [], []
    for label, enc in encs.items():
        torch.manual_seed(0)
        dim = 2 if enc is None else enc(coords[:1, :1].reshape(-1, 2)).shape[-1]
        mlp = torch.nn.Sequential(torch.nn.Linear(dim, width), torch.nn.ReLU(), torch.nn.Linear(width, width),
                                  torch.nn.ReLU(), torch.nn.Linear(width, width), torch.nn.ReLU(),
                                  torch.nn.Linear(width, 3))
        feats = coords.reshape(-1, 2) if enc is None else enc(coords.reshape(-1, 2)).detach()
        opt = torch.optim.Adam(mlp.parameters(), 1e-3)
        m = train_m.reshape(-1)
        t = time.perf_counter()
        for _ in range(steps):
            loss = ((torch.sigmoid(mlp(feats[m])) - img.reshape(-1, 3)[m]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        dt = time.perf_counter() - t
        with torch.no_grad():
            pred = torch.sigmoid(mlp(feats))
        tr = float(psnr(pred[m], img.reshape(-1, 3)[m]))
        te = float(psnr(pred[~m], img.reshape(-1, 3)[~m]))
        rows.append([label, tr, te, dt])
        if label.startswith("Fourier"):
            sig_x.append(float(label.split("=")[1]))
            sig_tr.append(tr)
            sig_te.append(te)
    sec.tables.append(Table(f"{h}×{w} image, 4-layer {width}-wide MLP, {steps} Adam steps (lr 1e-3) on 1/4 "
                            "of the pixels (every other row and column), scored on the other 3/4",
                            ["encoding", "train PSNR dB", "held-out PSNR dB", "seconds"], rows))
    sec.plots.append(plot_lines(out / "fourier_sigma.png", {"train pixels": (sig_x, sig_tr),
                                                            "held-out pixels": (sig_x, sig_te)},
                                title="Random Fourier features", xlabel="σ", ylabel="PSNR (dB)", logx=True))
    best = sig_x[int(np.argmax(sig_te))]
    sec.notes.append(f"held-out PSNR peaks at σ = {best:g}: smaller σ under-fits (blurry), larger σ over-fits "
                     "(train PSNR keeps rising while held-out falls)")
    sec.data = {"rows": rows}
    return sec


def _fourier_image(size: int) -> torch.Tensor:
    kodak = KODAK / "kodim19.png"
    if kodak.is_file():
        from rawfield.imageio import read_image

        a = read_image(kodak)[0][..., :3].astype(np.float32) / 255
        y0, x0 = (a.shape[0] - size) // 2, (a.shape[1] - size) // 2
        return torch.from_numpy(np.ascontiguousarray(a[y0 : y0 + size, x0 : x0 + size]))
    from rawfield.isp.encode import encode
    from rawfield.sim.charts import reference_chart

    return encode(reference_chart(size, size), "srgb").clamp(0, 1).permute(1, 2, 0).contiguous()
