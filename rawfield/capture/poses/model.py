"""The :class:`Poses` model: posed frames in OpenCV conventions, normalisation and near/far bounds.

Conventions: OpenCV cameras (x right, y down, z forward), ``c2w (N, 3, 4)`` camera-to-world,
intrinsics ``fx, fy, cx, cy`` in pixels of the image size stored with them (pixel centres at
integer + 0.5, as COLMAP), distortion ``k1, k2, p1, p2`` (Brown–Conrady). Importers
(:mod:`.formats`) convert at the edge: OpenGL/Blender ``c2w · diag(1, −1, −1, 1)``
(:data:`OPENGL_TO_OPENCV`); LLFF's ``[down, right, back]`` columns → ``[right, down, −back]``;
COLMAP ``cam_from_world`` inverted.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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
        ``margin`` of its size). Without points: the cameras' frusta between ``near`` and ``far``
        when known (LLFF), else a cube around the point the cameras look at, of half-size 0.6× their
        mean distance to it (an object-centred capture)."""
        if self.points is not None and len(self.points) >= 8:
            lo, hi = np.percentile(self.points, 0.5, 0), np.percentile(self.points, 99.5, 0)
        elif self.near is not None and self.far is not None:
            corners = []
            for c2w, (w, h), (fx, fy, cx, cy) in zip(self.c2w, self.sizes, self.intrinsics, strict=True):
                for u, v in ((0, 0), (w, 0), (0, h), (w, h)):
                    ray = c2w[:, :3] @ np.array([(u - cx) / fx, (v - cy) / fy, 1.0])
                    corners += [c2w[:, 3] + ray * z for z in (self.near, self.far)]
            lo, hi = np.min(corners, 0), np.max(corners, 0)
        else:
            centre = look_at_centre(self.c2w) if len(self.c2w) > 1 else self.c2w[0, :, 3] + self.c2w[0, :, 2]
            r = 0.6 * float(np.linalg.norm(self.c2w[:, :, 3] - centre, axis=1).mean())
            lo, hi = centre - r, centre + r
        pad = (hi - lo) * margin + 1e-6
        return np.stack([lo - pad, hi + pad])

    def scene_box(self, margin: float = 0.1) -> np.ndarray:
        """The scene box ``(2, 3)`` a field trains in (a bounded box, or a contraction's inner box): with sparse
        points, the box of their dense part (5–95th percentiles per axis: stray far points and the long tail
        of a floor or a wall do not stretch it) joined with the box of the camera centres (mip-NeRF 360 keeps
        the cameras inside its inner region), grown by ``margin`` of its size. Without points: the cameras'
        frusta between ``near`` and ``min(far, 5·near)`` when the near bound is known (LLFF's
        ``poses_bounds.npy``: its far bounds reach the background and would make the box a room), else a
        cube around the point the cameras look at (:meth:`bounds`)."""
        if self.points is not None and len(self.points) >= 8:
            cams = self.c2w[:, :, 3]
            lo = np.minimum(np.percentile(self.points, 5, 0), cams.min(0))
            hi = np.maximum(np.percentile(self.points, 95, 0), cams.max(0))
        elif self.near is not None:
            far = min(self.far if self.far is not None else np.inf, 5 * self.near)
            corners = []
            for c2w, (w, h), (fx, fy, cx, cy) in zip(self.c2w, self.sizes, self.intrinsics, strict=True):
                for u, v in ((0, 0), (w, 0), (0, h), (w, h)):
                    ray = c2w[:, :3] @ np.array([(u - cx) / fx, (v - cy) / fy, 1.0])
                    corners += [c2w[:, 3] + ray * z for z in (self.near, far)]
            lo, hi = np.min(corners, 0), np.max(corners, 0)
        else:
            return Poses(self.names, self.c2w, self.sizes, self.intrinsics, self.distortion).bounds(0.15)
        pad = (hi - lo) * margin + 1e-6
        return np.stack([lo - pad, hi + pad])

    def camera_depths(self) -> np.ndarray:
        """Depths along each camera's axis of the sparse points it sees in front of it, all cameras
        together; without points, each camera's distance to the point the cameras look at."""
        if self.points is None or len(self.points) < 8:
            centre = look_at_centre(self.c2w)
            return np.linalg.norm(self.c2w[:, :, 3] - centre, axis=1)
        z = np.concatenate([(self.points - c[:, 3]) @ c[:, 2] for c in self.c2w])
        return z[z > 0]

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
