"""The sensor capture model: scene radiance → the raw a camera records, computing only the effects
a scene calls for.

``simulate_capture(scene, sensor, settings)`` turns linear scene radiance into the raw a
:class:`Sensor` records (:func:`write_capture` stores it as a DNG). :func:`plan` lists the effects
that will run; an effect whose parameters make it a no-op is left out of the plan and its function
(in :data:`EFFECTS`) is never called:

==============  ======================================================  ============================
effect          runs when                                               model
==============  ======================================================  ============================
exposure        shutter × ISO gain differs from the reference           linear scaling
defocus         a finite f-number, a depth map, and a circle of         thin lens, layered disc
                confusion ≥ 0.25 px somewhere                           blur, composited far→near
motion_blur     camera motion during the exposure ≥ 0.25 px             linear motion kernel
vignetting      the camera has a non-zero falloff profile               1 + k1 r² + k2 r⁴
camera_colour   always (scene RGB → camera RGB, inverse white balance)  :func:`unprocess`
mosaic          the sensor has a CFA                                    Bayer sampling
noise:<term>    that term of the noise model is non-zero at the ISO     :mod:`rawfield.isp.noise`
quantise        always: round to integer counts in [0, white]           black + x·(white − black)
==============  ======================================================  ============================

Scene radiance is relative: 1.0 reaches the white level at ``reference_shutter`` and base ISO.
ISO is an analogue gain ``g = iso / base_iso`` after the photon noise: shot variance scales by
``g``, read variance by ``f + (1 − f)·g²`` (a post-gain part ``f`` that stays, a pre-gain part that
grows; :func:`noise_at_iso`). Thin-lens circle of confusion
(diameter, Hecht *Optics* §5.7): ``c = f² / (N (s − f)) · |d − s| / d``, converted to pixels by
the pixel pitch.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from rawfield.errors import InvalidInputError
from rawfield.isp.cfa import check_cfa, mosaic
from rawfield.isp.noise import NOISE_TERMS, NoiseModel
from rawfield.isp.unprocess import unprocess

# A plausible sensor: the rose14bit capture's D65 ColorMatrix2 (see ../shared/data/README.md).
DEFAULT_XYZ_TO_CAMERA = np.array([[0.9020, -0.2890, -0.0715], [-0.4535, 1.2436, 0.2348], [-0.0934, 0.1919, 0.7086]])


def normalised_colour_matrix(xyz_to_camera: np.ndarray) -> np.ndarray:
    """Scale an XYZ→camera matrix so that the D65 white (Y = 1) gives a neutral whose largest
    component is 1 (the DNG convention: white at the white level)."""
    from rawfield.isp.camera_colour import D65_XY, xy_to_xyz

    m = np.asarray(xyz_to_camera, dtype=np.float64)
    return m / (m @ xy_to_xyz(D65_XY)).max()
_MIN_EFFECT_PX = 0.25


@dataclass
class Scene:
    """Linear scene radiance ``(3, H, W)`` in the working space, with an optional depth map
    ``(H, W)`` in metres (None: a flat scene, always in focus)."""

    radiance: torch.Tensor
    depth: torch.Tensor | None = None
    space: str = "srgb"


@dataclass
class Sensor:
    """The simulated sensor and lens (a :class:`rawfield.radiance.cameras.Camera` is a pose, this is
    the hardware). ``noise`` is at base ISO, normalised units."""

    xyz_to_camera: np.ndarray = field(default_factory=lambda: DEFAULT_XYZ_TO_CAMERA.copy())
    cfa: str | None = "RGGB"
    black_level: int = 1024
    """Black offset in counts: 4.5 read-noise σ at ISO 6400, so dark pixels rarely clip at 0."""
    white_level: int = 16383
    noise: NoiseModel = field(default_factory=lambda: NoiseModel(shot=[2e-4] * 3, read=[4e-6] * 3))
    read_post_gain: float = 0.987
    """Fraction of the base-ISO read variance that arises after the analogue gain (ADC, downstream
    electronics) and so does not grow with ISO; the rest is pre-gain and scales with gain² (Wei et al.
    2020, "A physics-based noise formation model for extreme low-light raw denoising"). The default
    puts the read variance at ISO 6400 (shot 0.0128) at Brooks et al. 2019's fitted relation
    ``log read = 2.18 log shot + 1.20`` (2.1e-4 against 2.2e-4)."""
    base_iso: float = 100.0
    focal_length_mm: float = 50.0
    pixel_pitch_um: float = 6.0
    vignetting: tuple[float, float] | None = None
    make: str = "rawfield"
    model: str = "Simulated"

    def __post_init__(self) -> None:
        self.xyz_to_camera = normalised_colour_matrix(self.xyz_to_camera)
        if self.cfa is not None:
            self.cfa = check_cfa(self.cfa)
        if not 0 <= self.black_level < self.white_level <= 65535:
            raise InvalidInputError("camera needs 0 <= black_level < white_level <= 65535")

    @property
    def bits(self) -> int:
        return int(math.ceil(math.log2(self.white_level + 1)))


@dataclass
class CaptureSettings:
    """One exposure: shutter (s), ISO, aperture (None = pinhole), focus distance (m), camera
    motion during the exposure in pixels ``(dx, dy)``, and the RNG seed."""

    shutter: float = 1 / 100
    iso: float = 100.0
    f_number: float | None = None
    focus_distance: float | None = None
    motion: tuple[float, float] | None = None
    reference_shutter: float = 1 / 100
    seed: int = 0

    def __post_init__(self) -> None:
        from rawfield.capture.metadata import parse_shutter

        self.shutter = parse_shutter(self.shutter)  # "1/60", 0.5, '2"' ...
        self.reference_shutter = parse_shutter(self.reference_shutter)
        if not (self.shutter > 0 and self.iso > 0 and self.reference_shutter > 0):
            raise InvalidInputError("shutter, ISO and reference shutter must be > 0")
        if self.f_number is not None and self.f_number <= 0:
            raise InvalidInputError("f-number must be > 0 (or None for a pinhole)")


@dataclass
class Capture:
    """A simulated raw frame: ``counts (H, W)`` uint16 (or ``(H, W, 3)`` without a CFA), the camera
    neutral, the noise model at this ISO, and the plan that made it."""

    counts: np.ndarray
    neutral: np.ndarray
    noise: NoiseModel
    settings: CaptureSettings
    plan: list[str]


def exposure_gain(camera: Sensor, settings: CaptureSettings) -> float:
    return settings.shutter / settings.reference_shutter * settings.iso / camera.base_iso


def circle_of_confusion_px(depth: torch.Tensor, camera: Sensor, settings: CaptureSettings) -> torch.Tensor:
    """Thin-lens blur-circle diameter in pixels for each depth (metres); 0 for a pinhole."""
    if settings.f_number is None:
        return torch.zeros_like(depth)
    f = camera.focal_length_mm / 1000.0
    s = settings.focus_distance if settings.focus_distance is not None else float(depth.median())
    if s <= f:
        raise InvalidInputError(f"focus distance {s} m must exceed the focal length {f} m")
    d = depth.clamp_min(f * 1.001)
    c = f * f / (settings.f_number * (s - f)) * (d - s).abs() / d
    return c / (camera.pixel_pitch_um * 1e-6)


def plan(scene: Scene, camera: Sensor, settings: CaptureSettings) -> list[str]:
    """The effects :func:`simulate_capture` will run, in order (see module doc)."""
    out: list[str] = []
    if abs(exposure_gain(camera, settings) - 1.0) > 1e-12:
        out.append("exposure")
    if settings.f_number is not None and scene.depth is not None:
        if float(circle_of_confusion_px(scene.depth, camera, settings).max()) >= _MIN_EFFECT_PX:
            out.append("defocus")
    if settings.motion is not None and math.hypot(*settings.motion) >= _MIN_EFFECT_PX:
        out.append("motion_blur")
    if camera.vignetting is not None and any(abs(k) > 0 for k in camera.vignetting):
        out.append("vignetting")
    out.append("camera_colour")
    if camera.cfa is not None:
        out.append("mosaic")
    noise = noise_at_iso(camera, settings)
    out += [f"noise:{t}" for t in noise.terms()]
    out.append("quantise")  # to integer raw counts between black and white
    return out


def noise_at_iso(camera: Sensor, settings: CaptureSettings) -> NoiseModel:
    """The sensor's noise at ``settings.iso``, gain ``g = iso / base_iso``: shot variance × g, read
    variance × ``(f + (1 − f)·g²)`` with ``f = read_post_gain`` (pre- and post-gain read terms);
    the other terms as :meth:`NoiseModel.scaled`."""
    g = settings.iso / camera.base_iso
    f = float(camera.read_post_gain)
    scaled = camera.noise.scaled(g)
    return dataclasses.replace(scaled, read=[r * (f + (1.0 - f) * g * g) for r in camera.noise.read])


# -- effects ---------------------------------------------------------------------------------------
def _exposure(x: torch.Tensor, ctx: dict[str, Any]) -> torch.Tensor:
    return x * exposure_gain(ctx["camera"], ctx["settings"])


def _disc(diameter: float) -> torch.Tensor:
    r = max(diameter / 2.0, 0.5)
    n = int(math.ceil(r))
    yy, xx = torch.meshgrid(torch.arange(-n, n + 1.0), torch.arange(-n, n + 1.0), indexing="ij")
    # anti-aliased disc: coverage of each pixel by the circle, approximated by a 1-px ramp
    k = (r + 0.5 - torch.sqrt(yy**2 + xx**2)).clamp(0, 1)
    return k / k.sum()


def _blur(x: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """``(C, H, W)`` convolved with the normalised kernel ``k (kh, kw)`` (kornia ``filter2d``,
    mirrored borders; replicated where the kernel outgrows the image)."""
    import kornia

    ph, pw = k.shape[0] // 2, k.shape[1] // 2
    mode = "reflect" if ph < x.shape[-2] and pw < x.shape[-1] else "replicate"
    return kornia.filters.filter2d(x[None], k.to(x)[None], border_type=mode)[0]


def _defocus(x: torch.Tensor, ctx: dict[str, Any]) -> torch.Tensor:
    """Layered thin-lens defocus (e.g. Lee et al. 2009, "Depth-of-field rendering with multiview
    synthesis"): pixels grouped by depth into layers of equal blur (0.5 px steps), each layer
    blurred by its disc (colour normalised by its blurred coverage), then composited far to near
    with the blurred coverage as alpha, so a sharp foreground is never washed over by the
    background's blur."""
    depth = ctx["scene"].depth.to(x)
    coc = circle_of_confusion_px(depth, ctx["camera"], ctx["settings"])
    levels = torch.round(coc * 2) / 2
    out = torch.zeros_like(x)
    keys = sorted({(float(levels[m].mean()), float(depth[m].mean()))
                   for m in [(levels == d) for d in torch.unique(levels)]}, key=lambda t: -t[1])
    for d, _ in keys:
        mask = (levels == d).to(x)[None]
        if d < _MIN_EFFECT_PX:
            out = x * mask + out * (1 - mask)
            continue
        k = _disc(d)
        alpha = _blur(mask, k).clamp(0, 1)
        colour = _blur(x * mask, k) / alpha.clamp_min(1e-6)
        out = alpha * colour + (1 - alpha) * out
    return out


def _motion_blur(x: torch.Tensor, ctx: dict[str, Any]) -> torch.Tensor:
    """Box blur along the camera-motion segment (uniform speed during the exposure)."""
    dx, dy = ctx["settings"].motion
    length = math.hypot(dx, dy)
    n = int(math.ceil(length)) + 1
    size = 2 * int(math.ceil(max(abs(dx), abs(dy)) / 2)) + 1
    k = torch.zeros(size, size)
    c = size // 2
    for t in torch.linspace(-0.5, 0.5, 4 * n).tolist():  # bilinear splats along the segment
        px, py = c + t * dx, c + t * dy
        x0, y0 = int(math.floor(px)), int(math.floor(py))
        fx, fy = px - x0, py - y0
        for yy, xx, w in ((y0, x0, (1 - fx) * (1 - fy)), (y0, x0 + 1, fx * (1 - fy)),
                          (y0 + 1, x0, (1 - fx) * fy), (y0 + 1, x0 + 1, fx * fy)):
            if 0 <= yy < size and 0 <= xx < size:
                k[yy, xx] += w
    return _blur(x, k / k.sum())


def _vignetting(x: torch.Tensor, ctx: dict[str, Any]) -> torch.Tensor:
    k1, k2 = ctx["camera"].vignetting
    h, w = x.shape[-2:]
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    r2 = (yy**2 * (h / max(h, w)) ** 2 + xx**2 * (w / max(h, w)) ** 2) / ((h**2 + w**2) / max(h, w) ** 2)
    return x * (1 + k1 * r2 + k2 * r2 * r2).clamp_min(0).to(x)


def _camera_colour(x: torch.Tensor, ctx: dict[str, Any]) -> torch.Tensor:
    cam, neutral = unprocess(x, xyz_to_camera=ctx["camera"].xyz_to_camera, cfa=None, space=ctx["scene"].space)
    ctx["neutral"] = neutral
    return cam


def _mosaic(x: torch.Tensor, ctx: dict[str, Any]) -> torch.Tensor:
    return mosaic(x, ctx["camera"].cfa)


def _noise_term(name: str) -> Callable[[torch.Tensor, dict[str, Any]], torch.Tensor]:
    def run(x: torch.Tensor, ctx: dict[str, Any]) -> torch.Tensor:
        return NOISE_TERMS[name](x, ctx["noise"], ctx["camera"].cfa, ctx["generator"], True)

    run.__name__ = f"noise_{name}"
    return run


EFFECTS: dict[str, Callable[[torch.Tensor, dict[str, Any]], torch.Tensor]] = {
    "exposure": _exposure, "defocus": _defocus, "motion_blur": _motion_blur, "vignetting": _vignetting,
    "camera_colour": _camera_colour, "mosaic": _mosaic,
    **{f"noise:{t}": _noise_term(t) for t in NOISE_TERMS},
}


def simulate_capture(scene: Scene, camera: Sensor | None = None, settings: CaptureSettings | None = None,
                     *, normalised: bool = False) -> Capture:
    """Simulate one raw frame of ``scene`` (see module doc); only :func:`plan`'s effects run.

    Returns a :class:`Capture` whose ``counts`` are uint16 raw counts (``black + x·(white − black)``,
    clipped), or, with ``normalised=True``, the float normalised raw before quantisation to counts.
    """
    camera = camera or Sensor()
    settings = settings or CaptureSettings()
    if scene.radiance.ndim != 3 or scene.radiance.shape[0] != 3:
        raise InvalidInputError(f"scene radiance must be (3, H, W), got {tuple(scene.radiance.shape)}")
    if not bool(torch.isfinite(scene.radiance).all()):
        raise InvalidInputError("scene radiance holds NaN or inf")
    steps = plan(scene, camera, settings)
    noise = noise_at_iso(camera, settings)
    ctx: dict[str, Any] = {"scene": scene, "camera": camera, "settings": settings, "noise": noise,
                           "generator": torch.Generator().manual_seed(int(settings.seed)), "neutral": None}
    x = scene.radiance.to(torch.float32).clamp_min(0)
    for name in steps[:-1]:  # the last step, quantise, writes the counts below
        x = EFFECTS[name](x, ctx)
    if normalised:
        counts = x
    else:
        c = camera.black_level + x.clamp(max=1.0) * (camera.white_level - camera.black_level)
        c = torch.round(c).clamp(0, 65535).to(torch.int32).numpy().astype(np.uint16)
        counts = c[0] if camera.cfa is not None else np.ascontiguousarray(c.transpose(1, 2, 0))
    return Capture(counts=counts, neutral=ctx["neutral"], noise=noise, settings=settings, plan=steps)


def write_capture(path, capture: Capture, sensor: Sensor, **dng_kw):
    """Write a :class:`Capture` as a DNG with the tags a reader needs: CFA, black/white level,
    AsShotNeutral, D65 ColorMatrix, NoiseProfile (the noise at this ISO), exposure time, ISO and
    f-number (:func:`rawfield.capture.dng.write_dng`). Returns the path."""
    from rawfield.capture.dng import write_dng

    st = capture.settings
    return write_dng(path, capture.counts, cfa=sensor.cfa, black_level=sensor.black_level,
                     white_level=sensor.white_level, as_shot_neutral=capture.neutral,
                     color_matrix=sensor.xyz_to_camera, calibration_illuminant=21,
                     noise_profile=list(zip(capture.noise.shot, capture.noise.read, strict=True)),
                     exposure_time=st.shutter, iso=st.iso, f_number=st.f_number,
                     focal_length=sensor.focal_length_mm, make=sensor.make, model=sensor.model, **dng_kw)
