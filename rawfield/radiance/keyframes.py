"""Keyframed camera paths: a path file (``RUN/paths/NAME.json``) of keyframes — each the camera as the run's
own camera-to-world in its normalised world (the frame ``run.json`` records, whatever its scene space),
its intrinsics, and the look: EV, focus, aperture, white balance — at a time; and their smooth
interpolation at ``fps`` frames a second.

File (version 1)::

    {"rawfield_path": 1, "fps": 30, "seconds": 4.0,
     "keyframes": [{"time": 0.0, "c2w": [[...], [...], [...]], "width": 640, "height": 480,
                    "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0,
                    "ev": 0.0, "focus": null, "aperture": 0.0, "white_balance": null}, ...]}

``c2w`` is OpenCV (x right, y down, z forward), 3×4; ``ev`` in stops; ``focus`` the thin lens's focus
distance along the optical axis (scene units; null: autofocus at the centre); ``aperture`` the lens
radius (scene units, 0: a pinhole); ``white_balance`` a colour temperature in kelvin (null: the run's
as-shot balance). Interpolation (:func:`interpolate`) passes through every keyframe: rotations by a C²
cubic spline on SO(3) (scipy's ``RotationSpline``), positions by a natural cubic spline, and the scalars
by monotone cubics (PCHIP: no overshoot between keyframes) — EV in stops, focus in disparity (1/focus),
white balance in mired (10⁶/K), intrinsics as they are.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from rawfield.errors import InvalidInputError
from rawfield.radiance.cameras import Camera

VERSION = 1


@dataclass
class Keyframe:
    """One keyframe (module doc); ``c2w (3, 4)`` OpenCV camera-to-world in the run's normalised world."""

    c2w: np.ndarray
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    time: float = 0.0
    ev: float = 0.0
    focus: float | None = None
    aperture: float = 0.0
    white_balance: float | None = None

    @classmethod
    def from_camera(cls, cam: Camera, **look) -> Keyframe:
        return cls(np.asarray(cam.c2w, dtype=np.float64)[:3, :4], cam.width, cam.height, cam.fx, cam.fy, cam.cx,
                   cam.cy, **look)

    def camera(self) -> Camera:
        """A render camera (all channels, reference gain) at this keyframe."""
        return Camera(int(self.width), int(self.height), float(self.fx), float(self.fy), float(self.cx),
                      float(self.cy), np.asarray(self.c2w, dtype=np.float64))

    def to_json(self) -> dict:
        d = asdict(self)
        d["c2w"] = np.asarray(self.c2w).tolist()
        return d


@dataclass
class CameraPath:
    """Keyframes in time order, and how to sample them: ``fps`` frames a second over ``seconds``."""

    keyframes: list[Keyframe]
    fps: float = 30.0
    seconds: float | None = None
    extra: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """``seconds``, or the last keyframe's time (at least one frame's worth)."""
        if self.seconds is not None:
            return float(self.seconds)
        return max(self.keyframes[-1].time - self.keyframes[0].time, 0.0)

    def frame_count(self, fps: float | None = None, seconds: float | None = None) -> int:
        """Frames = fps × seconds (at least 1)."""
        f = fps or self.fps
        s = self.duration if seconds is None else seconds
        return max(1, int(round(f * s)))

    def save(self, path: str | Path) -> Path:
        from rawfield._fs import atomic_path

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        doc = {"rawfield_path": VERSION, "fps": self.fps, "seconds": self.seconds, **self.extra,
               "keyframes": [k.to_json() for k in self.keyframes]}
        with atomic_path(path, ".json") as tmp:
            Path(tmp).write_text(json.dumps(doc, indent=2))
        return path


def _bad(path: Path, why: str) -> InvalidInputError:
    return InvalidInputError(f"path file: {why}", path=path,
                             hint="see rawfield.radiance.keyframes for the format (keyframes with time, c2w 3x4, "
                                  "width, height, fx, fy, cx, cy)")


def load_path(path: str | Path) -> CameraPath:
    """Read and check a path file (module doc) → :class:`CameraPath`. Raises a typed error naming the file
    for anything malformed (missing fields, a non-rigid ``c2w``, times not increasing, mixed null/number
    focus or white balance)."""
    path = Path(path)
    if not path.is_file():
        raise InvalidInputError("path file not found", path=path, hint="give RUN/paths/NAME.json, or spiral, "
                                                                       "interpolate, frame:I")
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _bad(path, f"not JSON ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("keyframes"), list) or not doc["keyframes"]:
        raise _bad(path, "no keyframes")
    keys = []
    for i, k in enumerate(doc["keyframes"]):
        try:
            c2w = np.asarray(k["c2w"], dtype=np.float64)
            kf = Keyframe(c2w[:3, :4], int(k["width"]), int(k["height"]), float(k["fx"]), float(k["fy"]),
                          float(k["cx"]), float(k["cy"]), float(k.get("time", i)), float(k.get("ev", 0.0)),
                          None if k.get("focus") is None else float(k["focus"]), float(k.get("aperture", 0.0)),
                          None if k.get("white_balance") is None else float(k["white_balance"]))
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise _bad(path, f"keyframe {i}: {exc!r}") from None
        r = kf.c2w[:, :3]
        if kf.c2w.shape != (3, 4) or not np.all(np.isfinite(kf.c2w)) or not np.allclose(r @ r.T, np.eye(3), atol=1e-4):
            raise _bad(path, f"keyframe {i}: c2w is not a finite rigid 3x4 pose")
        if kf.width < 1 or kf.height < 1 or kf.fx <= 0 or kf.fy <= 0:
            raise _bad(path, f"keyframe {i}: bad intrinsics")
        if (kf.focus is not None and kf.focus <= 0) or kf.aperture < 0 or (kf.white_balance is not None
                                                                            and kf.white_balance <= 0):
            raise _bad(path, f"keyframe {i}: focus, aperture and white balance must be positive")
        keys.append(kf)
    times = [k.time for k in keys]
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise _bad(path, "keyframe times must increase")
    for name in ("focus", "white_balance"):
        if len({getattr(k, name) is None for k in keys}) > 1:
            raise _bad(path, f"{name} is null on some keyframes and a number on others")
    fps = float(doc.get("fps", 30.0))
    seconds = doc.get("seconds")
    if not fps > 0 or (seconds is not None and not float(seconds) > 0):
        raise _bad(path, "fps and seconds must be positive")
    extra = {k: v for k, v in doc.items() if k not in ("rawfield_path", "fps", "seconds", "keyframes")}
    return CameraPath(keys, fps, None if seconds is None else float(seconds), extra)


@dataclass
class PathFrame:
    """One interpolated frame: its camera and look."""

    camera: Camera
    time: float
    ev: float
    focus: float | None
    aperture: float
    white_balance: float | None


def _pchip(t: np.ndarray, y: np.ndarray, at: np.ndarray) -> np.ndarray:
    if len(t) == 1:
        return np.repeat(y[:1], len(at), 0)
    from scipy.interpolate import PchipInterpolator

    return PchipInterpolator(t, y, axis=0, extrapolate=True)(np.clip(at, t[0], t[-1]))


def interpolate(path: CameraPath, times: np.ndarray) -> list[PathFrame]:
    """The path at ``times`` (seconds, clamped to the keyframes' span; module doc)."""
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, RotationSpline

    keys = path.keyframes
    t = np.array([k.time for k in keys])
    at = np.clip(np.asarray(times, dtype=np.float64), t[0], t[-1])
    rot = np.stack([k.c2w[:, :3] for k in keys])
    pos = np.stack([k.c2w[:, 3] for k in keys])
    if len(keys) == 1:
        rs = np.repeat(rot, len(at), 0)
        ps = np.repeat(pos, len(at), 0)
    else:
        rs = RotationSpline(t, Rotation.from_matrix(rot))(at).as_matrix()
        ps = CubicSpline(t, pos, axis=0, bc_type="natural")(at)
    intr = _pchip(t, np.array([[k.fx, k.fy, k.cx, k.cy] for k in keys]), at)
    ev = _pchip(t, np.array([k.ev for k in keys]), at)
    ap = np.maximum(_pchip(t, np.array([k.aperture for k in keys]), at), 0.0)
    focus = (None if keys[0].focus is None
             else 1.0 / np.maximum(_pchip(t, np.array([1.0 / k.focus for k in keys]), at), 1e-12))
    wb = (None if keys[0].white_balance is None
          else 1e6 / np.maximum(_pchip(t, np.array([1e6 / k.white_balance for k in keys]), at), 1e-6))
    w, h = keys[0].width, keys[0].height
    out = []
    for j in range(len(at)):
        c2w = np.concatenate([rs[j], ps[j][:, None]], 1)
        fx, fy, cx, cy = intr[j]
        out.append(PathFrame(Camera(w, h, float(fx), float(fy), float(cx), float(cy), c2w), float(at[j]),
                             float(ev[j]), None if focus is None else float(focus[j]), float(ap[j]),
                             None if wb is None else float(wb[j])))
    return out


def frame_times(path: CameraPath, fps: float | None = None, seconds: float | None = None) -> np.ndarray:
    """The times of the frames to render: fps × seconds frames from the first keyframe, the last one at the
    path's end (so a path's first and last keyframes are its first and last frames)."""
    n = path.frame_count(fps, seconds)
    t0 = path.keyframes[0].time
    span = path.duration if seconds is None else seconds
    return t0 + (np.linspace(0.0, span, n) if n > 1 else np.zeros(1))


def from_cameras(cams: list[Camera], fps: float = 30.0, **look) -> CameraPath:
    """A path whose keyframes are ``cams`` at times k/fps (a named path — spiral, interpolate, frame:I —
    written out as a file)."""
    keys = [Keyframe.from_camera(c, time=k / fps, **look) for k, c in enumerate(cams)]
    return CameraPath(keys, fps, None if len(cams) == 1 else (len(cams) - 1) / fps)


def angular_speed(frames: list[PathFrame]) -> np.ndarray:
    """Rotation angle (radians) between consecutive frames ``(len − 1,)``: a smoothness measure."""
    out = []
    for a, b in zip(frames, frames[1:], strict=False):
        r = a.camera.c2w[:, :3].T @ b.camera.c2w[:, :3]
        out.append(math.acos(float(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))))
    return np.asarray(out)
