"""Configs, the model (field + sampler + exposure), and ray rendering.

Presets (:data:`PRESETS`): ``paper`` — the seed's MLP with 64 coarse + 128 fine samples
(hierarchical, two fields as in NeRF); ``fast`` — the plane/line field with an occupancy grid and
one pass of stratified samples plus one importance pass on the same field.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import nn

from rawfield.errors import unknown_method
from rawfield.radiance.fields import FastField, NeRFMLP
from rawfield.radiance.rendering import volume_render
from rawfield.radiance.samplers import OccupancyGrid, query, query_skipping, sample_pdf, stratified


@dataclass
class RadianceConfig:
    """Everything that defines a model and its training; a docstring per field."""

    field: str = "fast"
    """``fast`` (plane/line grid + tiny MLP), ``hash`` (hash grid + tiny MLP) or ``mlp`` (the paper's)."""
    coarse_samples: int = 48
    """Stratified samples per ray."""
    fine_samples: int = 48
    """Importance samples per ray drawn from the coarse weights (0: single pass)."""
    separate_coarse: bool = False
    """A second, separate field for the coarse pass (the paper's two-network setup)."""
    occupancy: bool = True
    """Empty-space skipping with an occupancy grid (updated every ``occupancy_every`` steps)."""
    occupancy_every: int = 16
    grid_resolution: int = 96
    """Plane/line (or hash) grid resolution."""
    steps: int = 2000
    batch_rays: int = 1024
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

    def replace(self, **kw) -> RadianceConfig:
        valid = {f.name for f in dataclasses.fields(self)}
        bad = set(kw) - valid
        if bad:
            from rawfield.errors import ConfigError

            raise ConfigError(f"unknown setting(s) {', '.join(sorted(bad))}", hint=f"valid: {', '.join(sorted(valid))}")
        return dataclasses.replace(self, **kw)


PRESETS = {
    "fast": RadianceConfig(),
    "paper": RadianceConfig(field="mlp", coarse_samples=64, fine_samples=128, separate_coarse=True, occupancy=False,
                            lr=5e-4, lr_final=5e-5, warmup=100, batch_rays=1024),
}


def get_preset(name: str) -> RadianceConfig:
    if name not in PRESETS:
        raise unknown_method("radiance preset", name, list(PRESETS))
    return dataclasses.replace(PRESETS[name])


def make_field(cfg: RadianceConfig, aabb: torch.Tensor) -> nn.Module:
    if cfg.field == "fast":
        return FastField(aabb, "planes", resolution=cfg.grid_resolution)
    if cfg.field == "hash":
        return FastField(aabb, "hash", resolution=cfg.grid_resolution)
    if cfg.field == "mlp":
        return NeRFMLP(aabb)
    raise unknown_method("field", cfg.field, ["fast", "hash", "mlp"])


class RadianceModel(nn.Module):
    """Field(s), optional occupancy grid, and per-exposure gains. ``render_rays`` returns linear
    HDR colour (scene-referred, before each frame's exposure scaling)."""

    def __init__(self, cfg: RadianceConfig, aabb: torch.Tensor, n_exposures: int = 1) -> None:
        super().__init__()
        self.cfg = cfg
        self.register_buffer("aabb", aabb.float())
        self.field = make_field(cfg, aabb)
        self.coarse = make_field(cfg, aabb) if cfg.separate_coarse else None
        self.grid = OccupancyGrid(aabb, 32) if cfg.occupancy else None
        # log-gains per exposure group and channel; group 0 (the reference) is not learned
        self.log_gain = nn.Parameter(torch.zeros(max(n_exposures, 1), 3), requires_grad=cfg.learn_exposure)

    def gains(self, groups: torch.Tensor) -> torch.Tensor:
        g = torch.exp(self.log_gain)
        g = torch.cat([torch.ones_like(g[:1]), g[1:]], 0)
        return g[groups]

    def near_far(self, origins: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Ray/box intersection with the scene box (slab method)."""
        inv = 1.0 / torch.where(dirs.abs() < 1e-9, torch.full_like(dirs, 1e-9), dirs)
        t0, t1 = (self.aabb[0] - origins) * inv, (self.aabb[1] - origins) * inv
        near = torch.minimum(t0, t1).amax(-1).clamp_min(0.05)
        far = torch.maximum(t0, t1).amin(-1)
        return near, torch.maximum(far, near + 1e-3)

    def render_rays(self, origins: torch.Tensor, dirs: torch.Tensor, *, randomized: bool = False,
                    generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        cfg = self.cfg
        near, far = self.near_far(origins, dirs)
        t = stratified(near, far, cfg.coarse_samples, randomized=randomized, generator=generator)
        coarse_field = self.coarse if self.coarse is not None else self.field

        def run(field, tt):
            if self.grid is not None:
                return query_skipping(field, self.grid, origins, dirs, tt)
            return query(field, origins, dirs, tt)

        sigma, rgb = run(coarse_field, t)
        out = volume_render(sigma, rgb, t, cfg.background)
        if cfg.fine_samples > 0:
            tf = sample_pdf(t, out["weights"], cfg.fine_samples, randomized=randomized, generator=generator)
            t_all = torch.sort(torch.cat([t, tf], -1), -1).values if self.coarse is None else tf
            sigma_f, rgb_f = run(self.field, t_all)
            fine = volume_render(sigma_f, rgb_f, t_all, cfg.background)
            fine["coarse_rgb"] = out["rgb"]
            return fine
        return out
