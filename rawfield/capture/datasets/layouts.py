"""Readers of scene layouts behind a detecting registry (:data:`LAYOUTS`); see the package doc.

Where the multinerf raw loader is weak, these read more: any Bayer order, per-channel black and the
visible area come from the DNG itself (:func:`rawfield.capture.raw.read_raw`, which also
interpolates ColorMatrix1/2 by the as-shot CCT in develop) rather than assuming RGGB, one black and
ColorMatrix2 = D65; shutter speeds as "1/N", decimals or long exposures ("2", '2"').
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rawfield.capture.burst import RAW_EXTENSIONS, Burst
from rawfield.capture.datasets.model import Dataset, DatasetFrame
from rawfield.capture.metadata import parse_shutter
from rawfield.capture.poses.formats import _colmap_dir, from_colmap, from_llff, read_transforms
from rawfield.capture.poses.model import Poses
from rawfield.errors import InvalidInputError, SceneError

IMAGE_EXTENSIONS = frozenset(".png .jpg .jpeg .exr .tif .tiff".split())


def _kind(path: Path) -> str | None:
    ext = path.suffix.lower()
    return "raw" if ext in RAW_EXTENSIONS else "image" if ext in IMAGE_EXTENSIONS else None


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and _kind(p)) if folder.is_dir() else []


def _num(v) -> float | None:
    """An exiftool value: a number, a numeric string, or the first of space-separated numbers."""
    if v is None:
        return None
    if isinstance(v, int | float):
        return float(v)
    if isinstance(v, list) and v:
        return _num(v[0])
    try:
        return float(str(v).split()[0])
    except (ValueError, IndexError):
        return None


def read_exiftool_json(path: str | Path) -> dict:
    """The capture settings in an exiftool JSON (``exiftool -json X.dng > X.json``: a one-element
    list, or a dict): ``shutter`` (s, from ``ShutterSpeed`` or ``ExposureTime``: numbers or
    "1/N", decimals, '2"'), ``iso``, ``f_number``, ``black_level`` (list, from space-separated
    strings), ``white_level``; missing keys are None. Raises :class:`SceneError` naming the file."""
    path = Path(path)
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SceneError(f"cannot read exiftool JSON ({exc})", path=path,
                         hint="write it with: exiftool -json FRAME.dng > FRAME.json") from None
    if isinstance(meta, list):
        if len(meta) != 1 or not isinstance(meta[0], dict):
            raise SceneError(f"expected a one-element list, got {len(meta)} element(s)", path=path)
        meta = meta[0]
    if not isinstance(meta, dict):
        raise SceneError("expected an exiftool record (a dict or a one-element list)", path=path)
    shutter = meta.get("ShutterSpeed", meta.get("ExposureTime"))
    try:
        shutter = None if shutter is None else parse_shutter(shutter)
    except InvalidInputError as exc:
        raise SceneError(exc.message, path=path, hint=exc.hint) from None
    black = meta.get("BlackLevel")
    black = None if black is None else [float(x) for x in str(black).split()] if isinstance(black, str) else (
        [float(x) for x in black] if isinstance(black, list) else [float(black)])
    f_number = _num(meta.get("FNumber", meta.get("Aperture")))
    return {"shutter": shutter, "iso": _num(meta.get("ISO")), "f_number": f_number, "black_level": black,
            "white_level": _num(meta.get("WhiteLevel"))}


def _matched(root: Path, frames: list[DatasetFrame], poses: Poses, pose_file: Path) -> Poses:
    """``poses`` restricted to and ordered like ``frames``; a pose without a file, or a file without
    a pose, is a :class:`SceneError` naming it."""
    names = [f.name for f in frames]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise SceneError(f"two frames share the stem {dup[0]!r}", path=root, hint="rename one of them")
    orphans = [n for n in poses.names if n not in names]
    if orphans:
        raise SceneError(f"{len(orphans)} pose(s) without a file, e.g. {orphans[0]!r}", path=pose_file,
                         hint="put the missing frames in the scene or remove their poses")
    missing = [f for f in frames if f.name not in poses.names]
    if missing:
        raise SceneError("frame without a pose", path=missing[0].path,
                         hint=f"remove it from the scene or re-run structure from motion ({len(missing)} unposed)")
    return poses.subset(names)


def _with_exif(frames: list[DatasetFrame]) -> None:
    """Check that raw frames share one camera and size (a :class:`SceneError` naming the odd file)
    and fill each frame's shutter / ISO / f-number from its EXIF where the layout gave none."""
    raws = [f for f in frames if f.kind == "raw"]
    if not raws:
        return
    if len(raws) != len(frames):
        raise SceneError("the scene mixes raw and image frames", path=next(f for f in frames if f.kind != "raw").path,
                         hint="a scene holds raw files or image files, not both")
    try:
        burst = Burst.from_files([f.path for f in raws])
    except InvalidInputError as exc:
        raise SceneError(exc.message, path=exc.path, hint=exc.hint) from None
    by_path = {fr.path: fr.metadata for fr in burst.frames}
    for f in raws:
        md = by_path[f.path]
        f.shutter = f.shutter if f.shutter is not None else md.exposure_time
        f.iso = f.iso if f.iso is not None else md.iso
        f.f_number = f.f_number if f.f_number is not None else md.f_number


# --------------------------------------------------------------------------------------- readers


def _is_rawnerf(root: Path) -> bool:
    raw = root / "raw"
    return raw.is_dir() and any(p.suffix.lower() == ".dng" for d in (raw, raw / "train") if d.is_dir()
                                for p in d.iterdir())


def read_rawnerf(root: Path) -> Dataset:
    """A RawNeRF / multinerf raw scene (see the package doc; test scenes: :func:`_test_scene_poses`)."""
    raw = root / "raw"
    splits = {"train": raw / "train", "test": raw / "test"} if (raw / "train").is_dir() else {"train": raw}
    frames = []
    for split, folder in splits.items():
        for dng in (p for p in _files(folder) if p.suffix.lower() == ".dng"):
            js = dng.with_suffix(".json")
            if not js.is_file():
                raise SceneError("raw frame without its exiftool JSON", path=dng,
                                 hint=f"write it with: exiftool -json {dng.name} > {js.name}")
            e = read_exiftool_json(js)
            frames.append(DatasetFrame(dng.stem, dng, "raw", split, e["shutter"], e["iso"], e["f_number"]))
    cdir = _colmap_dir(root)
    if cdir is None:
        raise SceneError("a RawNeRF scene needs its COLMAP model (sparse/0)", path=root,
                         hint="run COLMAP on the previews (images/) or use `rawfield poses`")
    colmap = from_colmap(cdir)
    if "test" in splits:
        poses = _test_scene_poses(root, frames, colmap, cdir)
    else:
        poses = _matched(root, frames, colmap, cdir)
    pb = root / "poses_bounds.npy"
    notes = []
    if pb.is_file():
        b = np.load(pb)
        poses.near, poses.far = float(b[:, 15].min()), float(b[:, 16].max())
        notes.append("near/far from poses_bounds.npy")
    _with_exif(frames)
    gt = root / "hdrplus_test" / "merged.dng"
    return Dataset(root, "rawnerf", frames, poses, gt if gt.is_file() else None, notes)


def _test_scene_poses(root: Path, frames: list[DatasetFrame], colmap: Poses, cdir: Path) -> Poses:
    """multinerf's test scenes: the first COLMAP image (by name) is a copy of the held-out view,
    shared by every ``raw/test`` frame (a burst from one pose, merged into the ground truth); the
    other COLMAP images pose ``raw/train`` by stem. A first image that names a training frame poses
    that frame as well."""
    train = [f for f in frames if f.split == "train"]
    test = [f for f in frames if f.split == "test"]
    first = colmap.names[0]
    keep = [n for n in colmap.names if n != first or any(f.name == first for f in train)]
    tp = _matched(root, train, colmap.subset(keep), cdir)
    i, k = colmap.index(first), len(test)

    def rep(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a[[colmap.index(n) for n in tp.names]], np.repeat(a[i : i + 1], k, 0)])

    return Poses(tp.names + [f.name for f in test], rep(colmap.c2w), rep(colmap.sizes), rep(colmap.intrinsics),
                 rep(colmap.distortion), colmap.points, source=colmap.source, stats=dict(colmap.stats))


def _is_transforms(root: Path) -> bool:
    return bool(list(root.glob("transforms*.json")))


def read_transforms_scene(root: Path) -> Dataset:
    """nerfstudio / instant-ngp / Blender ``transforms*.json``: ``transforms.json`` or
    ``transforms_train.json`` frames train, ``transforms_test.json`` frames are held out
    (``transforms_val.json`` is not read). A stem used in both splits gets a ``test_`` prefix."""
    files = {"train": root / "transforms.json"}
    if not files["train"].is_file():
        files = {s: root / f"transforms_{s}.json" for s in ("train", "test")
                 if (root / f"transforms_{s}.json").is_file()}
    if "train" not in files:
        raise SceneError("no transforms.json or transforms_train.json", path=root)
    frames, recs = [], []
    for split, f in files.items():
        _, records = read_transforms(f, strict=True)
        for r in records:
            name = r["image"].stem
            if split == "test" and any(fr.name == name for fr in frames):
                name = f"test_{name}"
            kind = _kind(r["image"])
            if kind is None:
                raise SceneError(f"{r['image'].name} is neither a raw nor an image file", path=f)
            frames.append(DatasetFrame(name, r["image"], kind, split))
            recs.append(r)
    poses = Poses([f.name for f in frames], np.stack([r["c2w"] for r in recs]),
                  np.asarray([(r["width"], r["height"]) for r in recs], dtype=np.int64),
                  np.asarray([(r["fx"], r["fy"], r["cx"], r["cy"]) for r in recs]),
                  np.asarray([r["distortion"] for r in recs]), source="transforms")
    _with_exif(frames)
    return Dataset(root, "transforms", frames, poses)


def _is_colmap(root: Path) -> bool:
    return _colmap_dir(root) is not None and root != _colmap_dir(root) and bool(_files(root / "images"))


def read_colmap_scene(root: Path) -> Dataset:
    """``sparse/0`` (or ``sparse``) + ``images/``: every image needs a registered pose and every
    registered image a file (matched by stem; raw files allowed)."""
    cdir = _colmap_dir(root)
    frames = [DatasetFrame(p.stem, p, _kind(p)) for p in _files(root / "images")]
    poses = _matched(root, frames, from_colmap(cdir), cdir)
    _with_exif(frames)
    return Dataset(root, "colmap", frames, poses)


def _llff_images(root: Path, size: int | None = None) -> Path | None:
    """The first of ``images/``, ``images_N/`` that holds images; with ``size``, the folder whose images'
    longer side is ``size`` px, else the smallest one still larger (read as it is, or area-resized)."""
    folders = [d for d in [root / "images", *sorted(root.glob("images_*"))] if _files(d)]
    if not folders:
        return None
    if size:
        from rawfield.imageio import image_size

        longer = {d: max(image_size(_files(d)[0])) for d in folders}
        exact = [d for d in folders if longer[d] == size]
        larger = sorted((d for d in folders if longer[d] > size), key=lambda d: longer[d])
        return (exact or larger or folders)[0]
    return folders[0]


def _is_llff(root: Path) -> bool:
    return (root / "poses_bounds.npy").is_file() and _llff_images(root) is not None


def read_llff(root: Path, size: int | None = None) -> Dataset:
    """``poses_bounds.npy`` + the first of ``images/``, ``images_N/`` that holds images (with ``size``: the
    one at that longer side, :func:`_llff_images`; the poses' intrinsics are at the original size and
    rescale to the files'); one pose row per file, in sorted file order."""
    folder = _llff_images(root, size)
    files = _files(folder)
    pb = root / "poses_bounds.npy"
    n = len(np.load(pb))
    if n != len(files):
        raise SceneError(f"{n} poses for {len(files)} images in {folder.name}/", path=pb,
                         hint="LLFF pairs pose row i with the i-th image in sorted order: make the counts equal")
    frames = [DatasetFrame(p.stem, p, _kind(p)) for p in files]
    poses = from_llff(pb, [f.name for f in frames])
    _with_exif(frames)
    return Dataset(root, "llff", frames, poses)


def _is_raws(root: Path) -> bool:
    return root.is_dir() and any(_kind(p) == "raw" for p in root.iterdir())


def read_raws(root: Path) -> Dataset:
    """A plain folder of raw files without poses (structure from motion estimates them)."""
    frames = [DatasetFrame(p.stem, p, "raw") for p in _files(root) if _kind(p) == "raw"]
    _with_exif(frames)
    return Dataset(root, "raws", frames, None)


LAYOUTS: dict[str, tuple[Callable[[Path], bool], Callable[[Path], Dataset]]] = {
    "rawnerf": (_is_rawnerf, read_rawnerf),
    "transforms": (_is_transforms, read_transforms_scene),
    "colmap": (_is_colmap, read_colmap_scene),
    "llff": (_is_llff, read_llff),
    "raws": (_is_raws, read_raws),
}
"""Scene layouts in detection order: name → (detect(folder), read(folder))."""


def detect_layout(path: str | Path) -> str:
    """The first layout of :data:`LAYOUTS` that ``path`` (a scene folder) matches."""
    root = Path(path)
    if not root.is_dir():
        raise SceneError("not a folder", path=root, hint="give the scene folder")
    for name, (detect, _) in LAYOUTS.items():
        if detect(root):
            return name
    raise SceneError("no raw files and no scene layout in the folder", path=root,
                     hint="expected raw/ + sparse/0 (RawNeRF), transforms*.json, sparse/0 + images/ (COLMAP), "
                          "poses_bounds.npy + images/ (LLFF), or a folder of raw files")


def load_dataset(path: str | Path, layout: str | None = None, *, size: int | None = None) -> Dataset:
    """Read the scene at ``path`` in ``layout`` (None: detected, :func:`detect_layout`); ``size``: an LLFF
    scene's images from its ``images_N/`` folder at that longer side where it has one."""
    root = Path(path)
    name = layout or detect_layout(root)
    if name not in LAYOUTS:
        from rawfield.errors import unknown_method

        raise unknown_method("layout", name, list(LAYOUTS))
    ds = read_llff(root, size) if name == "llff" and size else LAYOUTS[name][1](root)
    if not ds.frames:
        raise SceneError("the scene holds no frames", path=root)
    if not ds.names("train"):
        raise SceneError("the scene holds no training frames", path=root)
    return ds
