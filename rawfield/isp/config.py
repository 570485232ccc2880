"""Develop settings: :class:`PipelineConfig` (a dataclass with a docstring per field, loadable from
TOML) and the presets ``default``, ``linear`` and ``preview``.

Torch-free (the fused develop path imports this module only): the names of each stage's methods are
listed here, and ``tests/isp/test_pipeline.py`` checks them against the stages' registries.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rawfield.errors import ConfigError, unknown_method
from rawfield.isp.colorimetry import CAT_METHODS, WORKING_SPACES

DEMOSAIC_METHODS = ("bilinear", "malvar2004", "menon2007", "mlri2016", "ari2017", "gharbi2016")
"""Names of :data:`rawfield.isp.demosaic.DEMOSAIC_METHODS`."""
TONEMAPS = ("none", "reinhard2002", "hable", "aces_narkowicz2015", "agx", "shoulder", "local")
"""Names of :data:`rawfield.isp.tonemap.TONEMAPS`; settings also take ``auto`` (:func:`effective_tonemap`)."""
ENCODINGS = ("srgb", "rec709", "linear")
"""Names of :data:`rawfield.isp.encode.ENCODINGS`."""
DENOISE_METHODS = ("none", "bm3d")
"""Single-frame raw denoisers of :mod:`rawfield.isp.denoise` (``none``: off)."""
WB_METHODS = ("as-shot", "grey-world", "white-patch", "kelvin", "manual")
"""Names of :data:`rawfield.isp.white_balance.WB_METHODS`."""


@dataclass
class PipelineConfig:
    """Settings of a develop; the names are the CLI's option names."""

    demosaic: str = "menon2007"
    """Demosaic method (``bilinear``, ``malvar2004``, ``menon2007``, ``mlri2016``, ``ari2017``, ``gharbi2016`` with the
    ``learned`` extra)."""
    denoise: str = "none"
    """Raw denoising before the demosaic: ``none`` or ``bm3d`` (the ``denoise`` extra; BM3D on the
    variance-stabilised Bayer planes). Its noise comes from ``noise_profile``, else the DNG
    NoiseProfile, else an estimate from the frame itself."""
    noise_profile: str | None = None
    """A calibration profile (``rawfield calibrate noise``) whose noise, at each file's ISO, drives
    ``denoise`` (``develop --profile`` sets it when the profile has noise entries)."""
    wb: str = "as-shot"
    """White balance: ``as-shot``, ``grey-world``, ``white-patch``, ``manual`` (``wb_gains``), or a
    colour temperature in kelvin such as ``"5500"``."""
    wb_gains: tuple[float, float, float] | None = None
    """R, G, B multipliers for ``wb = "manual"``."""
    defects: bool = False
    """Detect and repair defective pixels on the mosaic."""
    clip_highlights: bool = True
    """Clip white-balanced data at 1 so that saturated highlights render white, not magenta."""
    space: str = "srgb"
    """Working/output colour space (``srgb``, ``rec709``, ``rec2020``, ``display-p3``, ``acescg``, ``xyz-d50``)."""
    cat: str = "bradford"
    """Chromatic adaptation transform (``bradford``, ``cat16``, ``cat02``, ``von-kries``)."""
    ev: float = 0.0
    """Exposure change in stops."""
    baseline_exposure: bool = True
    """Add the DNG BaselineExposure to ``ev``."""
    tonemap: str = "auto"
    """Tone curve (``auto``, ``none``, ``reinhard2002``, ``hable``, ``aces_narkowicz2015``, ``agx``,
    ``shoulder``, ``local``). ``auto`` (default): ``local`` for display output (highlights compressed with
    their local contrast kept, so a DNG BaselineExposure does not blow skies out), none for linear output;
    ``none`` always clips at white."""
    encoding: str = "srgb"
    """Display encoding (``srgb``, ``rec709``, ``linear``)."""
    bits: int = 8
    """Output: 8 or 16 (integers) or 32 (float32, for linear EXR)."""
    orient: bool = True
    """Apply the file's EXIF orientation."""
    view: str | None = None
    """OpenColorIO view of the built-in studio config (e.g. ``"ACES 2.0 - SDR 100 nits (Rec.709)"``);
    replaces ``tonemap`` and ``encoding``."""
    display: str = "sRGB - Display"
    """OpenColorIO display for ``view``."""
    view_exact: bool = False
    """Run OCIO's own processor instead of the baked 3D LUT (slower, see :mod:`rawfield.isp.display`)."""
    ccm: tuple[tuple[float, float, float], ...] | None = None
    """A calibrated 3x3 white-balanced camera RGB → XYZ (D50) matrix (``rawfield calibrate color``)
    that replaces the file's colour matrices."""

    def __post_init__(self) -> None:
        checks = [("demosaic method", self.demosaic, DEMOSAIC_METHODS), ("working space", self.space, WORKING_SPACES),
                  ("chromatic adaptation", self.cat, CAT_METHODS), ("tonemap", self.tonemap, (*TONEMAPS, "auto")),
                  ("encoding", self.encoding, ENCODINGS), ("denoise method", self.denoise, DENOISE_METHODS)]
        for kind, name, reg in checks:
            if name not in reg:
                raise unknown_method(kind, name, list(reg))
        if self.wb not in WB_METHODS and not is_kelvin(self.wb):
            raise unknown_method("white balance", self.wb, [*WB_METHODS, "<kelvin, e.g. 5500>"])
        if self.bits not in (8, 16, 32):
            raise ConfigError(f"bits must be 8, 16 or 32, got {self.bits}")
        if self.view is not None:
            from rawfield.isp.display import OCIO_SPACES, list_views

            if self.view not in list_views(self.display):
                raise unknown_method("OCIO view", self.view, list_views(self.display))
            if self.tonemap not in ("none", "auto"):
                raise ConfigError("an OCIO view replaces the tone curve", hint="drop --tonemap or --view")
            if self.space not in OCIO_SPACES:
                raise unknown_method("working space for an OCIO view", self.space, list(OCIO_SPACES))

    def replace(self, **settings: Any) -> PipelineConfig:
        """A copy with ``settings`` changed (unknown names raise :class:`ConfigError`)."""
        valid = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(settings) - valid)
        if bad:
            raise ConfigError(f"unknown setting(s) {', '.join(bad)}", hint=f"valid: {', '.join(sorted(valid))}")
        if "wb_gains" in settings and settings["wb_gains"] is not None:
            settings["wb_gains"] = tuple(float(v) for v in settings["wb_gains"])
        if settings.get("ccm") is not None:
            m = np.asarray(settings["ccm"], dtype=np.float64)
            if m.shape != (3, 3) or not np.all(np.isfinite(m)):
                raise ConfigError("ccm must be a finite 3x3 matrix", hint="use a cheung2004 (3x3) fit")
            settings["ccm"] = tuple(tuple(float(v) for v in row) for row in m)
        return dataclasses.replace(self, **settings)

    @classmethod
    def from_toml(cls, path: str | Path, preset: str = "default") -> PipelineConfig:
        """Load settings from a TOML file (top-level keys, or an ``[isp]`` table) over a preset."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"cannot read config: {exc}", path=path) from None
        data = data.get("isp", data)
        try:
            return get_preset(preset).replace(**data)
        except ConfigError as exc:
            raise ConfigError(exc.message, path=path, hint=exc.hint) from None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def effective_tonemap(config: PipelineConfig, ev: float) -> tuple[str, dict]:
    """The tone curve a develop runs and its settings: ``auto`` (the default look) is ``local``
    (:func:`rawfield.isp.tonemap.local`: highlights compressed with their local contrast kept, nothing
    clipped) for display-encoded output, ``none`` for linear or float output; any other name is itself.
    ``ev`` (the exposure, BaselineExposure included) is applied before it either way."""
    if config.tonemap != "auto":
        return config.tonemap, {}
    if config.encoding != "linear" and config.bits != 32:
        return "local", {}
    return "none", {}


def is_kelvin(wb: str) -> bool:
    """True when ``wb`` is a colour temperature in kelvin (1000–50000), e.g. ``"5500"``."""
    try:
        return 1000.0 <= float(wb) <= 50000.0
    except (TypeError, ValueError):
        return False


PRESETS: dict[str, PipelineConfig] = {
    "default": PipelineConfig(),
    "linear": PipelineConfig(encoding="linear", bits=32, clip_highlights=False, tonemap="none"),
    "preview": PipelineConfig(demosaic="bilinear", tonemap="reinhard2002"),
}


def get_preset(name: str) -> PipelineConfig:
    """A copy of a preset of :data:`PRESETS` (unknown names raise, listing the valid ones)."""
    if name not in PRESETS:
        raise unknown_method("preset", name, list(PRESETS))
    return dataclasses.replace(PRESETS[name])
