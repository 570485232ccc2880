"""Pose importers, one per format, behind a registry that detects the format of a path.

:data:`FORMATS` maps a name to ``(detect(path) -> bool, read(path) -> Poses)``; :func:`load_poses`
tries them in order. Formats: ``poses`` (our ``poses.json``), ``colmap`` (a sparse model folder
or a scene folder holding ``sparse/0``), ``llff`` (``poses_bounds.npy``), ``transforms``
(Blender / instant-ngp / nerfstudio ``transforms*.json``, OpenGL axes). :func:`read_transforms`
is the one parser of ``transforms.json`` (also used by :mod:`rawfield.sim.sources`).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rawfield.capture.poses.model import OPENGL_TO_OPENCV, Poses
from rawfield.errors import InvalidInputError, PoseEstimationError

_COLMAP_MODELS = {  # model → (fx, fy, cx, cy, k1, k2, p1, p2) as indices into params (None: 0)
    "SIMPLE_PINHOLE": (0, 0, 1, 2, None, None, None, None),
    "PINHOLE": (0, 1, 2, 3, None, None, None, None),
    "SIMPLE_RADIAL": (0, 0, 1, 2, 3, None, None, None),
    "RADIAL": (0, 0, 1, 2, 3, 4, None, None),
    "OPENCV": (0, 1, 2, 3, 4, 5, 6, 7),
}


def from_colmap(model, *, source: str = "colmap") -> Poses:
    """A COLMAP sparse model (folder with cameras/images/points3D .bin or .txt, or a
    ``pycolmap.Reconstruction``): registered images sorted by name, their sparse points."""
    import pycolmap

    if not isinstance(model, pycolmap.Reconstruction):
        path = Path(model)
        if not path.is_dir() or not any((path / f"cameras.{e}").is_file() for e in ("bin", "txt")):
            raise InvalidInputError("not a COLMAP sparse model (no cameras.bin/.txt)", path=path,
                                    hint="give the folder that holds cameras, images and points3D (e.g. sparse/0)")
        model = pycolmap.Reconstruction(str(path))
    images = sorted((model.images[i] for i in model.reg_image_ids()), key=lambda im: im.name)
    names, c2w, sizes, intr, dist = [], [], [], [], []
    for im in images:
        cam = model.cameras[im.camera_id]
        idx = _COLMAP_MODELS.get(cam.model_name)
        if idx is None:
            raise InvalidInputError(f"COLMAP camera model {cam.model_name} is not supported",
                                    hint=f"use one of {', '.join(_COLMAP_MODELS)} or undistort the images first")
        p = np.asarray(cam.params, dtype=np.float64)
        vals = [0.0 if j is None else float(p[j]) for j in idx]
        w2c = np.vstack([im.cam_from_world().matrix(), [0, 0, 0, 1]])
        names.append(Path(im.name).stem)
        c2w.append(np.linalg.inv(w2c)[:3])
        sizes.append((cam.width, cam.height))
        intr.append(vals[:4])
        dist.append(vals[4:])
    if not names:
        raise PoseEstimationError("the COLMAP model has no registered images")
    pts = np.array([p.xyz for p in model.points3D.values()]) if model.num_points3D() else None
    stats = {"registered": len(names), "points": int(model.num_points3D()),
             "mean_reprojection_error_px": float(model.compute_mean_reprojection_error())}
    return Poses(names, np.stack(c2w), np.asarray(sizes, dtype=np.int64), np.asarray(intr), np.asarray(dist), pts,
                 source=source, stats=stats)


def read_transforms(path: str | Path) -> tuple[Path, list[dict]]:
    """Parse ``transforms*.json`` (Blender / instant-ngp / nerfstudio; OpenGL axes), the one parser
    of the format. ``path`` is the file or a folder holding one. Returns the file and one record per
    frame whose image exists: ``image`` (path), ``c2w (3, 4)`` OpenCV, ``width height fx fy cx cy``
    (pixels; from ``fl_x/fl_y/cx/cy/w/h`` or ``camera_angle_x/_y``, top level or per frame; the size
    read from the image header when not given) and ``distortion (k1, k2, p1, p2)``.
    Frames whose image is missing are skipped with a warning."""
    from rawfield._lazy import oiio

    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("transforms*.json"))
        if not found:
            raise InvalidInputError("no transforms*.json in the folder", path=path,
                                    hint="give a NeRF-style scene folder or the transforms file itself")
        path = found[0]
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"cannot read transforms file ({exc})", path=path) from None
    frames, skipped = [], []
    for fr in meta.get("frames", []):
        img = path.parent / fr["file_path"]
        if img.suffix == "" and not img.is_file():
            img = img.with_suffix(".png")
        if not img.is_file():
            skipped.append(fr["file_path"])
            continue
        get = {**meta, **fr}.get
        w, h = get("w"), get("h")
        if w is None or h is None:
            inp = oiio().ImageInput.open(str(img))
            w, h = inp.spec().width, inp.spec().height
            inp.close()
        if get("fl_x") is not None:
            fx = float(get("fl_x"))
            fy = float(get("fl_y") or fx)
        elif get("camera_angle_x") is not None:
            fx = 0.5 * w / math.tan(0.5 * float(get("camera_angle_x")))
            fy = 0.5 * h / math.tan(0.5 * float(get("camera_angle_y"))) if get("camera_angle_y") else fx
        else:
            raise InvalidInputError("no focal length (fl_x or camera_angle_x)", path=path)
        frames.append({"image": img, "width": int(w), "height": int(h), "fx": fx, "fy": fy,
                       "cx": float(get("cx") or w / 2), "cy": float(get("cy") or h / 2),
                       "c2w": (np.asarray(fr["transform_matrix"], dtype=np.float64) @ OPENGL_TO_OPENCV)[:3],
                       "distortion": tuple(float(get(k) or 0.0) for k in ("k1", "k2", "p1", "p2"))})
    if skipped:
        warnings.warn(f"{path}: {len(skipped)} frame(s) skipped, image missing: {', '.join(skipped[:5])}"
                      + (" ..." if len(skipped) > 5 else ""), stacklevel=2)
    if not frames:
        raise InvalidInputError("the transforms file lists no existing images", path=path)
    return path, frames


def from_transforms(path: str | Path) -> Poses:
    """Poses of a ``transforms*.json`` (see :func:`read_transforms`)."""
    path, frames = read_transforms(path)
    return Poses([f["image"].stem for f in frames], np.stack([f["c2w"] for f in frames]),
                 np.asarray([(f["width"], f["height"]) for f in frames], dtype=np.int64),
                 np.asarray([(f["fx"], f["fy"], f["cx"], f["cy"]) for f in frames]),
                 np.asarray([f["distortion"] for f in frames]), source="transforms",
                 stats={"skipped": len(json.loads(path.read_text()).get("frames", [])) - len(frames)})


def from_llff(path: str | Path, image_names: list[str] | None = None) -> Poses:
    """LLFF ``poses_bounds.npy`` ``(N, 17)``: ``[R | t | (h, w, f)]`` with columns ``[down, right,
    back]`` and per-image near/far; names from ``image_names`` or the sorted ``images/`` folder."""
    path = Path(path)
    try:
        pb = np.load(path)
    except (OSError, ValueError) as exc:
        raise InvalidInputError(f"cannot read poses_bounds.npy ({exc})", path=path) from None
    if pb.ndim != 2 or pb.shape[1] != 17:
        raise InvalidInputError(f"expected (N, 17), got {pb.shape}", path=path)
    m = pb[:, :15].reshape(-1, 3, 5)
    if image_names is None:
        folder = path.parent / "images"
        image_names = sorted(p.stem for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []
        if len(image_names) != len(pb):
            image_names = [f"{i:03d}" for i in range(len(pb))]
    down, right, back, t = m[:, :, 0], m[:, :, 1], m[:, :, 2], m[:, :, 3]
    c2w = np.stack([right, down, -back, t], -1)
    h, w, f = m[:, 0, 4], m[:, 1, 4], m[:, 2, 4]
    intr = np.stack([f, f, w / 2, h / 2], -1)
    return Poses(list(image_names), c2w, np.stack([w, h], -1).astype(np.int64), intr, np.zeros((len(pb), 4)),
                 near=float(pb[:, 15].min()) * 0.9, far=float(pb[:, 16].max()) * 1.1, source="llff")


def _is_colmap(path: Path) -> bool:
    return path.is_dir() and any((path / f"cameras.{e}").is_file() for e in ("bin", "txt"))


def _colmap_dir(path: Path) -> Path | None:
    for p in (path, path / "sparse" / "0", path / "sparse"):
        if _is_colmap(p):
            return p
    return None


def _transforms_file(path: Path) -> bool:
    if path.is_file():
        return path.suffix == ".json" and "c2w" not in json.loads(path.read_text())
    return path.is_dir() and bool(list(path.glob("transforms*.json")))


def _llff_file(path: Path) -> Path | None:
    p = path if path.is_file() else path / "poses_bounds.npy"
    return p if p.is_file() and p.name == "poses_bounds.npy" else None


FORMATS: dict[str, tuple[Callable[[Path], bool], Callable[[Path], Poses]]] = {
    "poses": (lambda p: p.is_file() and p.suffix == ".json" and "c2w" in json.loads(p.read_text()), Poses.load),
    "colmap": (lambda p: _colmap_dir(p) is not None, lambda p: from_colmap(_colmap_dir(p))),
    "llff": (lambda p: _llff_file(p) is not None, lambda p: from_llff(_llff_file(p))),
    "transforms": (_transforms_file, from_transforms),
}
"""Pose formats in detection order: name → (detect, read)."""


def detect_format(path: str | Path) -> str:
    """The name in :data:`FORMATS` of the pose source at ``path`` (raises when none matches)."""
    path = Path(path)
    for name, (detect, _) in FORMATS.items():
        if detect(path):
            return name
    raise InvalidInputError("no poses found", path=path,
                            hint="give a COLMAP model folder, a transforms.json or a poses_bounds.npy")


def load_poses(path: str | Path) -> Poses:
    """Any supported pose source (:data:`FORMATS`): ``poses.json`` (ours), a COLMAP model folder
    (or a folder holding ``sparse/0``), ``transforms*.json`` (or a folder holding one), or
    ``poses_bounds.npy`` (or a folder holding one)."""
    path = Path(path)
    return FORMATS[detect_format(path)][1](path)
