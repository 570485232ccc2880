"""Surfaces and points out of a trained field: marching cubes, depth point clouds, PLY files.

- :func:`extract_mesh`: the field sampled on a ``resolution³`` lattice over its box (in chunks,
  no graph) and triangulated by marching cubes (Lorensen & Cline 1987, scikit-image's
  ``measure.marching_cubes``) — the zero level of an SDF field, or a density level of the others.
  Normals from the SDF gradient (SDF fields) or the volume's gradient.
- :func:`vertex_colours`: the field's appearance at each vertex, seen along the inward normal,
  linear camera RGB at the reference exposure (developed to sRGB by the caller, e.g. the run's ISP).
- :func:`depth_points`: a point cloud from rendered depth of given cameras (``ns-export``'s
  point-cloud convention), with the rendered colour.
- :func:`write_ply` / :func:`read_ply`: binary little-endian PLY (vertices with optional normals and
  8-bit colours, triangle faces), as Blender and MeshLab read it; written atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rawfield.errors import InvalidInputError


def _grid_values(fn, lo: torch.Tensor, hi: torch.Tensor, resolution: int, chunk: int) -> np.ndarray:
    axes = [torch.linspace(float(lo[i]), float(hi[i]), resolution, device=lo.device) for i in range(3)]
    vals = np.empty((resolution,) * 3, np.float32)
    flat = vals.reshape(-1)
    n = resolution**3
    with torch.no_grad():
        for s in range(0, n, chunk):
            idx = torch.arange(s, min(s + chunk, n), device=lo.device)
            i, j, k = idx // (resolution * resolution), (idx // resolution) % resolution, idx % resolution
            pts = torch.stack([axes[0][i], axes[1][j], axes[2][k]], -1)
            flat[s : s + len(idx)] = fn(pts).float().cpu().numpy()
    return vals


def extract_mesh(field, aabb: torch.Tensor, *, resolution: int = 256, level: float | None = None,
                 chunk: int = 1 << 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Marching cubes of ``field`` over ``aabb (2, 3)`` → ``(vertices (V, 3) world, faces (F, 3)
    int, normals (V, 3) unit, outward)``. SDF fields (with ``.sdf``): the ``level`` set of the signed
    distance (default 0); other fields: the density ``level`` (default 10 / scene unit).

    Raises:
        InvalidInputError: the level is not crossed inside the box (nothing to triangulate).
    """
    from skimage.measure import marching_cubes

    if resolution < 8:
        raise InvalidInputError(f"mesh resolution {resolution} is too small", hint="use 64 or more")
    lo, hi = aabb[0].float(), aabb[1].float()
    device = next(field.parameters()).device
    lo, hi = lo.to(device), hi.to(device)
    sdf = hasattr(field, "sdf")
    if sdf:
        vol, lvl = _grid_values(field.sdf, lo, hi, resolution, chunk), 0.0 if level is None else level
    else:  # density: negate so that "inside" is below the level, as for an SDF
        vol = -_grid_values(lambda p: field.density(p)[0], lo, hi, resolution, chunk)
        lvl = -(10.0 if level is None else level)
    if not (vol.min() < lvl < vol.max()):
        raise InvalidInputError(f"the field does not cross level {abs(lvl):g} inside its box "
                                f"(values {vol.min():.3g}..{vol.max():.3g})", hint="train longer or give --level")
    spacing = ((hi - lo) / (resolution - 1)).cpu().numpy()
    verts, faces, normals, _ = marching_cubes(vol, lvl, spacing=tuple(float(s) for s in spacing),
                                              gradient_direction="ascent")
    verts = verts + lo.cpu().numpy()[None]
    if sdf:  # the SDF's own gradient: exact outward normals
        n = []
        for s in range(0, len(verts), chunk):
            n.append(field.normals(torch.as_tensor(verts[s : s + chunk], dtype=torch.float32, device=device)).cpu())
        normals = torch.cat(n).numpy()
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True).clip(1e-12)
    return verts.astype(np.float32), faces.astype(np.int32), normals.astype(np.float32)


def vertex_colours(field, vertices: np.ndarray, normals: np.ndarray, *, chunk: int = 1 << 15) -> torch.Tensor:
    """Linear camera RGB ``(V, 3)`` of the field at ``vertices`` viewed along ``-normals`` (from
    outside, straight on), slightly outside the surface so the colour branch sees it."""
    device = next(field.parameters()).device
    out = []
    with torch.no_grad():
        for s in range(0, len(vertices), chunk):
            v = torch.as_tensor(vertices[s : s + chunk], dtype=torch.float32, device=device)
            n = torch.as_tensor(normals[s : s + chunk], dtype=torch.float32, device=device)
            _, h = field.density(v)
            out.append(field.appearance(v, -n, h).float().cpu())
    return torch.cat(out) if out else torch.zeros(0, 3)


def depth_points(model, cameras, *, stride: int = 2, min_acc: float = 0.9) -> tuple[np.ndarray, torch.Tensor]:
    """A point cloud from the model's expected depth on the pixels (every ``stride``-th) of
    ``cameras`` where the accumulated opacity exceeds ``min_acc`` → ``(points (P, 3) world,
    linear rgb (P, 3))``."""
    from rawfield.radiance.cameras import pixel_rays

    pts, cols = [], []
    device = model.aabb.device
    with torch.no_grad():
        for cam in cameras:
            ys, xs = torch.meshgrid(torch.arange(0, cam.height, stride), torch.arange(0, cam.width, stride),
                                    indexing="ij")
            o, d = pixel_rays(cam, ys.reshape(-1).to(device), xs.reshape(-1).to(device))
            for s in range(0, len(o), 4096):
                r = model.render_rays(o[s : s + 4096], d[s : s + 4096])
                keep = r["acc"] > min_acc
                pts.append((o[s : s + 4096] + d[s : s + 4096] * r["depth"][:, None])[keep].cpu())
                cols.append(r["rgb"][keep].float().cpu())
    return torch.cat(pts).numpy(), torch.cat(cols)


def write_ply(path: str | Path, vertices: np.ndarray, *, faces: np.ndarray | None = None,
              colours: np.ndarray | None = None, normals: np.ndarray | None = None) -> Path:
    """Binary little-endian PLY: ``vertices (V, 3)`` float32, optional ``normals (V, 3)``,
    ``colours (V, 3)`` uint8, ``faces (F, 3)`` int32 triangles. Written to a temporary file in the
    same folder, then renamed (no half-written output)."""
    from rawfield._fs import atomic_path

    v = np.asarray(vertices, np.float32).reshape(-1, 3)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    cols = [v]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
        cols.append(np.asarray(normals, np.float32).reshape(-1, 3))
    rec = np.empty(len(v), dtype=fields + ([("red", "u1"), ("green", "u1"), ("blue", "u1")] if colours is not None
                                           else []))
    names = [f[0] for f in fields]
    stacked = np.concatenate(cols, 1)
    for i, name in enumerate(names):
        rec[name] = stacked[:, i]
    if colours is not None:
        c = np.asarray(colours, np.uint8).reshape(-1, 3)
        rec["red"], rec["green"], rec["blue"] = c[:, 0], c[:, 1], c[:, 2]
    header = ["ply", "format binary_little_endian 1.0", "comment written by rawfield", f"element vertex {len(v)}"]
    header += [f"property float {n}" for n in names]
    if colours is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    f_arr = None
    if faces is not None:
        f_arr = np.asarray(faces, np.int32).reshape(-1, 3)
        header += [f"element face {len(f_arr)}", "property list uchar int vertex_indices"]
    header.append("end_header")
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(("\n".join(header) + "\n").encode("ascii"))
            fh.write(rec.tobytes())
            if f_arr is not None:
                tri = np.empty(len(f_arr), dtype=[("n", "u1"), ("i", "<i4", (3,))])
                tri["n"], tri["i"] = 3, f_arr
                fh.write(tri.tobytes())
    return path
