"""Scenes to simulate captures of: a single image, or a multi-view set (NeRF ``transforms_*.json``).

Images are read with OpenImageIO; 8/16-bit files are taken as sRGB-encoded and decoded to linear,
float files (EXR) as linear. RGBA images are alpha-composited over ``background`` in linear light.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from rawfield.errors import InvalidInputError


@dataclass
class SceneView:
    """One view: linear sRGB radiance ``(3, H, W)``, its name, and (multi-view sets) the
    camera-to-world matrix and horizontal field of view from the transforms file."""

    name: str
    radiance: torch.Tensor
    camera_to_world: np.ndarray | None = None
    fov_x: float | None = None


def load_image(path: str | Path, *, background: float = 1.0, max_size: int | None = None) -> torch.Tensor:
    """Linear ``(3, H, W)`` float32 from an image file (see module doc)."""
    from rawfield.imageio import read_image
    from rawfield.isp.encode import decode

    path = Path(path)
    if not path.is_file():
        raise InvalidInputError("image not found", path=path, hint="check the path")
    pixels, _ = read_image(path)
    a = np.asarray(pixels)
    is_int = np.issubdtype(a.dtype, np.integer)
    x = torch.from_numpy(a.astype(np.float32) / (np.iinfo(a.dtype).max if is_int else 1.0)).permute(2, 0, 1)
    if x.shape[0] == 1:
        x = x.expand(3, -1, -1)
    alpha = x[3:4] if x.shape[0] == 4 else None
    rgb = x[:3].contiguous()
    if is_int:
        rgb = decode(rgb, "srgb")
    if alpha is not None:
        rgb = rgb * alpha + background * (1 - alpha)
    if max_size and max(rgb.shape[-2:]) > max_size:
        s = max_size / max(rgb.shape[-2:])
        size = (max(1, round(rgb.shape[-2] * s)), max(1, round(rgb.shape[-1] * s)))
        rgb = F.interpolate(rgb[None], size=size, mode="area")[0]
    return rgb.clamp_min(0).contiguous()


def load_scene(path: str | Path, *, frames: int | None = None, background: float = 1.0,
               max_size: int | None = None) -> list[SceneView]:
    """An image file → one view; a folder with ``transforms*.json`` (or that file) → its views in
    order (missing images are skipped); at most ``frames`` views."""
    path = Path(path)
    if path.is_file() and path.suffix.lower() != ".json":
        return [SceneView(path.stem, load_image(path, background=background, max_size=max_size))]
    tf = path if path.is_file() else next(iter(sorted(path.glob("transforms*.json"))), None)
    if tf is None:
        raise InvalidInputError("not an image and no transforms*.json in the folder", path=path,
                                hint="give an image file or a NeRF-style scene folder")
    meta = json.loads(tf.read_text())
    views = []
    for fr in meta.get("frames", []):
        img = (tf.parent / fr["file_path"])
        if img.suffix == "":
            img = img.with_suffix(".png")
        if not img.is_file():
            continue
        views.append(SceneView(img.stem, load_image(img, background=background, max_size=max_size),
                               np.asarray(fr.get("transform_matrix"), dtype=np.float64), meta.get("camera_angle_x")))
        if frames is not None and len(views) >= frames:
            break
    if not views:
        raise InvalidInputError("the transforms file lists no existing images", path=tf)
    return views
