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

from rawfield.capture.burst import RAW_EXTENSIONS
from rawfield.capture.poses.model import OPENGL_TO_OPENCV, Poses
from rawfield.errors import InvalidInputError, PoseEstimationError, SceneError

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


def read_transforms(path: str | Path, *, strict: bool = False) -> tuple[Path, list[dict]]:
    """Parse ``transforms*.json`` (Blender / instant-ngp / nerfstudio; OpenGL axes), the one parser
    of the format. ``path`` is the file or a folder holding one. Returns the file and one record per
    frame whose image exists: ``image`` (path), ``c2w (3, 4)`` OpenCV, ``width height fx fy cx cy``
    (pixels; from ``fl_x/fl_y/cx/cy/w/h`` or ``camera_angle_x/_y``, top level or per frame; the size
    read from the image header when not given) and ``distortion (k1, k2, p1, p2)``.
    Frames whose image is missing are skipped with a warning (``strict``: an error naming it).
    ``file_path`` may name a raw file (a DNG): its size is then read from the raw header."""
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
            if strict:
                raise SceneError(f"frame {fr['file_path']!r} has a pose but no file", path=path,
                                        hint=f"put {img.name} beside the transforms file or drop the frame")
            skipped.append(fr["file_path"])
            continue
        get = {**meta, **fr}.get
        w, h = get("w"), get("h")
        if (w is None or h is None) and img.suffix.lower() in RAW_EXTENSIONS:
            from rawfield.capture.raw import read_raw_header

            hd = read_raw_header(img)
            w, h = hd.width, hd.height
        elif w is None or h is None:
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


# --------------------------------------------------------------------------------------- writers


def to_colmap(poses: Poses, folder: str | Path, files: list[str] | None = None) -> Path:
    """Write ``poses`` as a COLMAP sparse model (``cameras/images/points3D.bin``, one PINHOLE or
    OPENCV camera per frame) through pycolmap. ``files`` are the image names stored in the model
    (default ``<name>.png``); the sparse points, if any, are written without tracks."""
    import pycolmap

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rec = pycolmap.Reconstruction()
    for i, name in enumerate(poses.names):
        (w, h), (fx, fy, cx, cy), dist = poses.sizes[i], poses.intrinsics[i], poses.distortion[i]
        model, params = (("PINHOLE", [fx, fy, cx, cy]) if not np.any(dist)
                         else ("OPENCV", [fx, fy, cx, cy, *dist]))
        rec.add_camera_with_trivial_rig(pycolmap.Camera(model=model, width=int(w), height=int(h),
                                                        params=[float(p) for p in params], camera_id=i + 1))
        w2c = np.linalg.inv(np.vstack([poses.c2w[i], [0, 0, 0, 1]]))
        image = pycolmap.Image(name=files[i] if files else f"{name}.png", camera_id=i + 1, image_id=i + 1)
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(w2c[:3, :3]), w2c[:3, 3]))
    for p in [] if poses.points is None else poses.points:
        rec.add_point3D(np.asarray(p, dtype=np.float64), pycolmap.Track(), np.zeros(3, dtype=np.uint8))
    rec.write(str(folder))
    return folder


def to_llff(poses: Poses, path: str | Path, near: float | None = None, far: float | None = None) -> Path:
    """Write ``poses_bounds.npy`` ``(N, 17)`` in LLFF's ``[down, right, back]`` axes (one focal per
    frame: ``fx``); near/far per frame from the arguments or ``poses.near/far``."""
    near = near if near is not None else poses.near
    far = far if far is not None else poses.far
    if near is None or far is None:
        raise InvalidInputError("LLFF needs near/far bounds", hint="give near= and far=")
    r, t = poses.c2w[:, :, :3], poses.c2w[:, :, 3]
    hwf = np.stack([poses.sizes[:, 1], poses.sizes[:, 0], poses.intrinsics[:, 0]], -1)
    m = np.concatenate([r[:, :, 1:2], r[:, :, 0:1], -r[:, :, 2:3], t[..., None], hwf[:, :, None]], -1)
    out = np.concatenate([m.reshape(len(poses), 15), np.tile([near, far], (len(poses), 1))], 1)
    path = Path(path)
    np.save(path, out)
    return path


def to_transforms(poses: Poses, path: str | Path, files: list[str], extra: dict | None = None) -> Path:
    """Write a nerfstudio-style ``transforms.json`` (OpenGL axes, per-frame ``fl_x fl_y cx cy w h``
    and distortion) whose ``file_path``s are ``files`` (relative to the file's folder; DNGs
    allowed). ``extra`` is merged into the top level (e.g. a record of how the frames were made)."""
    frames = []
    for i, f in enumerate(files):
        (w, h), (fx, fy, cx, cy), (k1, k2, p1, p2) = poses.sizes[i], poses.intrinsics[i], poses.distortion[i]
        c2w = np.vstack([poses.c2w[i], [0, 0, 0, 1]]) @ OPENGL_TO_OPENCV  # the matrix is its own inverse
        frames.append({"file_path": f, "transform_matrix": c2w.tolist(), "w": int(w), "h": int(h), "fl_x": float(fx),
                       "fl_y": float(fy), "cx": float(cx), "cy": float(cy), "k1": float(k1), "k2": float(k2),
                       "p1": float(p1), "p2": float(p2)})
    path = Path(path)
    path.write_text(json.dumps({**(extra or {}), "camera_model": "OPENCV", "frames": frames}, indent=1))
    return path
