"""The radiance config: every setting of a model and its training in one record, by component.

:class:`RadianceConfig` holds the settings (a docstring each) under the headings of :data:`COMPONENTS` — field,
space, sampler, renderer, loss, cues, appearance, optimiser — the tables of a settings file
(:func:`rawfield.radiance.presets.load_settings`). The presets are plain data in :mod:`rawfield.radiance.presets`;
:func:`get_preset` builds one; :func:`sized_for` and :func:`resolve_sdf_render` make a config concrete for the
frames and cues it trains on (:func:`rawfield.radiance.setup.build_training` calls them). Saved runs load with
:meth:`RadianceConfig.from_saved` (settings added since take :data:`SAVED_BEFORE`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from rawfield.errors import unknown_method
from rawfield.radiance.presets import PRESET_SETTINGS


@dataclass
class RadianceConfig:
    """Everything that defines a model and its training, a docstring per field, in the components of
    :data:`COMPONENTS` (field, space, sampler, renderer, loss, cues, appearance, optimiser): the sections of a
    settings file (``rawfield train --config``; :func:`rawfield.radiance.presets.load_settings`) and of the
    ``config.toml`` a run writes. One flat record, so code reads ``cfg.lr`` and every saved run loads."""

    # [field]: the field (fields.py)
    field: Literal["planes", "fast", "hash", "mlp", "sdf"] = "planes"
    """A name of :data:`rawfield.radiance.fields.FIELDS`: ``planes`` (plane/line grids + tiny MLPs),
    ``hash`` (hash grid + tiny MLP), ``mlp`` (the paper's) or ``sdf`` (a signed distance field)."""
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
    # [space]: the scene space (space.py)
    space: Literal["", "box", "contract", "ndc"] = ""
    """The scene space (:mod:`rawfield.radiance.space`): ``box``, ``contract`` or ``ndc`` (forward-facing
    captures, LLFF's NDC with the frame ``ndc_frame``); empty: ``contract`` when ``contract`` is set, else ``box``
    (runs saved before this setting)."""
    contract: bool = False
    """Runs saved before :attr:`space`: scene contraction (``space="contract"``; see
    :class:`rawfield.radiance.space.ContractedSpace`). Kept so old run folders load."""
    ndc_frame: tuple[float, ...] = ()
    """The NDC space's reference frame (:class:`rawfield.radiance.space.NDCSpace`: 15 numbers), set by the
    training setup from the cameras."""
    near: float = 0.0
    """The nearest sample distance from a camera (world units) in a box or contracted space; 0: 0.05 (``ndc``
    has its own near plane). Starting at 0.75 × beer's SfM near bound cost 0.39 and 0.06 dB on a validation
    split of its training frames (two seeds): not set by default."""
    # [sampler]: samples along rays (samplers.py)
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
    size_reference: int = 0
    """Sampling and grid sized to the training images (:func:`sized_for`): for a longer side ``s`` px
    above this, samples × ``s / ref`` (≤ 512) and grid × ``√(s / ref)`` (≤ 300); 0: as given. (Measurements:
    docs/radiance_notes.md.)"""
    # [renderer]: rendering the samples (renderers.py, volrend.py)
    sdf_render: Literal["auto", "volsdf", "neus"] = "auto"
    """SDF fields: ``volsdf`` (Laplace density, Yariv et al. 2021), ``neus`` (NeuS's unbiased α, Wang et al.
    2021) or ``auto`` (``neus`` with metric cues, else ``volsdf``; :func:`resolve_sdf_render`). (Measurements:
    docs/radiance_notes.md.)"""
    colour_threshold: float = 0.0
    """Fast field: colour is evaluated only for samples whose weight exceeds this (TensoRF's
    appearance mask; 0: every sample with density)."""
    background: float = 0.0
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
    precision: Literal["fp32", "bf16", "fp16", "auto"] = "fp32"
    """Autocast of the field queries: ``fp32`` (off), ``bf16``, ``fp16`` (with a gradient scaler), or
    ``auto`` (bf16 on a CUDA device that supports it, fp32 elsewhere: on CPU it does not pay).
    Compositing, losses and optimiser state stay float32."""
    # [loss]: the loss and its regularisers (losses.py)
    loss: Literal["rawnerf", "nll", "l2", "srgb"] = "rawnerf"
    """``rawnerf`` (weighted L2), ``nll`` (our noise-aware likelihood), ``l2`` or ``srgb`` (L2 of the
    sRGB encodings, for 8-bit image inputs)."""
    nll_scale: bool = True
    """The ``nll`` loss times the training frames' median noise variance in rendered units
    (:func:`rawfield.radiance.losses.nll_reference_variance`), so it weighs against the regularisers as an L2 does
    at any noise level (runs saved before: ``False``). (Measurements: docs/radiance_notes.md.)"""
    nll_prior_noise: float = 0.0
    """With ``nll_scale``: the scale is capped at this noise variance (rendered units), so on frames noisier
    than that the regularisers (TV, distortion, cues) weigh more against the likelihood, in proportion to the
    noise, as a prior's weight does against a likelihood (MAP); 0: no cap (the default: no one value carried
    across captures, benchmarks/results/shutter_prior)."""
    rawnerf_eps: float = 1e-3
    """The ``rawnerf`` loss's ε (normalised raw units, white = 1): the floor of its weight ``1 / (sg(ŷ) + ε)``, so
    ``ln(ŷ + ε)`` is the tone curve it matches; the paper's 1e-3 (Mildenhall et al. 2022 §3.1)."""
    coarse_loss: bool = True
    """Add the photometric loss of the coarse (stratified) pass to the fine one's (NeRF's two-pass loss)."""
    tv_weight: float = 0.0
    """Weight of the total-variation regulariser on the plane/line factor grids (TensoRF, Chen et al. 2022
    §4.3; :func:`rawfield.radiance.losses.grid_tv`); 0: off."""
    tv_appearance_ratio: float = 0.1
    """The appearance grids' TV weight relative to the density grids' (the ``forward`` preset: 1, as TensoRF's
    LLFF config weighs both alike)."""
    distortion_weight: float = 0.0
    """Weight of mip-NeRF 360's distortion loss (:func:`rawfield.radiance.losses.distortion_loss`,
    Barron et al. 2022: 0.01) on the final pass's weights in normalised ray distance; 0: off. (Measurements:
    docs/radiance_notes.md.)"""
    eikonal_weight: float = 0.1
    """SDF fields: weight of the eikonal regulariser ``(‖∇sdf‖ − 1)²`` on ``eikonal_points`` points a step,
    half uniform in the box, half along the batch's rays (Gropp et al. 2020; MonoSDF's 0.1). (Measurements:
    docs/radiance_notes.md.)"""
    eikonal_points: int = 1024
    # [cues]: depth cues (cues.py)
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
    # [appearance]: per-exposure and per-frame appearance
    learn_exposure: bool = True
    """Learned per-exposure, per-channel gains (fixed at 1 for the reference exposure)."""
    frame_gains: bool = False
    """Per-frame appearance: a learned per-channel gain for every training frame, their log mean fixed at 0, so a
    new view renders at the frames' mean (exposure and white-balance drift of a phone video; RawNeRF's per-frame
    scaling, cf. NeRF-W's appearance embedding)."""
    # [optimiser]: the optimiser and its schedule (train.py)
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
    seed: int = 0
    checkpoint_every: int = 500

    def sections(self) -> dict[str, dict]:
        """The settings by component (:data:`COMPONENTS`), e.g. ``{"sampler": {"coarse_samples": 64, ...}}``."""
        d = dataclasses.asdict(self)
        return {c: {k: d[k] for k in names} for c, names in COMPONENTS.items()}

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


COMPONENTS: dict[str, tuple[str, ...]] = {
    "field": ("field", "grid_resolution", "grid_start", "upsample_steps", "upsample_at", "components",
              "density_components", "hidden", "density_shift"),
    "space": ("space", "contract", "ndc_frame", "near"),
    "sampler": ("coarse_samples", "fine_samples", "separate_coarse", "occupancy", "occupancy_every",
                "occupancy_resolution", "occupancy_threshold", "occupancy_warmup", "shrink_step", "size_reference"),
    "renderer": ("sdf_render", "colour_threshold", "background", "beta_end", "beta_from", "beta_until", "precision"),
    "loss": ("loss", "nll_scale", "nll_prior_noise", "rawnerf_eps", "coarse_loss", "tv_weight", "tv_appearance_ratio",
             "distortion_weight", "eikonal_weight", "eikonal_points"),
    "cues": ("depth_weight", "depth_loss", "point_weight", "depth_batch"),
    "appearance": ("learn_exposure", "frame_gains"),
    "optimiser": ("steps", "batch_rays", "target_samples", "lr", "lr_final", "mlp_lr_scale", "warmup", "grad_clip",
                  "seed", "checkpoint_every"),
}
"""Component → its settings, in :class:`RadianceConfig`'s order (each under its ``# [component]`` heading; a test
checks every setting is in exactly one)."""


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
