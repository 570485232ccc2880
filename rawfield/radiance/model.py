"""The model (field + scene space + renderer + sampler + per-exposure and per-frame gains) and ray rendering.

The config is :class:`rawfield.radiance.config.RadianceConfig` (re-exported here). :class:`RadianceModel` takes the
scene space (:mod:`rawfield.radiance.space`: box, contraction or NDC) and the renderer
(:mod:`rawfield.radiance.renderers`: density or NeuS) as objects and never branches on their kinds. The measurements
behind the presets' settings: ``docs/radiance_notes.md``; accuracy against time: ``benchmarks/results/``.

Rays: origins and unit directions ``(R, 3)``; ``t`` interval endpoints ``(R, N+1)`` (see
:mod:`.volrend`). Exposure: the model renders radiance at the reference exposure; a frame's
linear ``gain`` (its relative exposure) and the learned per-exposure ``gains`` scale it.
"""

from __future__ import annotations

import torch
from torch import nn

from rawfield.radiance.config import (  # noqa: F401  (re-exported: the config's names as before)
    COMPONENTS,
    PRESETS,
    SAVED_BEFORE,
    RadianceConfig,
    get_preset,
    resolve_sdf_render,
    sized_for,
)
from rawfield.radiance.fields import RadianceField, make_field
from rawfield.radiance.renderers import Renderer, make_renderer
from rawfield.radiance.samplers import OccupancyGrid, sample_pdf
from rawfield.radiance.space import FAR_RATIO, SceneSpace, contract, contracted_t, make_space  # noqa: F401
from rawfield.radiance.volrend import volume_render


def field_for(cfg: RadianceConfig, aabb: torch.Tensor) -> RadianceField:
    """The field a config names, with its grid settings."""
    res = cfg.grid_resolution
    if cfg.grid_start and cfg.field in ("planes", "fast"):
        res = min(cfg.grid_start, res)
    extra = {} if cfg.density_shift is None else {"density_shift": cfg.density_shift}
    return make_field(cfg.field, aabb, resolution=res, components=cfg.components, hidden=cfg.hidden,
                      density_components=cfg.density_components, **extra)


class WorldField(nn.Module):
    """A contracted or NDC model's field seen from world points (``density``/``appearance`` map them to the
    field's coordinates first): what mesh export samples over the scene box."""

    def __init__(self, field: RadianceField, model: RadianceModel) -> None:
        super().__init__()
        self.field, self._to_field = field, model.to_field

    def density(self, pts: torch.Tensor):
        return self.field.density(self._to_field(pts))

    def appearance(self, pts: torch.Tensor, dirs: torch.Tensor, h: torch.Tensor | None) -> torch.Tensor:
        return self.field.appearance(self._to_field(pts), dirs, h)


class RadianceModel(nn.Module):
    """Field(s), optional occupancy grid, per-exposure gains and (``frame_gains``) per-frame gains of
    ``n_frames`` training frames. ``render_rays`` returns linear HDR colour (scene-referred, before each
    frame's exposure scaling)."""

    def __init__(self, cfg: RadianceConfig, aabb: torch.Tensor, n_exposures: int = 1, n_frames: int = 1) -> None:
        super().__init__()
        if cfg.sdf_render not in ("auto", "volsdf", "neus"):
            from rawfield.errors import ConfigError

            raise ConfigError(f"unknown sdf_render {cfg.sdf_render!r}", hint="use auto, volsdf or neus")
        cfg = resolve_sdf_render(cfg, False)  # a model built from an auto config alone: no cues, VolSDF
        self.cfg = cfg
        self.register_buffer("aabb", aabb.float())
        self.space: SceneSpace = make_space(cfg.space_kind, cfg.ndc_frame, cfg.near)
        self.renderer: Renderer = make_renderer(cfg)
        if self.space.kind != "box" and cfg.field == "sdf":
            from rawfield.errors import ConfigError

            raise ConfigError(f"the {self.space.kind} space (unbounded or forward-facing scenes) is not available "
                              "for the sdf field", hint="train the sdf field on a bounded scene (--space box)")
        # the box the field and occupancy grid live in: the scene box, the contracted cube, the NDC box
        inner = self.space.field_box(self.aabb)
        self.field = field_for(cfg, inner)
        self.coarse = field_for(cfg, inner) if cfg.separate_coarse else None
        self.register_buffer("box", aabb.float().clone())
        self.grid = OccupancyGrid(inner, cfg.occupancy_resolution, cfg.occupancy_threshold) if cfg.occupancy else None
        # log-gains per exposure group and channel; group 0 (the reference) is not learned
        self.log_gain = nn.Parameter(torch.zeros(max(n_exposures, 1), 3), requires_grad=cfg.learn_exposure)
        if cfg.frame_gains:  # RadianceConfig.frame_gains
            self.frame_log_gain = nn.Parameter(torch.zeros(max(n_frames, 1), 3))

    def frame_gains(self, frames: torch.Tensor) -> torch.Tensor:
        """Per-frame gains ``(R, 3)`` of the rays' training frames (ones without :attr:`RadianceConfig.frame_gains`)."""
        if not self.cfg.frame_gains:
            return torch.ones((frames.shape[0], 3), device=frames.device)
        lg = self.frame_log_gain
        return torch.exp(lg - lg.mean(0))[frames]

    def gains(self, groups: torch.Tensor) -> torch.Tensor:
        g = torch.exp(self.log_gain)
        g = torch.cat([torch.ones_like(g[:1]), g[1:]], 0)
        return g[groups]

    def near_far(self, origins: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Where each ray's samples start and end (:meth:`SceneSpace.near_far`; the shrunk box once shrunk)."""
        return self.space.near_far(origins, dirs, self.box)

    def fields(self) -> list[nn.Module]:
        return [f for f in (self.field, self.coarse) if f is not None]

    def upsample_resolution(self, step: int, steps: int | None = None) -> int | None:
        """The plane/line resolution to switch to at ``step`` of a ``steps``-step schedule (default
        ``cfg.steps``; None: no change): level k of the marks passed is ``r0 · (R/r0)^(k/levels)``, reached
        once (the grid only grows)."""
        cfg = self.cfg
        if not cfg.grid_start:  # every step calls this: nothing to do for a fixed grid
            return None
        steps = cfg.steps if steps is None else steps
        marks = cfg.upsample_steps or tuple(round(f * steps) for f in cfg.upsample_at)
        grids = [g for f in self.fields() for g in f.grids() if hasattr(g, "resolution")]
        if not marks or not grids:
            return None
        k = sum(step >= m for m in marks)
        r0 = min(cfg.grid_start, cfg.grid_resolution)
        res = round(r0 * (cfg.grid_resolution / r0) ** (k / len(marks)))
        return res if res > grids[0].resolution else None

    def to_field(self, pts: torch.Tensor) -> torch.Tensor:
        """World points → the coordinates the field and occupancy grid take (:meth:`SceneSpace.to_field`)."""
        return self.space.to_field(pts, self.aabb)

    def world_field(self) -> nn.Module:
        """The field as a function of world points (the field itself in a box space)."""
        return self.field if self.space.kind == "box" else WorldField(self.field, self)

    def ray_t(self, origins: torch.Tensor, dirs: torch.Tensor, n: int, *, randomized: bool = False,
              generator: torch.Generator | None = None, jitter: torch.Tensor | None = None) -> torch.Tensor:
        """Interval endpoints ``(R, n+1)`` along the rays, stratified in the space's ray distance."""
        return self.space.ray_t(origins, dirs, n, self.box, randomized=randomized, generator=generator,
                                jitter=jitter)

    def ray_s(self, t: torch.Tensor, origins: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
        """Endpoints ``t (R, N+1)`` → normalised ray distance in ``[0, 1]`` (what the distortion loss measures)."""
        return self.space.t_to_s(t, origins, dirs, self.box)

    def optical_t(self, t: torch.Tensor, origins: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
        """The endpoints density is integrated over (:meth:`SceneSpace.optical_t`)."""
        return self.space.optical_t(t, origins, dirs, self.aabb)

    def _composite(self, sigma: torch.Tensor, rgb: torch.Tensor, t: torch.Tensor, origins: torch.Tensor,
                   dirs: torch.Tensor) -> dict[str, torch.Tensor]:
        """:func:`volume_render` over the optical endpoints; ``depth`` stays in world units."""
        if self.space.kind == "box":
            return volume_render(sigma, rgb, t, self.cfg.background)
        return volume_render(sigma, rgb, self.optical_t(t, origins, dirs), self.cfg.background, depth_t=t)

    @torch.no_grad()
    def shrink(self, margin: int = 1, opt_state: dict | None = None) -> None:
        """Shrink the sampling box (and re-grid the fields onto it) to the occupied cells (box spaces only)."""
        if not self.space.shrinkable or self.grid is None or not bool(self.grid.occupied.any()):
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
        """``(sigma (R, N), rgb (R, N, 3), samples)`` of ``field`` on the intervals ``t (R, N+1)``, by the
        model's renderer (:mod:`rawfield.radiance.renderers`)."""
        return self.renderer.query(self, field, origins, dirs, t)

    def render_rays(self, origins: torch.Tensor, dirs: torch.Tensor, *, randomized: bool = False,
                    generator: torch.Generator | None = None,
                    jitter: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Render rays ``(R, 3)`` → ``rgb (R, 3)`` linear HDR at the reference exposure, ``depth (R,)``,
        ``acc (R,)``, ``weights (R, N)`` and their interval endpoints ``t (R, N+1)``, ``coarse_rgb``
        (two-pass configs) and ``samples`` (an int: field density queries, for batch sizing).
        ``jitter (R, coarse_samples + 1)`` in [0, 1): the stratified sampler's randoms, drawn by the caller
        (distributed training slices one global draw)."""
        cfg = self.cfg
        t = self.ray_t(origins, dirs, cfg.coarse_samples, randomized=randomized, generator=generator, jitter=jitter)
        coarse_field = self.coarse if self.coarse is not None else self.field
        sigma, rgb, n = self._query(coarse_field, origins, dirs, t)
        out = self._composite(sigma, rgb, t, origins, dirs)
        if cfg.fine_samples > 0:
            tf = sample_pdf(t, out["weights"], cfg.fine_samples, randomized=randomized, generator=generator)
            t_all = torch.sort(torch.cat([t, tf], -1), -1).values if self.coarse is None else tf
            sigma_f, rgb_f, n_f = self._query(self.field, origins, dirs, t_all)
            fine = self._composite(sigma_f, rgb_f, t_all, origins, dirs)
            fine["coarse_rgb"] = out["rgb"]
            fine["samples"], fine["t"] = n + n_f, t_all
            return fine
        out["samples"], out["t"] = n, t
        return out
