"""Camera paths through the training cameras: a training view, the view between two, an
interpolated sequence (rotations slerped) or an LLFF-style spiral; a registry :data:`PATHS`.

Cameras are :class:`~rawfield.radiance.cameras.Camera` (OpenCV ``c2w (3, 4)``).
"""

from __future__ import annotations

import math

import numpy as np

from rawfield.capture.poses import look_at_centre
from rawfield.errors import InvalidInputError, unknown_method
from rawfield.radiance.cameras import Camera


def _slerp_c2w(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation, Slerp

    rots = Rotation.from_matrix(np.stack([a[:, :3], b[:, :3]]))
    r = Slerp([0, 1], rots)(t).as_matrix()
    return np.concatenate([r, ((1 - t) * a[:, 3] + t * b[:, 3])[:, None]], 1)


def _like(c: Camera, c2w: np.ndarray) -> Camera:
    """A render camera with ``c``'s intrinsics at pose ``c2w`` (all channels, reference gain)."""
    return Camera(c.width, c.height, c.fx, c.fy, c.cx, c.cy, c2w, c.distortion, None, 1.0)


def _index(arg: str | None, n: int, path: str) -> int:
    try:
        i = int(arg or "")
    except ValueError:
        i = -1
    if not 0 <= i < n:
        raise InvalidInputError(f"bad path {path!r}", hint=f"{path.split(':')[0]}:I with 0 <= I < {n}")
    return i


def frame_path(cams: list[Camera], arg: str | None, frames: int) -> list[Camera]:
    """``frame:I``: training camera I."""
    i = _index(arg, len(cams), f"frame:{arg}")
    return [_like(cams[i], cams[i].c2w)]


def between_path(cams: list[Camera], arg: str | None, frames: int) -> list[Camera]:
    """``between:I``: the novel view halfway between cameras I and I+1."""
    i = _index(arg, len(cams) - 1, f"between:{arg}")
    return [_like(cams[i], _slerp_c2w(cams[i].c2w, cams[i + 1].c2w, 0.5))]


def interpolate_path(cams: list[Camera], arg: str | None, frames: int) -> list[Camera]:
    """``interpolate``: ``frames`` views along the training cameras in order, rotations slerped."""
    out = []
    for k in range(frames):
        u = k / max(frames - 1, 1) * (len(cams) - 1)
        i = min(int(u), len(cams) - 2) if len(cams) > 1 else 0
        out.append(_like(cams[i], _slerp_c2w(cams[i].c2w, cams[min(i + 1, len(cams) - 1)].c2w, u - i)))
    return out


def spiral_path(cams: list[Camera], arg: str | None, frames: int) -> list[Camera]:
    """``spiral``: around the mean pose (LLFF-style), radius from the cameras' spread, looking at
    the point they all look at."""
    c2ws = np.stack([c.c2w for c in cams])
    centre = c2ws[:, :, 3].mean(0)
    target = look_at_centre(c2ws)
    spread = np.percentile(np.abs(c2ws[:, :, 3] - centre), 70, 0)
    down = c2ws[:, :, 1].mean(0)
    out = []
    for k in range(frames):
        a = 2 * math.pi * k / frames
        pos = centre + spread * np.array([math.cos(a), math.sin(a) * 0.5, math.sin(a)])
        fwd = (target - pos) / np.linalg.norm(target - pos)
        right = np.cross(down, fwd)
        right /= np.linalg.norm(right)
        out.append(_like(cams[0], np.stack([right, np.cross(fwd, right), fwd, pos], 1)))
    return out


PATHS = {"frame": frame_path, "between": between_path, "interpolate": interpolate_path, "spiral": spiral_path}
"""Path name → ``f(cameras, argument or None, frames) -> cameras``; named ``NAME`` or ``NAME:ARG``."""


def camera_path(cams: list[Camera], path: str, frames: int = 30) -> list[Camera]:
    """The cameras of ``path`` (``frame:I``, ``between:I``, ``interpolate``, ``spiral``; see :data:`PATHS`)."""
    name, _, arg = path.partition(":")
    if name not in PATHS:
        raise unknown_method("camera path", path, ["frame:I", "between:I", "interpolate", "spiral"])
    return PATHS[name](cams, arg or None, frames)
