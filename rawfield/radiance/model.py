"""The radiance config, the model (field + scene space + sampler + per-exposure gains) and ray rendering.

:class:`RadianceConfig` holds every setting of a model and its training (a docstring per field); the presets
are plain data in :mod:`rawfield.radiance.presets`. :class:`RadianceModel` takes the scene space as an object
(:mod:`rawfield.radiance.space`: box, contraction or NDC) and never branches on its kind. The measurements
behind the presets' settings: ``docs/radiance_notes.md``; accuracy against time: ``benchmarks/results/``.

Rays: origins and unit directions ``(R, 3)``; ``t`` interval endpoints ``(R, N+1)`` (see
:mod:`.volrend`). Exposure: the model renders radiance at the reference exposure; a frame's
linear ``gain`` (its relative exposure) and the learned per-exposure ``gains`` scale it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from rawfield.errors import unknown_method
from rawfield.radiance.fields import RadianceField, make_field
from rawfield.radiance.presets import PRESET_SETTINGS
from rawfield.radiance.samplers import OccupancyGrid, sample_pdf
from rawfield.radiance.space import FAR_RATIO, SceneSpace, contract, contracted_t, make_space  # noqa: F401
from rawfield.radiance.volrend import compute_weights, volume_render


@dataclass
class RadianceConfig:
    """Everything that defines a model and its training; a docstring per field."""

    field: Literal["planes", "fast", "hash", "mlp", "sdf"] = "planes"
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
    ``upsample_steps`` or ``upsample_at`` (TensoRF's coarse-to-fine; 0: start at ``grid_resolution``)."""
    upsample_steps: tuple[int, ...] = ()
    """Steps at which the grid grows one level (with ``grid_start``)."""
    upsample_at: tuple[float, ...] = ()
    """The same as fractions of ``steps`` (used when ``upsample_steps`` is empty): they follow a schedule that
    a seconds budget sets while training (``rawfield train --seconds``)."""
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
    loss: Literal["rawnerf", "nll", "l2", "srgb"] = "rawnerf"
    """``rawnerf`` (weighted L2), ``nll`` (our noise-aware likelihood), ``l2`` or ``srgb`` (L2 of the
    sRGB encodings, for 8-bit image inputs)."""
    nll_scale: bool = True
    """The ``nll`` loss times the training frames' median noise variance in rendered units
    (:func:`rawfield.radiance.losses.nll_reference_variance`), so it weighs against the regularisers as an L2 does
    at any noise level (runs saved before: ``False``). (Measurements: docs/radiance_notes.md.)"""
    learn_exposure: bool = True
    """Learned per-exposure, per-channel gains (fixed at 1 for the reference exposure)."""
    frame_gains: bool = False
    """Per-frame appearance: a learned per-channel gain for every training frame, their log mean fixed at 0, so a
    new view renders at the frames' mean (exposure and white-balance drift of a phone video; RawNeRF's per-frame
    scaling, cf. NeRF-W's appearance embedding)."""
    seed: int = 0
    checkpoint_every: int = 500
    background: float = 0.0
    eikonal_weight: float = 0.1
    """SDF fields: weight of the eikonal regulariser ``(‖∇sdf‖ − 1)²`` on ``eikonal_points`` points a step,
    half uniform in the box, half along the batch's rays (Gropp et al. 2020; MonoSDF's 0.1). (Measurements:
    docs/radiance_notes.md.)"""
    eikonal_points: int = 1024
    beta_end: float = 0.0003
    """SDF fields: the Laplace scale β (world units) is capped by a schedule falling geometrically from the
    field's start (0.05) to this between ``beta_from`` and ``beta_until`` of the steps (0: no cap; the cap only
    falls). (Measurements: docs/radiance_notes.md.)"""
    beta_from: float = 0.4
    """SDF fields: the fraction of ``steps`` during which the β cap stays at the field's start before it
    falls (runs saved before this setting used 0). (Measurements: docs/radiance_notes.md.)"""
    beta_until: float = 0.8
    """SDF fields: the fraction of ``steps`` by which the β cap has fallen to ``beta_end`` (the rest trains at
    ``beta_end``: the zero level needs those steps to settle; runs saved before this setting used 0.8)."""
    coarse_loss: bool = True
    """Add the photometric loss of the coarse (stratified) pass to the fine one's (NeRF's two-pass loss)."""
    sdf_render: Literal["auto", "volsdf", "neus"] = "auto"
    """SDF fields: ``volsdf`` (Laplace density, Yariv et al. 2021), ``neus`` (NeuS's unbiased α, Wang et al.
    2021) or ``auto`` (``neus`` with metric cues, else ``volsdf``; :func:`resolve_sdf_render`). (Measurements:
    docs/radiance_notes.md.)"""
    depth_weight: float = 0.1
    """Weight of the rendered-depth cue loss when the trainer is given cues
    (:class:`rawfield.radiance.cues.DepthCues`). (Measurements: docs/radiance_notes.md.)"""
    depth_loss: Literal["termination", "inverse"] = "termination"
    """How metric cues (SfM points) act on a density field. (Measurements: docs/radiance_notes.md.)"""
    point_weight: float = 1.0
    """Weight of the metric-cue term on an SDF field, Geo-NeuS's mean ``|sdf|`` at the cue points (SfM points
    or true depth): spheres scan, NeuS rendering, 2000 steps, seed 0: level median 0.60% at 0.1 against 0.29%
    at 1.0 (plain 1.03%)."""
    depth_batch: int = 64
    """Cue rays (or cue points, on an SDF field) per step. (Measurements: docs/radiance_notes.md.)"""
    contract: bool = False
    """Runs saved before :attr:`space`: scene contraction (``space="contract"``; see
    :class:`rawfield.radiance.space.ContractedSpace`). Kept so old run folders load."""
    space: Literal["", "box", "contract", "ndc"] = ""
    """The scene space (:mod:`rawfield.radiance.space`): ``box``, ``contract`` or ``ndc`` (forward-facing
    captures, LLFF's NDC with the frame ``ndc_frame``); empty: ``contract`` when ``contract`` is set, else ``box``
    (runs saved before this setting)."""
    ndc_frame: tuple[float, ...] = ()
    """The NDC space's reference frame (:class:`rawfield.radiance.space.NDCSpace`: 15 numbers), set by the
    training setup from the cameras."""
    near: float = 0.0
    """The nearest sample distance from a camera (world units) in a box or contracted space; 0: 0.05. The
    training setup sets it to 0.75 × the capture's near bound (the 1st percentile of its SfM points' depths,
    × 0.8), so no fog can grow in front of a camera where the capture saw no scene (``--space ndc`` has its
    own near plane)."""
    tv_weight: float = 0.0
    """Weight of the total-variation regulariser on the plane/line factor grids (TensoRF, Chen et al. 2022
    §4.3; :func:`rawfield.radiance.losses.grid_tv`); 0: off."""
    tv_appearance_ratio: float = 0.1
    """The appearance grids' TV weight relative to the density grids' (the ``forward`` preset: 1, as TensoRF's
    LLFF config weighs both alike)."""
    size_reference: int = 0
    """Sampling and grid sized to the training images (:func:`sized_for`): for a longer side ``s`` px
    above this, samples × ``s / ref`` (≤ 512) and grid × ``√(s / ref)`` (≤ 300); 0: as given. (Measurements:
    docs/radiance_notes.md.)"""
    distortion_weight: float = 0.0
    """Weight of mip-NeRF 360's distortion loss (:func:`rawfield.radiance.losses.distortion_loss`,
    Barron et al. 2022: 0.01) on the final pass's weights in normalised ray distance; 0: off. (Measurements:
    docs/radiance_notes.md.)"""
    precision: Literal["fp32", "bf16", "fp16", "auto"] = "fp32"
    """Autocast of the field queries: ``fp32`` (off), ``bf16``, ``fp16`` (with a gradient scaler), or
    ``auto`` (bf16 on a CUDA device that supports it, fp32 elsewhere: on CPU it does not pay).
    Compositing, losses and optimiser state stay float32."""

    @property
    def space_kind(self) -> Literal["box", "contract", "ndc"]:
        """:attr:`space`, or for runs saved before it, ``contract`` / ``box`` from :attr:`contract`."""
        return self.space or ("contract" if self.contract else "box")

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


SAVED_BEFORE = {"beta_end": 0.0, "beta_from": 0.0, "beta_until": 0.8, "contract": False, "sdf_render": "volsdf",
                "point_weight": 0.1, "depth_loss": "inverse",
                "nll_scale": False}
"""Settings a run saved before they existed is read with: the behaviour it was trained with (no β cap)."""

PRESETS = {name: RadianceConfig(**settings) for name, settings in PRESET_SETTINGS.items()}
"""Preset name → config (:mod:`rawfield.radiance.presets`: the settings as plain data)."""


def get_preset(name: str) -> RadianceConfig:
    if name not in PRESETS:
        raise unknown_method("radiance preset", name, list(PRESETS))
    return dataclasses.replace(PRESETS[name])


def sized_for(cfg: RadianceConfig, long_side: int) -> RadianceConfig:
    """``cfg`` with its samples per ray and grid resolution sized to training images whose longer side is
    ``long_side`` px (:attr:`RadianceConfig.size_reference`; returned with it set to 0: sized once);
    unchanged when ``size_reference`` is 0."""
    ref = cfg.size_reference
    if ref <= 0:
        return cfg
    f = max(long_side / ref, 1.0)
    samples = max(min(round(cfg.coarse_samples * f / 16) * 16, 512), cfg.coarse_samples)
    res = max(min(round(cfg.grid_resolution * f**0.5 / 8) * 8, 300), cfg.grid_resolution)
    return cfg.replace(coarse_samples=samples, grid_resolution=res, size_reference=0,
                       target_samples=cfg.target_samples * samples // cfg.coarse_samples)


def resolve_sdf_render(cfg: RadianceConfig, metric_cues: bool) -> RadianceConfig:
    """``cfg`` with ``sdf_render="auto"`` made concrete: ``neus`` for an SDF field trained with metric depth cues,
    ``volsdf`` otherwise (:attr:`RadianceConfig.sdf_render`)."""
    if cfg.sdf_render != "auto":
        return cfg
    return cfg.replace(sdf_render="neus" if metric_cues and cfg.field == "sdf" else "volsdf")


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
        steps = cfg.steps if steps is None else steps
        marks = cfg.upsample_steps or tuple(round(f * steps) for f in cfg.upsample_at)
        grids = [g for f in self.fields() for g in f.grids() if hasattr(g, "resolution")]
        if not cfg.grid_start or not marks or not grids:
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

    def _optical_t(self, t: torch.Tensor, origins: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
        """The endpoints density is integrated over (:meth:`SceneSpace.optical_t`)."""
        return self.space.optical_t(t, origins, dirs, self.aabb)

    def _composite(self, sigma: torch.Tensor, rgb: torch.Tensor, t: torch.Tensor, origins: torch.Tensor,
                   dirs: torch.Tensor) -> dict[str, torch.Tensor]:
        """:func:`volume_render` over the optical endpoints; ``depth`` stays in world units."""
        if self.space.kind == "box":
            return volume_render(sigma, rgb, t, self.cfg.background)
        return volume_render(sigma, rgb, self._optical_t(t, origins, dirs), self.cfg.background, depth_t=t)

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
        """``(sigma (R, N), rgb (R, N, 3), samples)`` at the interval midpoints of ``t``: density
        only in occupied cells (all without a grid), colour only where a sample matters (weight
        above ``colour_threshold``, or any density); ``samples`` counts the density queries."""
        mid = 0.5 * (t[..., 1:] + t[..., :-1])
        if self.cfg.sdf_render == "neus" and hasattr(field, "interval_density"):
            return self._query_neus(field, origins, dirs, t, mid)
        pts = self.to_field((origins[..., None, :] + dirs[..., None, :] * mid[..., None]).reshape(-1, 3))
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
            sel = compute_weights(sigma.detach(), self._optical_t(t, origins, dirs))[0] > self.cfg.colour_threshold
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

    def _query_neus(self, field: RadianceField, origins: torch.Tensor, dirs: torch.Tensor, t: torch.Tensor,
                    mid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, int]:
        """:meth:`_query` for ``sdf_render="neus"``: distances at the endpoints ``t (R, N+1)``, NeuS's α per
        interval (:meth:`rawfield.radiance.fields.SDFField.interval_density`), colour at the midpoints from
        the endpoints' mean feature (every interval: an SDF field has no occupancy grid)."""
        ends = self.to_field(origins[..., None, :] + dirs[..., None, :] * t[..., None])
        sigma, h = field.interval_density(ends, (t[..., 1:] - t[..., :-1]).clamp_min(0.0))
        sigma = sigma.to(t.dtype)
        pts = self.to_field(origins[..., None, :] + dirs[..., None, :] * mid[..., None])
        d = dirs[..., None, :].expand(*mid.shape, 3)
        rgb = field.appearance(pts.reshape(-1, 3), d.reshape(-1, 3), h.reshape(-1, h.shape[-1]))
        return sigma, rgb.to(t.dtype).reshape(*mid.shape, 3), ends.shape[0] * ends.shape[1]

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
