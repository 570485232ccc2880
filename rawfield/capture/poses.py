"""Camera poses: estimated with pycolmap from previews the ISP makes from the raws themselves, or
imported from COLMAP models, ``transforms.json`` (instant-ngp / nerfstudio / Blender) and LLFF
``poses_bounds.npy``; then normalised, with near/far bounds from the sparse points.

Conventions: OpenCV cameras (x right, y down, z forward), ``c2w (N, 3, 4)`` camera-to-world,
intrinsics ``fx, fy, cx, cy`` in pixels of the image size stored with them (pixel centres at
integer + 0.5, as COLMAP), distortion ``k1, k2, p1, p2`` (Brown–Conrady). Conversions at the edge:
OpenGL/Blender ``c2w · diag(1, −1, −1, 1)``; LLFF's ``[down, right, back]`` columns → ``[right,
down, −back]``; COLMAP ``cam_from_world`` inverted.

Preview making (:func:`make_previews`): bilinear develop in linear light, each frame scaled by
1 / its relative exposure so a bracket matches, one brightness gain for the whole burst (median
99th percentile of the reference frame to 90%), area downsampling to ``max_size`` and a light Gaussian blur
(σ set from the measured noise) against low-light noise, sRGB 8-bit PNG. Structure from motion: SIFT, exhaustive
matching and incremental mapping (Schönberger & Frahm 2016, COLMAP), one shared camera.
"""

from __future__ import annotations

import json
import math
import shutil
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rawfield.errors import InvalidInputError, PoseEstimationError

OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass
class Poses:
    """Posed frames. ``names`` are file stems; arrays are per frame in the same order.

    Attributes:
        c2w: ``(N, 3, 4)`` OpenCV camera-to-world. sizes: ``(N, 2)`` width, height in pixels.
        intrinsics: ``(N, 4)`` fx, fy, cx, cy at ``sizes``. distortion: ``(N, 4)`` k1, k2, p1, p2.
        points: ``(M, 3)`` sparse scene points (None when the source has none).
        near, far: ray bounds in scene units (None when unknown).
        scale: scene units per source unit after :meth:`normalised` (1 before).
    """

    names: list[str]
    c2w: np.ndarray
    sizes: np.ndarray
    intrinsics: np.ndarray
    distortion: np.ndarray
    points: np.ndarray | None = None
    near: float | None = None
    far: float | None = None
    source: str = ""
    scale: float = 1.0
    stats: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def camera(self, i: int, width: int | None = None, height: int | None = None) -> dict:
        """Frame ``i``'s camera as a dict (``width height fx fy cx cy c2w distortion``), intrinsics
        rescaled to ``width × height`` when given (e.g. the training resolution)."""
        w0, h0 = (int(v) for v in self.sizes[i])
        w, h = width or w0, height or h0
        sx, sy = w / w0, h / h0
        fx, fy, cx, cy = self.intrinsics[i]
        return {"width": w, "height": h, "fx": fx * sx, "fy": fy * sy, "cx": cx * sx, "cy": cy * sy,
                "c2w": self.c2w[i].copy(), "distortion": tuple(float(v) for v in self.distortion[i])}

    def bounds(self, margin: float = 0.15) -> np.ndarray:
        """Axis-aligned box ``(2, 3)`` around the sparse points (0.5–99.5 percentiles, grown by
        ``margin`` of its size); a box around the cameras' look-at region without points."""
        if self.points is not None and len(self.points) >= 8:
            lo, hi = np.percentile(self.points, 0.5, 0), np.percentile(self.points, 99.5, 0)
        else:
            centres = self.c2w[:, :, 3]
            r = np.linalg.norm(centres - centres.mean(0), axis=1).mean() if len(centres) > 1 else 1.0
            lo, hi = centres.mean(0) - r, centres.mean(0) + r
        pad = (hi - lo) * margin + 1e-6
        return np.stack([lo - pad, hi + pad])

    def normalised(self, radius: float = 1.0) -> Poses:
        """Translate and scale so the sparse points (or the region the cameras look at) lie within
        ``radius`` of the origin (95th percentile distance); near/far from the points' depths."""
        if self.points is not None and len(self.points) >= 8:
            centre = np.median(self.points, 0)
            extent = np.percentile(np.linalg.norm(self.points - centre, axis=1), 95)
        else:
            centre = look_at_centre(self.c2w)
            extent = 0.5 * np.linalg.norm(self.c2w[:, :, 3] - centre, axis=1).mean()
        s = radius / max(float(extent), 1e-9)
        c2w = self.c2w.copy()
        c2w[:, :, 3] = (c2w[:, :, 3] - centre) * s
        pts = None if self.points is None else (self.points - centre) * s
        out = Poses(list(self.names), c2w, self.sizes.copy(), self.intrinsics.copy(), self.distortion.copy(), pts,
                    None if self.near is None else self.near * s, None if self.far is None else self.far * s,
                    self.source, self.scale * s, dict(self.stats))
        if pts is not None and len(pts) >= 8:
            out.near, out.far = out.depth_bounds()
        return out

    def depth_bounds(self) -> tuple[float, float]:
        """Near/far from the points' depths in every camera (1st/99th percentiles, ×0.8 / ×1.2)."""
        depths = []
        for c in self.c2w:
            z = (self.points - c[:, 3]) @ c[:, 2]
            depths.append(z[z > 0])
        z = np.concatenate(depths)
        return float(np.percentile(z, 1) * 0.8), float(np.percentile(z, 99) * 1.2)

    def subset(self, names: list[str]) -> Poses:
        idx = [self.index(n) for n in names]
        return Poses([self.names[i] for i in idx], self.c2w[idx], self.sizes[idx], self.intrinsics[idx],
                     self.distortion[idx], self.points, self.near, self.far, self.source, self.scale, dict(self.stats))

    def save(self, path: str | Path) -> Path:
        from rawfield._fs import atomic_path

        d = {"names": self.names, "c2w": self.c2w.tolist(), "sizes": self.sizes.tolist(),
             "intrinsics": self.intrinsics.tolist(), "distortion": self.distortion.tolist(),
             "points": None if self.points is None else np.round(self.points, 6).tolist(),
             "near": self.near, "far": self.far, "source": self.source, "scale": self.scale, "stats": self.stats}
        path = Path(path)
        with atomic_path(path, ".json") as tmp:
            Path(tmp).write_text(json.dumps(d))
        return path

    @classmethod
    def load(cls, path: str | Path) -> Poses:
        d = json.loads(Path(path).read_text())
        return cls(d["names"], np.asarray(d["c2w"]), np.asarray(d["sizes"], dtype=np.int64),
                   np.asarray(d["intrinsics"]), np.asarray(d["distortion"]),
                   None if d["points"] is None else np.asarray(d["points"]), d["near"], d["far"], d["source"],
                   d["scale"], d.get("stats", {}))


def look_at_centre(c2w: np.ndarray) -> np.ndarray:
    """Least-squares point closest to every camera's optical axis (the region they look at)."""
    a, b = np.zeros((3, 3)), np.zeros(3)
    for c in c2w:
        d = c[:, 2] / np.linalg.norm(c[:, 2])
        p = np.eye(3) - np.outer(d, d)
        a += p
        b += p @ c[:, 3]
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return c2w[:, :, 3].mean(0)


# ---------------------------------------------------------------------------------------- importers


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


def from_transforms(path: str | Path) -> Poses:
    """``transforms*.json`` (Blender / instant-ngp / nerfstudio; OpenGL axes): ``camera_angle_x``
    or ``fl_x/fl_y/cx/cy/w/h`` (top level or per frame), ``k1 k2 p1 p2``; frames whose image is
    missing are skipped with a warning; image sizes are read from the files when not given."""
    from rawfield._lazy import oiio

    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("transforms*.json"))
        if not found:
            raise InvalidInputError("no transforms*.json in the folder", path=path)
        path = found[0]
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"cannot read transforms file ({exc})", path=path) from None
    names, c2w, sizes, intr, dist, skipped = [], [], [], [], [], []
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
        names.append(img.stem)
        c2w.append((np.asarray(fr["transform_matrix"], dtype=np.float64) @ OPENGL_TO_OPENCV)[:3])
        sizes.append((int(w), int(h)))
        intr.append((fx, fy, float(get("cx") or w / 2), float(get("cy") or h / 2)))
        dist.append(tuple(float(get(k) or 0.0) for k in ("k1", "k2", "p1", "p2")))
    if skipped:
        warnings.warn(f"{path}: {len(skipped)} frame(s) skipped, image missing: {', '.join(skipped[:5])}"
                      + (" ..." if len(skipped) > 5 else ""), stacklevel=2)
    if not names:
        raise InvalidInputError("the transforms file lists no existing images", path=path)
    return Poses(names, np.stack(c2w), np.asarray(sizes, dtype=np.int64), np.asarray(intr), np.asarray(dist),
                 source="transforms", stats={"skipped": len(skipped)})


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


def load_poses(path: str | Path) -> Poses:
    """Any supported pose source: ``poses.json`` (ours), a COLMAP model folder, ``transforms*.json``
    (or a folder holding one), or ``poses_bounds.npy``."""
    path = Path(path)
    if path.is_file() and path.name == "poses_bounds.npy":
        return from_llff(path)
    if path.is_file() and path.suffix == ".json":
        head = json.loads(path.read_text())
        return Poses.load(path) if "c2w" in head else from_transforms(path)
    if path.is_dir():
        if any((path / f"cameras.{e}").is_file() for e in ("bin", "txt")):
            return from_colmap(path)
        for sub in ("sparse/0", "sparse"):
            if any((path / sub / f"cameras.{e}").is_file() for e in ("bin", "txt")):
                return from_colmap(path / sub)
        if (path / "poses_bounds.npy").is_file():
            return from_llff(path / "poses_bounds.npy")
        if list(path.glob("transforms*.json")):
            return from_transforms(path)
    raise InvalidInputError("no poses found", path=path,
                            hint="give a COLMAP model folder, a transforms.json or a poses_bounds.npy")


# ------------------------------------------------------------------------------------- estimation


def noise_sigma(img) -> float:
    """Noise standard deviation of an image ``(C, H, W)`` (Immerkær 1996: mean absolute response
    of a Laplacian-difference mask, × √(π/2) / 6), averaged over channels."""
    import torch
    import torch.nn.functional as F

    k = torch.tensor([[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]]).reshape(1, 1, 3, 3)
    r = F.conv2d(img[:, None].float(), k)
    return float(r.abs().mean()) * math.sqrt(math.pi / 2) / 6


def make_previews(burst, outdir: str | Path, *, max_size: int = 1000, blur_sigma: float | None = None,
                  target_noise: float = 0.01) -> list[Path]:
    """ISP previews of every frame for feature matching (see module doc) → ``outdir/<name>.png``.

    ``blur_sigma`` None: chosen per frame from its measured noise (:func:`noise_sigma` of the
    sRGB preview) so that about ``target_noise`` is left (a Gaussian of σ px divides white noise
    by 2√π·σ), between 0.5 and 3 px."""
    import torch
    import torch.nn.functional as F

    from rawfield.imageio import write_image
    from rawfield.isp.encode import encode
    from rawfield.isp.pipeline import develop, get_preset

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    cfg = get_preset("linear").replace(demosaic="bilinear", orient=False)
    gain, paths = None, []
    for frame, raw in zip(burst.frames, burst, strict=True):
        lin = torch.from_numpy(develop(raw, cfg, ev=-math.log2(frame.exposure))).permute(2, 0, 1)
        s = min(1.0, max_size / max(lin.shape[-2:]))
        if s < 1:
            size = (max(1, round(lin.shape[-2] * s)), max(1, round(lin.shape[-1] * s)))
            lin = F.interpolate(lin[None], size=size, mode="area")[0]
        if gain is None:  # one gain for the burst: the reference frame's 99th percentile → 0.9
            hi = float(torch.quantile(lin.mean(0).flatten()[::7], 0.99))
            gain = 0.9 / max(hi, 1e-6)
        img = encode((lin * gain).clamp(0, 1), "srgb")
        sigma = blur_sigma
        if sigma is None:
            sigma = min(max(noise_sigma(img) / (target_noise * 2 * math.sqrt(math.pi)), 0.5), 3.0)
        if sigma > 0:
            import kornia

            k = 2 * math.ceil(3 * sigma) + 1
            img = kornia.filters.gaussian_blur2d(img[None], (k, k), (sigma, sigma), "reflect")[0]
        u8 = (img.permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)
        paths.append(write_image(outdir / f"{frame.name}.png", u8))
    return paths


def run_sfm(images: str | Path, workdir: str | Path, *, single_camera: bool = True,
            camera_model: str = "SIMPLE_RADIAL", seed: int = 0, min_registered: float = 0.9, progress=None):
    """SIFT + exhaustive matching + incremental mapping (COLMAP) on the images in ``images``;
    writes ``workdir/database.db`` and ``workdir/sparse/0``. Returns the largest
    ``pycolmap.Reconstruction`` (None when nothing reconstructs); when fewer than
    ``min_registered`` of the images register, the mapping is retried with a relaxed initial pair."""
    import pycolmap

    workdir = Path(workdir)
    db, sparse = workdir / "database.db", workdir / "sparse"
    for p in (db, sparse):
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    sparse.mkdir(parents=True)
    pycolmap.set_random_seed(seed)
    pycolmap.logging.minloglevel = max(pycolmap.logging.minloglevel, 2)  # errors only: COLMAP's INFO is noise here
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    mode = pycolmap.CameraMode.SINGLE if single_camera else pycolmap.CameraMode.PER_IMAGE
    if progress is not None:
        progress("SIFT features")
    pycolmap.extract_features(db, images, camera_mode=mode, reader_options=reader)
    if progress is not None:
        progress("matching")
    pycolmap.match_exhaustive(db)
    n_images = sum(1 for p in Path(images).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".tif", ".tiff"))
    best = None
    # COLMAP's initial pair needs 16° of triangulation angle (wide photo collections); a handheld,
    # forward-facing burst may have less: retry the mapping (features and matches kept) relaxed.
    for angle, inliers in ((16.0, 100), (4.0, 50)):
        opts = pycolmap.IncrementalPipelineOptions()
        opts.min_model_size = 3
        opts.random_seed = seed
        opts.multiple_models = False
        opts.mapper.init_min_tri_angle = angle
        opts.mapper.init_min_num_inliers = inliers
        if progress is not None:
            progress(f"incremental mapping (initial pair ≥ {angle:g}°)")
        shutil.rmtree(sparse, ignore_errors=True)
        sparse.mkdir(parents=True)
        recs = pycolmap.incremental_mapping(db, images, sparse, opts)
        cand = max(recs.values(), key=lambda r: r.num_reg_images(), default=None)
        if cand is not None and (best is None or cand.num_reg_images() > best.num_reg_images()):
            best = cand
        if best is not None and best.num_reg_images() >= min_registered * n_images:
            break
    if best is not None:
        (sparse / "0").mkdir(exist_ok=True)
        best.write(str(sparse / "0"))
    return best


def estimate_poses(burst, workdir: str | Path, *, max_size: int = 1000, min_registered: float = 0.6,
                   camera_model: str = "SIMPLE_RADIAL", seed: int = 0, progress=None) -> Poses:
    """Poses of a :class:`~rawfield.capture.burst.Burst` from its own raws (module doc).

    Writes ``workdir/images/*.png`` (previews), ``workdir/database.db`` and the COLMAP model
    ``workdir/sparse/0``. Intrinsics are at the burst frames' resolution (previews rescaled back).

    Raises:
        PoseEstimationError: fewer than 3 frames, or fewer than ``min_registered`` of the frames
            (and fewer than 3) registered — naming the frames left out and what to try.
    """
    if len(burst) < 3:
        raise PoseEstimationError(f"{len(burst)} frame(s); structure from motion needs at least 3",
                                  path=burst.frames[0].path.parent if len(burst) else None,
                                  hint="capture 3 or more overlapping frames from different viewpoints")
    workdir = Path(workdir)
    images = workdir / "images"
    if images.exists():
        shutil.rmtree(images)

    def step(msg: str) -> None:
        if progress is not None:
            progress(msg)

    step(f"previews of {len(burst)} frames")
    make_previews(burst, images, max_size=max_size)
    rec = run_sfm(images, workdir, single_camera=True, camera_model=camera_model, seed=seed, progress=progress)
    names = burst.names
    registered = {Path(rec.images[i].name).stem for i in rec.reg_image_ids()} if rec is not None else set()
    missing = [n for n in names if n not in registered]
    if len(registered) < 3 or len(registered) < min_registered * len(names):
        raise PoseEstimationError(
            f"structure from motion registered {len(registered)} of {len(names)} frames"
            + (f"; not registered: {', '.join(missing[:8])}" + (" ..." if len(missing) > 8 else "") if missing else ""),
            path=burst.frames[0].path.parent,
            hint="frames need overlap and texture: capture more views with smaller steps, avoid blur, "
                 "try a larger --max-size, or import known poses (--poses COLMAP folder / transforms.json)")
    poses = from_colmap(rec, source="rawfield (pycolmap on ISP previews)")
    poses.stats["not_registered"] = missing
    # previews were downsampled: intrinsics back to the frame size
    for i, n in enumerate(poses.names):
        f = burst.frames[names.index(n)]
        sx, sy = f.width / poses.sizes[i][0], f.height / poses.sizes[i][1]
        poses.intrinsics[i] *= (sx, sy, sx, sy)
        poses.sizes[i] = (f.width, f.height)
    return poses
