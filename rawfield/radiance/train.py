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
from rawfield.radiance.cameras import Camera, bayer_mask, pixel_rays
from rawfield.radiance.config import RadianceConfig, resolve_sdf_render, sized_for
from rawfield.radiance.losses import LOSSES, distortion_loss, grid_tv, nll_reference_variance, observed_psnr
from rawfield.radiance.model import RadianceModel


@dataclass
class RayBatchSource:
    """All training rays: origins/dirs ``(R, 3)``, targets ``(R, 3)`` (measured channel only is
    meaningful), masks ``(R, 3)``, linear exposure ``gain (R,)``, exposure group ``(R,)`` and
    ``noise_id (R,)``, the index of the ray's frame's noise model (:class:`Trainer` ``noise``), and
    ``image_size``, the frames' longer side in px (0: unknown), for :func:`~rawfield.radiance.model.sized_for`,
    and ``frame (R,)``, the index of the ray's frame (per-frame appearance; None: all frame 0)."""

    origins: torch.Tensor
    dirs: torch.Tensor
    targets: torch.Tensor
    masks: torch.Tensor
    gain: torch.Tensor
    group: torch.Tensor
    noise_id: torch.Tensor | None = None
    image_size: int = 0
    frame: torch.Tensor | None = None

    @classmethod
    def from_frames(cls, cameras: list[Camera], images: list[torch.Tensor],
                    noise_ids: list[int] | None = None) -> RayBatchSource:
        """``images[i]`` is ``(3, H, W)`` linear RGB (for a Bayer camera only the measured channel
        at each pixel counts, the others are masked) or ``(1, H, W)`` mosaic values (spread to the
        measured channel). ``noise_ids[i]``: frame ``i``'s noise model index (default 0)."""
        if len(cameras) != len(images) or not cameras:
            raise InvalidInputError("need one image per camera, at least one")
        gains = sorted({c.gain for c in cameras}, reverse=True)
        parts = []
        for cam, img in zip(cameras, images, strict=True):
            if img.ndim != 3 or img.shape[0] not in (1, 3) or tuple(img.shape[1:]) != (cam.height, cam.width):
                raise InvalidInputError(f"image of shape {tuple(img.shape)} for a {cam.width}x{cam.height} camera",
                                        hint="images are (1, H, W) mosaics or (3, H, W) RGB at the camera's size")
            dev = img.device
            ys, xs = torch.meshgrid(torch.arange(cam.height, device=dev), torch.arange(cam.width, device=dev),
                                    indexing="ij")
            ys, xs = ys.reshape(-1), xs.reshape(-1)
            o, d = pixel_rays(cam, ys, xs, cfa_sites=True)
            m = bayer_mask(cam, ys, xs)
            tgt = img.reshape(3, -1).T if img.shape[0] == 3 else img.reshape(-1, 1) * m
            n = o.shape[0]
            nid = 0 if noise_ids is None else int(noise_ids[len(parts)])
            parts.append((o, d, tgt.float(), m, torch.full((n,), float(cam.gain), device=dev),
                          torch.full((n,), gains.index(cam.gain), dtype=torch.long, device=dev),
                          torch.full((n,), nid, dtype=torch.long, device=dev),
                          torch.full((n,), len(parts), dtype=torch.long, device=dev)))
        cat = [torch.cat([p[i] for p in parts]) for i in range(8)]
        return cls(*cat[:7], image_size=max(max(c.width, c.height) for c in cameras), frame=cat[7])

    def __len__(self) -> int:
        return self.origins.shape[0]

    def to(self, device: torch.device | str) -> RayBatchSource:
        """The rays on ``device`` (resident there for the whole training)."""
        nid = self.noise_id if self.noise_id is not None else torch.zeros_like(self.group)
        frame = self.frame if self.frame is not None else torch.zeros_like(self.group)
        return RayBatchSource(*(t.to(device) for t in (self.origins, self.dirs, self.targets, self.masks, self.gain,
                                                        self.group, nid)), image_size=self.image_size,
                              frame=frame.to(device))


def lr_at(step: int, cfg: RadianceConfig) -> float:
    """Log-linear decay from ``lr`` to ``lr_final`` with a linear warm-up (multinerf's schedule)."""
    t = min(step / max(cfg.steps, 1), 1.0)
    lr = math.exp(math.log(cfg.lr) * (1 - t) + math.log(cfg.lr_final) * t)
    return lr * min(1.0, (step + 1) / max(cfg.warmup, 1))


def beta_cap_at(step: int, cfg: RadianceConfig, start: float = 0.05) -> float:
    """The SDF field's β cap at ``step``: ``start`` (the field's initial β) until ``cfg.beta_from`` of
    ``cfg.steps``, then geometric to ``cfg.beta_end`` at ``cfg.beta_until`` of them, then constant."""
    t0, t1 = cfg.beta_from * cfg.steps, cfg.beta_until * cfg.steps
    t = min(max(step - t0, 0.0) / max(t1 - t0, 1.0), 1.0)
    return start * (cfg.beta_end / start) ** t


def resolve_device(device: str | torch.device | None = None) -> torch.device:
    """``auto`` / None → ``cuda`` when present, else ``cpu``; ``cpu``, ``cuda``, ``cuda:N``, ``mps``
    as named (a typed error when that device is not available here)."""
    if device is None or str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise InvalidInputError(f"unknown device {device!r}", hint="use auto, cpu, cuda, cuda:N or mps") from None
    if dev.type == "cuda" and (not torch.cuda.is_available() or (dev.index or 0) >= torch.cuda.device_count()):
        raise InvalidInputError(f"device {device} is not available here", hint="use --device cpu (or auto)")
    if dev.type == "mps" and not (hasattr(torch.backends, "mps") and torch.backends.mps.is_available()):
        raise InvalidInputError("device mps is not available here", hint="use --device cpu (or auto)")
    return dev


def init_distributed(device: str | torch.device | None = None) -> tuple[int, int, torch.device]:
    """Join the process group that ``torchrun`` describes in the environment (``WORLD_SIZE`` > 1):
    NCCL with one GPU per rank (``cuda:LOCAL_RANK``) on CUDA, gloo on CPU. Returns (rank, world
    size, this rank's device); without ``torchrun`` (1, no group) just the resolved device."""
    import os

    import torch.distributed as dist

    dev = resolve_device(device)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1, dev
    if dev.type == "cuda":
        dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(dev)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return dist.get_rank(), dist.get_world_size(), dev


def amp_dtype(precision: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of :attr:`RadianceConfig.precision` on ``device`` (None: no autocast)."""
    if precision not in ("fp32", "bf16", "fp16", "auto"):
        raise unknown_method("precision", precision, ["fp32", "bf16", "fp16", "auto"])
    if precision == "auto":
        return torch.bfloat16 if device.type == "cuda" and torch.cuda.is_bf16_supported() else None
    return {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}[precision]


def _world() -> tuple[int, int]:
    """(rank, world size) of an initialised torch.distributed group, else (0, 1)."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def nll_data_scale(cfg: RadianceConfig, rays: RayBatchSource, shot: torch.Tensor, read: torch.Tensor) -> float:
    """The factor on the NLL loss (``RadianceConfig.nll_scale``): the training samples' median noise variance in
    rendered units (:func:`~rawfield.radiance.losses.nll_reference_variance`; ``shot``, ``read`` ``(K, 3)``, row k
    for ``noise_id`` k), capped at ``nll_prior_noise`` when that is set; 1 for other losses or without the scale.
    Two configs with the same factor train the same field."""
    if cfg.loss != "nll" or not cfg.nll_scale:
        return 1.0
    dev = shot.device
    scale = nll_reference_variance(rays.targets.to(dev), rays.masks.to(dev), rays.gain.to(dev), shot, read,
                                   rays.noise_id.to(dev))
    return min(scale, cfg.nll_prior_noise) if cfg.nll_prior_noise > 0 else scale


class Trainer:
    """Owns model, optimiser, RNG and step; :meth:`train` runs to ``cfg.steps`` (or ``until``),
    :meth:`save`/:meth:`load` give exact resume (model, optimiser, RNG states, step).

    Any device (``device``: :func:`resolve_device`): the model, the rays, the generator and every
    per-step tensor live there; the host reads the loss only at the logging cadence (every
    ``log_every`` steps: one transfer for the steps in between).

    Many processes (torch.distributed, e.g. ``torchrun``; gloo on CPU, NCCL on GPUs): every rank
    draws the same global batch (the same generator) and renders its slice; gradients are averaged
    with one ``all_reduce`` per step — DDP's algorithm, done on a flat buffer because the plane/line
    parameters are re-gridded during training, which DDP's registered buckets do not survive. The
    occupancy grid sees the same field and randoms on every rank, so models stay identical; 2 ranks
    × B/2 rays give the parameters of 1 rank × B rays (a test checks it). Rank 0 writes checkpoints.
    """

    def __init__(self, cfg: RadianceConfig, rays: RayBatchSource, aabb: torch.Tensor, *, noise=None,
                 device: str | torch.device | None = None, log_every: int = 10, cues=None) -> None:
        if cfg.loss not in LOSSES:
            raise unknown_method("loss", cfg.loss, list(LOSSES))
        if cfg.depth_loss not in ("termination", "inverse"):
            raise unknown_method("depth-cue loss", cfg.depth_loss, ["termination", "inverse"])
        if cfg.loss == "nll" and noise is None:
            raise ConfigError("the nll loss needs the sensor noise model", hint="pass noise=NoiseModel(...)")
        cfg = resolve_sdf_render(cfg, cues is not None and cues.metric)  # NeuS where metric cues are given
        cfg = sized_for(cfg, rays.image_size)  # samples and grid for the frames' size (fast: 100 px is its base)
        self.cfg, self.log_every = cfg, max(int(log_every), 1)
        self.device = resolve_device(device)
        self.rank, self.world = _world()
        self.rays = rays.to(self.device)
        self.cues = cues.to(self.device) if cues is not None else None  # DepthCues (rawfield.radiance.cues)
        self.noise = None  # (shot (K, 3), read (K, 3)) on the device, row k for noise_id k
        if noise is not None:
            models = list(noise) if isinstance(noise, list | tuple) else [noise]
            if int(self.rays.noise_id.max()) >= len(models):
                raise InvalidInputError(f"rays name noise model {int(self.rays.noise_id.max())}, "
                                        f"{len(models)} given", hint="give one NoiseModel per noise_id")
            self.noise = tuple(torch.tensor([getattr(m, k) for m in models], dtype=torch.float32, device=self.device)
                               for k in ("shot", "read"))
        # the NLL's weight against the regularisers (RadianceConfig.nll_scale)
        self.data_scale = nll_data_scale(cfg, self.rays, *self.noise) if self.noise is not None else 1.0
        torch.manual_seed(cfg.seed)
        n_groups = int(rays.group.max()) + 1
        with self.device:  # build on the device: no tensor of the model is ever made elsewhere
            self.model = RadianceModel(cfg, aabb.to(self.device), n_groups, int(self.rays.frame.max()) + 1)
        grid = [p for f in self.model.fields() for g in f.grids() for p in g.parameters()]
        self.grid_params = grid
        frame = [self.model.frame_log_gain] if cfg.frame_gains else []  # a gain learns at the full rate
        ids = {id(p) for p in grid + frame}
        rest = [p for p in self.model.parameters() if p.requires_grad and id(p) not in ids]
        groups = [{"params": rest, "lr_scale": cfg.mlp_lr_scale if grid else 1.0}]
        if grid:
            groups.append({"params": grid, "lr_scale": 1.0})
        if frame:
            groups.append({"params": frame, "lr_scale": 1.0})
        self.opt = torch.optim.Adam(groups, lr=cfg.lr, eps=1e-15)
        self.gen = torch.Generator(device=self.device).manual_seed(cfg.seed)
        self.amp = amp_dtype(cfg.precision, self.device)
        self.scaler = torch.amp.GradScaler(self.device.type, enabled=self.amp == torch.float16)
        self.step = 0
        self.samples_per_ray = float(cfg.coarse_samples + cfg.fine_samples)
        self.history: list[dict] = []
        self._pending: list[tuple[int, torch.Tensor, torch.Tensor]] = []

    def batch_size(self) -> int:
        """Rays this step (all ranks together): ``batch_rays``, fewer while the recent samples per
        ray would exceed ``target_samples`` in all (before empty space is skipped)."""
        cfg = self.cfg
        if cfg.target_samples <= 0:
            return cfg.batch_rays
        n = cfg.target_samples / max(self.samples_per_ray, 1.0)
        return int(min(max(n, cfg.batch_rays // 8), cfg.batch_rays))

    def _loss(self, pred, target, mask, idx):
        noise = None if self.noise is None else tuple(t[self.rays.noise_id[idx]] for t in self.noise)
        return self.data_scale * LOSSES[self.cfg.loss](pred, target, mask, noise, self.cfg)

    def _geometry_terms(self, rays: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        """Surface fields: the eikonal regulariser on uniform points of the box, and the depth-cue
        loss on a batch of cue rays (:mod:`rawfield.radiance.cues`); 0 for the others."""
        cfg, model = self.cfg, self.model
        total = torch.zeros((), device=self.device)
        if cfg.eikonal_weight > 0 and hasattr(model.field, "eikonal"):
            # half uniform in the box, half along this batch's rays (where the surface is being shaped)
            lo, hi = model.aabb[0], model.aabb[1]
            k = cfg.eikonal_points // 2
            u = torch.rand((k, 3), generator=self.gen, device=self.device)
            pts = [lo + u * (hi - lo)]
            if rays is not None:
                o, d = rays
                j = torch.randint(0, o.shape[0], (k,), generator=self.gen, device=self.device)
                near, far = model.near_far(o[j], d[j])
                t = near + (far - near) * torch.rand((k,), generator=self.gen, device=self.device)
                pts.append(o[j] + d[j] * t[:, None])
            total = total + cfg.eikonal_weight * model.field.eikonal(torch.cat(pts))
        c = self.cues
        point_term = c is not None and c.metric and hasattr(model.field, "sdf")
        if c is not None and (cfg.point_weight if point_term else cfg.depth_weight) > 0:
            ci = torch.randint(0, len(c), (cfg.depth_batch,), generator=self.gen, device=self.device)
            if point_term:
                # metric cues are points on the surface: |sdf| there (Geo-NeuS, Fu et al. 2022), unbiased at any
                # β — the rendered depth of a soft surface lies ~β before its zero level
                p = c.origins[ci] + c.dirs[ci] * c.depth[ci, None]
                w = c.weight[ci]
                total = total + cfg.point_weight * (w * model.field.sdf(p).abs()).sum() / w.sum().clamp_min(1e-12)
            else:
                o, d = c.origins[ci], c.dirs[ci]
                out = model.render_rays(o, d, randomized=True, generator=self.gen)
                term = c.loss(out["depth"].float(), ci)
                if c.metric and cfg.depth_loss == "termination":  # and where each ray ends (RadianceConfig.depth_loss)
                    s_cue = model.ray_s(c.depth[ci, None], o, d)[:, 0]
                    term = term + c.termination_loss(out["weights"].float(), model.ray_s(out["t"], o, d), s_cue, ci)
                total = total + cfg.depth_weight * term
        return total

    def tv_term(self) -> torch.Tensor:
        """TensoRF's total variation of the factor grids (:func:`grid_tv`): the density grids' at 1, the
        appearance grids' at ``tv_appearance_ratio`` (fields with plane/line grids; 0 for the others)."""
        total = torch.zeros((), device=self.device)
        for f in self.model.fields():
            for k, g in enumerate(f.grids()):
                if hasattr(g, "planes"):
                    total = total + (1.0 if k == 0 else self.cfg.tv_appearance_ratio) * grid_tv(g.planes, g.lines)
        return total

    def _all_reduce_grads(self, samples: int) -> int:
        """Average gradients over ranks (one flat ``all_reduce``); returns the global sample count."""
        import torch.distributed as dist

        params = [p for p in self.model.parameters() if p.requires_grad]
        grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
        flat = torch.cat([g.reshape(-1) for g in grads] + [torch.tensor([float(samples)], device=self.device)])
        dist.all_reduce(flat)
        out, i = flat[:-1] / self.world, 0
        for p, g in zip(params, grads, strict=True):
            p.grad = out[i : i + g.numel()].view_as(g).clone()
            i += g.numel()
        return int(flat[-1].item())

    def train_step(self) -> dict:
        """One optimisation step; returns ``{"step", "loss", "psnr"}`` as device tensors (0-dim),
        read by the host only at the logging cadence."""
        cfg, r, model = self.cfg, self.rays, self.model
        if model.grid is not None and self.step >= cfg.occupancy_warmup and self.step % cfg.occupancy_every == 0:
            model.grid.update(model.field, generator=self.gen)
        if cfg.shrink_step and self.step == cfg.shrink_step and model.grid is not None:
            model.shrink(opt_state=self.opt.state)
        res = model.upsample_resolution(self.step, cfg.steps)
        if res is not None:
            for f in model.fields():
                f.upsample(res, self.opt.state)
        if cfg.beta_end > 0:  # SDF sharpness schedule (RadianceConfig.beta_end); the cap only falls
            for f in model.fields():
                if hasattr(f, "beta_cap"):
                    f.beta_cap.clamp_(max=beta_cap_at(self.step, cfg, f.beta_start))
        n = self.batch_size()
        idx = torch.randint(0, len(r), (n,), generator=self.gen, device=self.device)
        jitter = torch.rand((n, cfg.coarse_samples + 1), generator=self.gen, device=self.device)
        if self.world > 1:  # the same global batch on every rank: each renders its slice
            lo, hi = self.rank * n // self.world, (self.rank + 1) * n // self.world
            idx, jitter = idx[lo:hi], jitter[lo:hi]
        with torch.autocast(self.device.type, dtype=self.amp or torch.float32, enabled=self.amp is not None):
            out = model.render_rays(r.origins[idx], r.dirs[idx], randomized=True, generator=self.gen, jitter=jitter)
        out = {k: v.float() if torch.is_tensor(v) and v.is_floating_point() else v for k, v in out.items()}
        scale = r.gain[idx][:, None] * model.gains(r.group[idx])
        if cfg.frame_gains:
            scale = scale * model.frame_gains(r.frame[idx])
        pred = out["rgb"] * scale
        tgt, m = r.targets[idx], r.masks[idx]
        loss = self._loss(pred, tgt, m, idx)
        if "coarse_rgb" in out and cfg.coarse_loss:
            loss = loss + self._loss(out["coarse_rgb"] * scale, tgt, m, idx)
        loss = loss + self._geometry_terms((r.origins[idx], r.dirs[idx]))
        if cfg.distortion_weight > 0:
            s = model.ray_s(out["t"], r.origins[idx], r.dirs[idx])
            loss = loss + cfg.distortion_weight * distortion_loss(out["weights"], s)
        if cfg.tv_weight > 0:
            loss = loss + cfg.tv_weight * self.tv_term()
        for g in self.opt.param_groups:
            g["lr"] = lr_at(self.step, cfg) * g["lr_scale"]
        self.opt.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()  # the scaler is a no-op unless fp16
        samples = out["samples"] if self.world == 1 else self._all_reduce_grads(out["samples"])
        self.samples_per_ray = 0.9 * self.samples_per_ray + 0.1 * samples / n
        self.scaler.unscale_(self.opt)
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        self.scaler.step(self.opt)
        self.scaler.update()
        self.step += 1
        with torch.no_grad():
            p = observed_psnr(pred, tgt, m)
        return {"step": self.step, "loss": loss.detach(), "psnr": p}

    def _flush(self) -> None:
        """Move the pending per-step records to :attr:`history` (one host transfer)."""
        if not self._pending:
            return
        vals = torch.stack([torch.stack([lo, ps]) for _, lo, ps in self._pending]).float().cpu().tolist()
        self.history += [{"step": s, "loss": v[0], "psnr": v[1]} for (s, _, _), v in zip(self._pending, vals,
                                                                                          strict=True)]
        self._pending = []

    def train(self, until: int | None = None, *, seconds: float | None = None, checkpoint: Path | None = None,
              progress: bool = True, fit_steps: bool = False) -> list[dict]:
        """Train to step ``until`` (default ``cfg.steps``), stopping early after ``seconds`` of wall
        clock when given (all ranks stop together), with a rich progress bar on rank 0;
        checkpoints every ``cfg.checkpoint_every`` steps and at the end. ``fit_steps`` (with ``seconds``):
        the budget sets the steps — at every tenth of it ``cfg.steps`` becomes the steps done plus the rate
        since the last tenth × the seconds left, so the learning-rate schedule ends with the budget; the
        config then records the steps reached. Returns the whole history (``{"step", "loss", "psnr"}`` per
        step, floats)."""
        # (one process: under torch.distributed the ranks' clocks could fit different step counts)
        fit = fit_steps and seconds is not None and seconds > 0 and self.world == 1
        end = min(until or self.cfg.steps, self.cfg.steps)
        if fit:  # no decay until the first tenth of the budget has measured the rate
            end = 10**9 if until is None else until
            self.cfg = self.cfg.replace(steps=end)
        t0, start = time.perf_counter(), self.step
        mark, mark_t, mark_step = 1, 0.0, self.step
        bar = None
        if progress and self.rank == 0:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            bar = Progress(TextColumn("step {task.fields[step]}/{task.fields[end]}"), BarColumn(),
                           TextColumn("loss {task.fields[loss]:.4g}  PSNR {task.fields[psnr]:.2f}  "
                                      "{task.fields[rate]:.0f} steps/s"), TimeRemainingColumn(), transient=True)
            bar.start()
            total, done = (seconds, 0.0) if seconds is not None else (end, self.step)
            task = bar.add_task("train", total=total, completed=done, step=self.step, end=end if not fit else "?",
                                loss=0.0, psnr=0.0, rate=0.0)
        try:
            while self.step < end and not self._out_of_time(t0, seconds):
                rec = self.train_step()
                self._pending.append((rec["step"], rec["loss"], rec["psnr"]))
                if fit:
                    el = time.perf_counter() - t0
                    if el >= mark * seconds / 10 and mark < 10:
                        rate = (self.step - mark_step) / max(el - mark_t, 1e-9)
                        end = max(self.step + 1, int(self.step + rate * (seconds - el)))
                        self.cfg = self.cfg.replace(steps=end)
                        mark, mark_t, mark_step = int(el * 10 / seconds) + 1, el, self.step
                if self.step % self.log_every == 0 or self.step == end:
                    self._flush()
                    if bar is not None:
                        el = max(time.perf_counter() - t0, 1e-9)
                        last = self.history[-1]
                        bar.update(task, completed=el if seconds is not None else self.step, step=self.step,
                                   end=end if not fit or mark > 1 else "?", loss=last["loss"], psnr=last["psnr"],
                                   rate=(self.step - start) / el)
                if checkpoint is not None and self.step % self.cfg.checkpoint_every == 0:
                    self.save(checkpoint)
        finally:
            self._flush()
            if bar is not None:
                bar.stop()
        if fit:
            self.cfg = self.cfg.replace(steps=self.step)
        if checkpoint is not None:
            self.save(checkpoint)
        return self.history

    def _out_of_time(self, t0: float, seconds: float | None) -> bool:
        """The wall-clock budget is spent (decided on rank 0 and shared, so every rank stops at the
        same step)."""
        if seconds is None:
            return False
        over = time.perf_counter() - t0 >= seconds
        if self.world == 1:
            return over
        import torch.distributed as dist

        flag = torch.tensor([1.0 if over else 0.0], device=self.device)
        dist.broadcast(flag, 0)
        return bool(flag.item())

    def save(self, path: Path) -> Path:
        """Write the checkpoint (rank 0 only under torch.distributed; the others wait for it)."""
        path = Path(path)
        if self.rank == 0:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._flush()
            state = {"step": self.step, "model": self.model.state_dict(), "opt": self.opt.state_dict(),
                     "rng": self.gen.get_state(), "samples_per_ray": self.samples_per_ray,
                     "torch_rng": torch.get_rng_state(), "config": asdict(self.cfg), "history": self.history,
                     "scaler": self.scaler.state_dict()}
            tmp = path.with_suffix(".tmp")
            torch.save(state, tmp)
            tmp.replace(path)
        if self.world > 1:
            import torch.distributed as dist

            dist.barrier()
        return path

    def load(self, path: Path) -> None:
        """Restore a checkpoint onto this trainer's device (``map_location``)."""
        state = torch.load(Path(path), weights_only=False, map_location=self.device)
        self.model.load_checkpoint_state(state["model"], state.get("grid"))
        self.opt.load_state_dict(state["opt"])
        try:
            self.gen.set_state(state["rng"].cpu())
        except RuntimeError:  # a checkpoint of another device type: its generator state does not fit this one
            self.gen.manual_seed(self.cfg.seed + int(state["step"]))
        torch.set_rng_state(state["torch_rng"].cpu())
        self.step = state["step"]
        self.samples_per_ray = state.get("samples_per_ray", self.samples_per_ray)
        self.history = state["history"]
        if state.get("scaler") and self.scaler.is_enabled():
            self.scaler.load_state_dict(state["scaler"])
