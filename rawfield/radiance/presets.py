"""Radiance presets as plain data, and settings files (TOML) over them.

A preset is a dict of :class:`~rawfield.radiance.model.RadianceConfig` settings over its defaults
(``get_preset`` builds the config). ``rawfield train --config run.toml`` reads a TOML file of the same settings,
a table per component (``[field]``, ``[sampler]``, ``[loss]``, ...: ``load_settings``); the run records the
resolved config in ``run.json`` and as such a file in ``config.toml`` (``to_toml``), which ``--config`` reads back.

- ``fast``: the planes field (TensoRF VM, Chen et al. 2022) in a bounded box, an occupancy grid, TensoRF's
  appearance mask and learning rate, samples and grid sized to the frames (for objects on a background).
- ``unbounded``: the same field with scene contraction (mip-NeRF 360) for real captures whose walls and floor
  run past any box (inward arcs and 360° captures), with TensoRF's total variation and mip-NeRF 360's distortion
  loss against floaters (chosen on a validation split of beer's training frames:
  ``benchmarks/results/radiance_fit``).
- ``forward``: the same field in LLFF's NDC for forward-facing captures, with TensoRF's total variation on the
  factor grids and its coarse-to-fine growth (its LLFF recipe, 64³ → 256³ here), samples uniform in disparity.

The loss is the preset's for raw frames; ``rawfield train`` trains 8-bit image frames with the ``srgb`` loss
(:func:`rawfield.workflows.radiance.loss_for`) unless a loss is given.
- ``sdf``: a signed distance field (surfaces, mesh export); ``paper``: RawNeRF's MLP, two passes.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

PRESET_SETTINGS: dict[str, dict] = {
    "fast": {"lr": 2e-2, "lr_final": 2e-3, "colour_threshold": 1e-4, "size_reference": 100},
    "sdf": {"field": "sdf", "occupancy": False, "shrink_step": 0, "coarse_samples": 48, "fine_samples": 32,
            "target_samples": 0, "mlp_lr_scale": 1.0, "depth_batch": 256},
    # TV and the distortion loss chosen on a validation split of beer's training frames (radiance_fit report)
    "unbounded": {"contract": True, "space": "contract", "lr_final": 3e-3, "tv_weight": 0.05,
                  "tv_appearance_ratio": 1.0, "distortion_weight": 0.01},
    # coarse-to-fine 64³ → 256³ over the first quarter of the schedule, chosen on a validation split of fern's
    # training frames (radiance_fit report)
    "forward": {"space": "ndc", "lr": 2e-2, "lr_final": 2e-3, "colour_threshold": 1e-4, "coarse_samples": 128,
                "grid_resolution": 256, "grid_start": 64, "upsample_at": (0.1, 0.15, 0.2, 0.25), "shrink_step": 0,
                "tv_weight": 0.05, "tv_appearance_ratio": 1.0, "steps": 4000},
    "paper": {"field": "mlp", "coarse_samples": 64, "fine_samples": 128, "separate_coarse": True, "occupancy": False,
              "lr": 5e-4, "lr_final": 5e-5, "warmup": 100, "batch_rays": 1024, "target_samples": 0},
}
"""Preset name → settings over the :class:`~rawfield.radiance.model.RadianceConfig` defaults."""


def load_settings(path: str | Path) -> dict:
    """A TOML file of config settings — tables named after the components (``[sampler]``, ``[loss]``, ...;
    :data:`~rawfield.radiance.model.COMPONENTS`), or a flat table, or one under ``[radiance]`` — as flat
    settings, checked against the config's fields: a typed error names the file and the unknown or misplaced
    setting (and the component it belongs to)."""
    import dataclasses

    from rawfield.errors import ConfigError
    from rawfield.radiance.config import COMPONENTS, RadianceConfig

    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"cannot read the settings file: {e}", path=path,
                          hint="a TOML table of radiance settings, e.g. [optimiser] steps = 4000") from None
    doc = doc.get("radiance", doc)
    home = {k: c for c, names in COMPONENTS.items() for k in names}
    flat = {}
    for key, value in doc.items():
        if key in COMPONENTS and isinstance(value, dict):
            wrong = {k: home.get(k) for k in value if home.get(k) != key}
            if wrong:
                where = ", ".join(f"{k} (of the {c} table)" if c else f"{k} (unknown)" for k, c in wrong.items())
                raise ConfigError(f"setting(s) not of the {key} table: {where}", path=path,
                                  hint=f"the {key} table holds {', '.join(COMPONENTS[key])}")
            flat.update(value)
        else:
            flat[key] = value
    valid = {f.name for f in dataclasses.fields(RadianceConfig)}
    bad = sorted(set(flat) - valid)
    if bad:
        raise ConfigError(f"unknown setting(s) {', '.join(bad)}", path=path, hint=f"valid: {', '.join(sorted(valid))}")
    return {k: tuple(v) if isinstance(v, list) else v for k, v in flat.items()}


def to_toml(cfg) -> str:
    """A :class:`~rawfield.radiance.model.RadianceConfig` as a settings file by component (what
    :func:`load_settings` reads back to the same config; unset ``None`` settings are left out)."""

    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    out = []
    for comp, settings in cfg.sections().items():
        out.append(f"[{comp}]")
        out += [f"{k} = {value(v)}" for k, v in settings.items() if v is not None]
        out.append("")
    return "\n".join(out)
