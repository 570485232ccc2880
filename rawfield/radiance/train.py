"""Training: rays from posed (Bayer) frames → RawNeRF loss → Adam with a log-linear learning-rate
schedule and warm-up, gradient clipping, seeding, rich progress, checkpoints and exact resume.
:meth:`Trainer.train` is the one training loop (to a step count, a wall-clock budget, or both).

A frame contributes every pixel's ray with its measured channel mask (Bayer) and its ``gain``, the
linear exposure factor relative to the reference frame (shutter × ISO gain / N²); the render is
scaled by that gain and by the learned per-exposure gains before the loss (Mildenhall 2022 §3.4).
Images are ``(C, H, W)``: ``C = 1`` for a Bayer mosaic, 3 for linear RGB; rays ``(R, 3)``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from rawfield.errors import ConfigError, InvalidInputError, unknown_method
from rawfield.metrics import psnr
from rawfield.radiance.cameras import Camera, bayer_mask, pixel_rays
from rawfield.radiance.losses import LOSSES
from rawfield.radiance.model import RadianceConfig, RadianceModel


@dataclass
class RayBatchSource:
    """All training rays: origins/dirs ``(R, 3)``, targets ``(R, 3)`` (measured channel only is
    meaningful), masks ``(R, 3)``, linear exposure ``gain (R,)`` and exposure group ``(R,)``."""

    origins: torch.Tensor
    dirs: torch.Tensor
    targets: torch.Tensor
    masks: torch.Tensor
    gain: torch.Tensor
    group: torch.Tensor

    @classmethod
    def from_frames(cls, cameras: list[Camera], images: list[torch.Tensor]) -> RayBatchSource:
        """``images[i]`` is ``(3, H, W)`` linear RGB (for a Bayer camera only the measured channel
        at each pixel counts, the others are masked) or ``(1, H, W)`` mosaic values (spread to the
        measured channel)."""
        if len(cameras) != len(images) or not cameras:
            raise InvalidInputError("need one image per camera, at least one")
        gains = sorted({c.gain for c in cameras}, reverse=True)
        parts = []
        for cam, img in zip(cameras, images, strict=True):
            if img.ndim != 3 or img.shape[0] not in (1, 3) or tuple(img.shape[1:]) != (cam.height, cam.width):
                raise InvalidInputError(f"image of shape {tuple(img.shape)} for a {cam.width}x{cam.height} camera",
                                        hint="images are (1, H, W) mosaics or (3, H, W) RGB at the camera's size")
            ys, xs = torch.meshgrid(torch.arange(cam.height), torch.arange(cam.width), indexing="ij")
            ys, xs = ys.reshape(-1), xs.reshape(-1)
            o, d = pixel_rays(cam, ys, xs)
            m = bayer_mask(cam, ys, xs)
            tgt = img.reshape(3, -1).T if img.shape[0] == 3 else img.reshape(-1, 1) * m
            n = o.shape[0]
            parts.append((o, d, tgt.float(), m, torch.full((n,), float(cam.gain)),
                          torch.full((n,), gains.index(cam.gain), dtype=torch.long)))
        return cls(*(torch.cat([p[i] for p in parts]) for i in range(6)))

    def __len__(self) -> int:
        return self.origins.shape[0]


def lr_at(step: int, cfg: RadianceConfig) -> float:
    """Log-linear decay from ``lr`` to ``lr_final`` with a linear warm-up (multinerf's schedule)."""
    t = min(step / max(cfg.steps, 1), 1.0)
    lr = math.exp(math.log(cfg.lr) * (1 - t) + math.log(cfg.lr_final) * t)
    return lr * min(1.0, (step + 1) / max(cfg.warmup, 1))


class Trainer:
    """Owns model, optimiser, RNG and step; :meth:`train` runs to ``cfg.steps`` (or ``until``),
    :meth:`save`/:meth:`load` give exact resume (model, optimiser, RNG states, step)."""

    def __init__(self, cfg: RadianceConfig, rays: RayBatchSource, aabb: torch.Tensor, *, noise=None,
                 device: str | None = None) -> None:
        if cfg.loss not in LOSSES:
            raise unknown_method("loss", cfg.loss, list(LOSSES))
        if cfg.loss == "nll" and noise is None:
            raise ConfigError("the nll loss needs the sensor noise model", hint="pass noise=NoiseModel(...)")
        self.cfg, self.rays, self.noise = cfg, rays, noise
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        torch.manual_seed(cfg.seed)
        n_groups = int(rays.group.max()) + 1
        self.model = RadianceModel(cfg, aabb, n_groups).to(self.device)
        grid = [p for f in self.model.fields() for g in f.grids() for p in g.parameters()]
        self.grid_params = grid
        ids = {id(p) for p in grid}
        rest = [p for p in self.model.parameters() if p.requires_grad and id(p) not in ids]
        groups = [{"params": rest, "lr_scale": cfg.mlp_lr_scale if grid else 1.0}]
        if grid:
            groups.append({"params": grid, "lr_scale": 1.0})
        self.opt = torch.optim.Adam(groups, lr=cfg.lr, eps=1e-15)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.step = 0
        self.samples_per_ray = float(cfg.coarse_samples + cfg.fine_samples)
        self.history: list[dict] = []

    def batch_size(self) -> int:
        """Rays this step: ``batch_rays``, fewer while the recent samples per ray would exceed
        ``target_samples`` in all (before empty space is skipped)."""
        cfg = self.cfg
        if cfg.target_samples <= 0:
            return cfg.batch_rays
        n = cfg.target_samples / max(self.samples_per_ray, 1.0)
        return int(min(max(n, cfg.batch_rays // 8), cfg.batch_rays))

    def _loss(self, pred, target, mask):
        return LOSSES[self.cfg.loss](pred, target, mask, self.noise)

    def train_step(self) -> dict:
        cfg, r, model = self.cfg, self.rays, self.model
        if model.grid is not None and self.step >= cfg.occupancy_warmup and self.step % cfg.occupancy_every == 0:
            model.grid.update(model.field, generator=self.gen)
        if cfg.shrink_step and self.step == cfg.shrink_step and model.grid is not None:
            model.shrink(opt_state=self.opt.state)
        res = model.upsample_resolution(self.step)
        if res is not None:
            for f in model.fields():
                f.upsample(res, self.opt.state)
        n = self.batch_size()
        idx = torch.randint(0, len(r), (n,), generator=self.gen)
        o, d = r.origins[idx].to(self.device), r.dirs[idx].to(self.device)
        out = self.model.render_rays(o, d, randomized=True, generator=self.gen)
        self.samples_per_ray = 0.9 * self.samples_per_ray + 0.1 * out["samples"] / n
        scale = (r.gain[idx].to(self.device)[:, None]) * self.model.gains(r.group[idx].to(self.device))
        pred = out["rgb"] * scale
        tgt, m = r.targets[idx].to(self.device), r.masks[idx].to(self.device)
        loss = self._loss(pred, tgt, m)
        if "coarse_rgb" in out:
            loss = loss + self._loss(out["coarse_rgb"] * scale, tgt, m)
        for g in self.opt.param_groups:
            g["lr"] = lr_at(self.step, cfg) * g["lr_scale"]
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
        self.opt.step()
        self.step += 1
        with torch.no_grad():
            p = psnr((pred.clamp(0, 1) * m), (tgt.clamp(0, 1) * m))
        return {"step": self.step, "loss": float(loss.detach()), "psnr": p}

    def train(self, until: int | None = None, *, seconds: float | None = None, checkpoint: Path | None = None,
              progress: bool = True) -> list[dict]:
        """Train to step ``until`` (default ``cfg.steps``), stopping early after ``seconds`` of wall
        clock when given, with a rich progress bar; checkpoints every ``cfg.checkpoint_every``
        steps and at the end. Returns the whole history."""
        end = min(until or self.cfg.steps, self.cfg.steps)
        t0, start = time.perf_counter(), self.step
        bar = None
        if progress:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            bar = Progress(TextColumn("step {task.fields[step]}/{task.fields[end]}"), BarColumn(),
                           TextColumn("loss {task.fields[loss]:.4g}  PSNR {task.fields[psnr]:.2f}  "
                                      "{task.fields[rate]:.0f} rays/s"), TimeRemainingColumn(), transient=True)
            bar.start()
            total, done = (seconds, 0.0) if seconds is not None else (end, self.step)
            task = bar.add_task("train", total=total, completed=done, step=self.step, end=end, loss=0.0, psnr=0.0,
                                rate=0.0)
        try:
            while self.step < end and (seconds is None or time.perf_counter() - t0 < seconds):
                rec = self.train_step()
                self.history.append(rec)
                if bar is not None and (self.step % 10 == 0 or self.step == end):
                    el = max(time.perf_counter() - t0, 1e-9)
                    bar.update(task, completed=el if seconds is not None else self.step, step=self.step,
                               loss=rec["loss"], psnr=rec["psnr"], rate=(self.step - start) * self.cfg.batch_rays / el)
                if checkpoint is not None and self.step % self.cfg.checkpoint_every == 0:
                    self.save(checkpoint)
        finally:
            if bar is not None:
                bar.stop()
        if checkpoint is not None:
            self.save(checkpoint)
        return self.history

    def save(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {"step": self.step, "model": self.model.state_dict(), "opt": self.opt.state_dict(),
                 "rng": self.gen.get_state(), "samples_per_ray": self.samples_per_ray,
                 "torch_rng": torch.get_rng_state(), "config": asdict(self.cfg),
                 "grid": None if self.model.grid is None else (self.model.grid.density, self.model.grid.occupied),
                 "history": self.history}
        tmp = path.with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(path)
        return path

    def load(self, path: Path) -> None:
        state = torch.load(Path(path), weights_only=False)
        self.model.load_checkpoint_state(state["model"], state.get("grid"))
        self.opt.load_state_dict(state["opt"])
        self.gen.set_state(state["rng"])
        torch.set_rng_state(state["torch_rng"])
        self.step = state["step"]
        self.samples_per_ray = state.get("samples_per_ray", self.samples_per_ray)
        self.history = state["history"]
