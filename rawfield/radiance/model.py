"""Configs, the model (field + sampler + exposure gains), and ray rendering.

Presets (:data:`PRESETS`): ``paper`` — the paper's MLP with 64 coarse + 128 fine samples
(hierarchical, two fields as in NeRF); ``fast`` — the ``planes`` field (TensoRF plane/line grids,
Chen et al. 2022) with one pass of 64 stratified samples, an occupancy grid (instant-ngp, Müller et
al. 2022) that skips empty space after a short warm-up, the box shrunk to the occupied cells at
step 300 (TensoRF), colour evaluated only where density is, and small batches while the field is
still fog; ``sdf`` — the ``sdf`` field (a signed distance field with VolSDF density, for surfaces
and mesh export) with 96 samples and the eikonal regulariser, no occupancy skipping or box shrinking,
and a lower learning rate (3e-3: at 1e-2 the surface drifts outward over 1000 steps, measured).
Measured accuracy against time: ``benchmarks/results/``.

Rays: origins and unit directions ``(R, 3)``; ``t`` interval endpoints ``(R, N+1)`` (see
:mod:`.volrend`). Exposure: the model renders radiance at the reference exposure; a frame's
linear ``gain`` (its relative exposure) and the learned per-exposure ``gains`` scale it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import nn

from rawfield.errors import unknown_method
from rawfield.radiance.fields import RadianceField, make_field
from rawfield.radiance.samplers import OccupancyGrid, sample_pdf, stratified
from rawfield.radiance.volrend import compute_weights, volume_render


@dataclass
class RadianceConfig:
    """Everything that defines a model and its training; a docstring per field."""

    field: str = "planes"
    """A name of :data:`rawfield.radiance.fields.FIELDS`: ``planes`` (plane/line grids + tiny MLPs),
    ``hash`` (hash grid + tiny MLP), ``mlp`` (the paper's) or ``sdf`` (a signed distance field)."""
    coarse_samples: int = 64
    """Stratified samples per ray."""
    fine_samples: int = 0
    """Importance samples per ray drawn from the coarse weights (0: single pass)."""
    separate_coarse: bool = False
    """A second, separate field for the coarse pass (the paper's two-network setup)."""
    occupancy: bool = True
    """Empty-space skipping with an occupancy grid (updated every ``occupancy_every`` steps)."""
    occupancy_every: int = 16
    occupancy_resolution: int = 64
    occupancy_threshold: float = 0.5
    """A cell is occupied where its (decaying max) density exceeds this, or the mean (nerfacc)."""
    occupancy_warmup: int = 32
    """Steps before the first occupancy update: no skipping while the field is still fog."""
    shrink_step: int = 300
    """Step at which the field's box shrinks to the occupied cells (TensoRF; 0: never)."""
    grid_resolution: int = 96
    """Plane/line (or hash) grid resolution (the final one when upsampling)."""
    grid_start: int = 0
    """Initial plane/line resolution, raised geometrically to ``grid_resolution`` at
    ``upsample_steps`` (TensoRF's coarse-to-fine; 0: start at ``grid_resolution``)."""
    upsample_steps: tuple[int, ...] = ()
    components: int = 12
    """Appearance plane/line components (per axis pair)."""
    density_components: int = 12
    hidden: int = 64
    """Width of the fast field's MLPs."""
    density_shift: float | None = None
    """Density pre-activation shift ``softplus(x + shift)``; None: the field's own (−1 for the MLP as
    in multinerf, −5 for the grid fields: a nearly transparent start)."""
    colour_threshold: float = 0.0
    """Fast field: colour is evaluated only for samples whose weight exceeds this (TensoRF's
    appearance mask; 0: every sample with density)."""
    steps: int = 2000
    batch_rays: int = 1024
    target_samples: int = 16384
    """If > 0, fewer rays (down to ``batch_rays`` / 8) while more than this many samples per step
    would reach the field: cheap steps while the field is still fog (cf. instant-ngp's batch sizing)."""
    lr: float = 1e-2
    lr_final: float = 5e-4
    mlp_lr_scale: float = 0.1
    """Learning rate of the MLPs relative to the grid features (TensoRF: 1e-3 vs 2e-2)."""
    warmup: int = 50
    grad_clip: float = 1.0
    loss: str = "rawnerf"
    """``rawnerf`` (weighted L2), ``nll`` (our noise-aware likelihood) or ``l2``."""
    learn_exposure: bool = True
    """Learned per-exposure, per-channel gains (fixed at 1 for the reference exposure)."""
    seed: int = 0
    checkpoint_every: int = 500
    background: float = 0.0
    eikonal_weight: float = 1.0
    """SDF fields: weight of the eikonal regulariser ``(‖∇sdf‖ − 1)²`` on ``eikonal_points`` points
    per step, half uniform in the box, half along the batch's rays (Gropp et al. 2020). MonoSDF uses
    0.1 over 200k steps; at our budgets of hundreds to thousands of steps 0.1 leaves a fog shell
    of near-constant small distance outside the surface (measured on the spheres scene), 1.0 does not."""
    eikonal_points: int = 1024
    beta_end: float = 0.005
    """SDF fields: the Laplace scale β (world units) is capped by a schedule falling geometrically from the
    field's start (0.05) to ``beta_end`` over the first 80% of the steps (0: no cap, β learned alone); the
    cap only falls (a run resumed for more steps keeps its sharpness). β is the smaller of the learned
    value and the cap — and since the learned value does not fall, β follows the cap.
    Learned alone, β does not fall: on the spheres scene under RawNeRF's relative loss it settled at
    0.05–0.06 (learned even 10× faster), and the zero level sat ~β inside the true surface (radius 0.41–0.45
    for 0.5), half the opacity being reached before it; annealing sharpness is also what NeuS-style
    trainers do. Measured (``rawfield bench surface --full``): Chamfer 20.6 → 14.3% of the radius after
    1000 steps (median vertex error 19.7 → 5.3%)."""
    depth_weight: float = 0.1
    """Weight of the depth-cue loss (MonoSDF's scale-and-shift-invariant depth term) when the trainer
    is given cues (:class:`rawfield.radiance.cues.DepthCues`)."""
    depth_batch: int = 256
    """Cue rays per step."""
    precision: str = "fp32"
    """Autocast of the field queries: ``fp32`` (off), ``bf16``, ``fp16`` (with a gradient scaler), or
    ``auto`` (bf16 on a CUDA device that supports it, fp32 elsewhere: on CPU it does not pay).
    Compositing, losses and optimiser state stay float32."""

    @classmethod
    def from_saved(cls, d: dict) -> RadianceConfig:
        """The config a run saved (JSON lists back to tuples); settings added since take the value that
        reproduces how that run was trained (:data:`SAVED_BEFORE`)."""
        return cls(**{**SAVED_BEFORE, **{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}})

    def replace(self, **kw) -> RadianceConfig:
        valid = {f.name for f in dataclasses.fields(self)}
        bad = set(kw) - valid
        if bad:
            from rawfield.errors import ConfigError

            raise ConfigError(f"unknown setting(s) {', '.join(sorted(bad))}", hint=f"valid: {', '.join(sorted(valid))}")
        return dataclasses.replace(self, **kw)


SAVED_BEFORE = {"beta_end": 0.0}
"""Settings a run saved before they existed is read with: the behaviour it was trained with (no β cap)."""

PRESETS = {
    "fast": RadianceConfig(),
    "sdf": RadianceConfig(field="sdf", occupancy=False, shrink_step=0, coarse_samples=96, target_samples=0, lr=3e-3,
                          lr_final=1.5e-4),
    "paper": RadianceConfig(field="mlp", coarse_samples=64, fine_samples=128, separate_coarse=True, occupancy=False,
                            lr=5e-4, lr_final=5e-5, warmup=100, batch_rays=1024, target_samples=0),
}


def get_preset(name: str) -> RadianceConfig:
    if name not in PRESETS:
        raise unknown_method("radiance preset", name, list(PRESETS))
    return dataclasses.replace(PRESETS[name])


def field_for(cfg: RadianceConfig, aabb: torch.Tensor) -> RadianceField:
    """The field a config names, with its grid settings."""
    res = cfg.grid_resolution
    if cfg.grid_start and cfg.field in ("planes", "fast"):
        res = min(cfg.grid_start, res)
    extra = {} if cfg.density_shift is None else {"density_shift": cfg.density_shift}
    return make_field(cfg.field, aabb, resolution=res, components=cfg.components, hidden=cfg.hidden,
                      density_components=cfg.density_components, **extra)


class RadianceModel(nn.Module):
    """Field(s), optional occupancy grid, and per-exposure gains. ``render_rays`` returns linear
    HDR colour (scene-referred, before each frame's exposure scaling)."""

    def __init__(self, cfg: RadianceConfig, aabb: torch.Tensor, n_exposures: int = 1) -> None:
        super().__init__()
        self.cfg = cfg
        self.register_buffer("aabb", aabb.float())
        self.field = field_for(cfg, aabb)
        self.coarse = field_for(cfg, aabb) if cfg.separate_coarse else None
        self.register_buffer("box", aabb.float().clone())
        self.grid = OccupancyGrid(aabb, cfg.occupancy_resolution, cfg.occupancy_threshold) if cfg.occupancy else None
        # log-gains per exposure group and channel; group 0 (the reference) is not learned
        self.log_gain = nn.Parameter(torch.zeros(max(n_exposures, 1), 3), requires_grad=cfg.learn_exposure)

    def gains(self, groups: torch.Tensor) -> torch.Tensor:
        g = torch.exp(self.log_gain)
        g = torch.cat([torch.ones_like(g[:1]), g[1:]], 0)
        return g[groups]

    def near_far(self, origins: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Ray/box intersection with the scene box (slab method); the shrunk box once shrunk."""
        inv = 1.0 / torch.where(dirs.abs() < 1e-9, torch.full_like(dirs, 1e-9), dirs)
        t0, t1 = (self.box[0] - origins) * inv, (self.box[1] - origins) * inv
        near = torch.minimum(t0, t1).amax(-1).clamp_min(0.05)
        far = torch.maximum(t0, t1).amin(-1)
        return near, torch.maximum(far, near + 1e-3)

    def fields(self) -> list[nn.Module]:
        return [f for f in (self.field, self.coarse) if f is not None]

    def upsample_resolution(self, step: int) -> int | None:
        """The plane/line resolution to switch to at ``step`` (None: no change)."""
        cfg = self.cfg
        if not cfg.grid_start or step not in cfg.upsample_steps:
            return None
        k = sorted(cfg.upsample_steps).index(step) + 1
        r0 = min(cfg.grid_start, cfg.grid_resolution)
        return round(r0 * (cfg.grid_resolution / r0) ** (k / len(cfg.upsample_steps)))

    @torch.no_grad()
    def shrink(self, margin: int = 1, opt_state: dict | None = None) -> None:
        """Shrink the sampling box (and re-grid the fields onto it) to the occupied cells."""
        if self.grid is None or not bool(self.grid.occupied.any()):
            return
        r = self.grid.resolution
        idx = self.grid.occupied.nonzero()
        lo_i, hi_i = (idx.amin(0) - margin).clamp_min(0), (idx.amax(0) + 1 + margin).clamp_max(r)
        size = self.aabb[1] - self.aabb[0]
        lo, hi = self.aabb[0] + lo_i.to(size) / r * size, self.aabb[0] + hi_i.to(size) / r * size
        self.box.copy_(torch.stack([torch.maximum(lo, self.box[0]), torch.minimum(hi, self.box[1])]))
        for f in self.fields():
            f.set_box(self.box[0], self.box[1], opt_state=opt_state)

    def load_checkpoint_state(self, state: dict[str, torch.Tensor], grid=None) -> None:
        """``load_state_dict`` that first adopts the checkpoint's shapes for parameters and buffers
        that changed during training (re-gridded, coarse-to-fine), and restores the occupancy grid
        (a buffer; checkpoints of 0.1 passed it as ``grid = (density, occupied)``). The one loader of
        checkpoints (training resume and rendering)."""
        state = dict(state)
        if self.grid is not None and "grid.density" not in state:  # checkpoints of 0.1 kept the grid apart
            state["grid.aabb"] = self.grid.aabb
            if grid is not None:
                state["grid.density"], state["grid.occupied"] = grid
            else:
                state["grid.density"], state["grid.occupied"] = self.grid.density, self.grid.occupied
        params, buffers = dict(self.named_parameters()), dict(self.named_buffers())
        for name, value in state.items():
            if name in params and params[name].shape != value.shape:
                params[name].data = torch.empty_like(value, device=params[name].device)  # same object: the
                # optimiser's references stay valid
            elif name in buffers and buffers[name].shape != value.shape:
                mod_name, _, attr = name.rpartition(".")
                mod = self.get_submodule(mod_name) if mod_name else self
                mod.register_buffer(attr, torch.empty_like(value, device=buffers[name].device))
        self.load_state_dict(state)

    def _query(self, field: RadianceField, origins: torch.Tensor, dirs: torch.Tensor,
               t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, int]:
        """``(sigma (R, N), rgb (R, N, 3), samples)`` at the interval midpoints of ``t``: density
        only in occupied cells (all without a grid), colour only where a sample matters (weight
        above ``colour_threshold``, or any density); ``samples`` counts the density queries."""
        mid = 0.5 * (t[..., 1:] + t[..., :-1])
        pts = (origins[..., None, :] + dirs[..., None, :] * mid[..., None]).reshape(-1, 3)
        keep = self.grid.mask(pts).nonzero()[:, 0] if self.grid is not None else None
        sigma = pts.new_zeros(pts.shape[0])
        rgb = pts.new_zeros(pts.shape[0], 3)
        p_keep = pts if keep is None else pts[keep]
        if p_keep.shape[0]:
            s, h = field.density(p_keep)
            sigma = s.to(sigma.dtype) if keep is None else sigma.index_put((keep,), s.to(sigma.dtype))
        else:
            h = None
        sigma = sigma.reshape(mid.shape)
        if self.cfg.colour_threshold > 0:
            sel = compute_weights(sigma.detach(), t)[0] > self.cfg.colour_threshold
        else:
            sel = sigma.detach() > 0
        sel = sel.reshape(-1) if keep is None else sel.reshape(-1)[keep]
        idx = sel.nonzero()[:, 0]  # into the queried points
        if idx.numel():
            flat = idx if keep is None else keep[idx]
            d = dirs[..., None, :].expand(*mid.shape, 3).reshape(-1, 3)
            c = field.appearance(pts[flat], d[flat], None if h is None else h[idx])
            rgb = rgb.index_put((flat,), c.to(rgb.dtype))
        return sigma, rgb.reshape(*mid.shape, 3), p_keep.shape[0]

    def render_rays(self, origins: torch.Tensor, dirs: torch.Tensor, *, randomized: bool = False,
                    generator: torch.Generator | None = None,
                    jitter: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Render rays ``(R, 3)`` → ``rgb (R, 3)`` linear HDR at the reference exposure, ``depth (R,)``,
        ``acc (R,)``, ``weights``, ``coarse_rgb`` (two-pass configs) and ``samples`` (an int: field
        density queries, for batch sizing). ``jitter (R, coarse_samples + 1)`` in [0, 1): the
        stratified sampler's randoms, drawn by the caller (distributed training slices one global draw)."""
        cfg = self.cfg
        near, far = self.near_far(origins, dirs)
        t = stratified(near, far, cfg.coarse_samples, randomized=randomized, generator=generator, u=jitter)
        coarse_field = self.coarse if self.coarse is not None else self.field
        sigma, rgb, n = self._query(coarse_field, origins, dirs, t)
        out = volume_render(sigma, rgb, t, cfg.background)
        if cfg.fine_samples > 0:
            tf = sample_pdf(t, out["weights"], cfg.fine_samples, randomized=randomized, generator=generator)
            t_all = torch.sort(torch.cat([t, tf], -1), -1).values if self.coarse is None else tf
            sigma_f, rgb_f, n_f = self._query(self.field, origins, dirs, t_all)
            fine = volume_render(sigma_f, rgb_f, t_all, cfg.background)
            fine["coarse_rgb"] = out["rgb"]
            fine["samples"] = n + n_f
            return fine
        out["samples"] = n
        return out
