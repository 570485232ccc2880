"""Analytic scenes rendered exactly by ray intersection (so renders have a ground truth, depth
included): :class:`Tabletop`, the demo's textured still life, its handheld :func:`arc_cameras`,
:class:`Spheres` with :func:`orbit_cameras` and :func:`sphere_cameras` (the surface benchmark's scene, with an
analytic SDF), and
:func:`write_tabletop_burst`, a simulated raw burst of it. A scene is anything with
``trace(origins (R, 3), dirs (R, 3)) -> (colour (R, 3), depth (R,))``; :func:`render_truth` images it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from rawfield.radiance.cameras import Camera, pixel_rays


def render_truth(scene, cam: Camera) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact linear image ``(3, H, W)`` and depth ``(H, W)`` (inf where nothing is hit) of a camera."""
    ys, xs = torch.meshgrid(torch.arange(cam.height), torch.arange(cam.width), indexing="ij")
    o, d = pixel_rays(cam, ys.reshape(-1), xs.reshape(-1))
    c, t = scene.trace(o, d)
    return c.T.reshape(3, cam.height, cam.width).contiguous(), t.reshape(cam.height, cam.width)


@dataclass
class Tabletop:
    """A textured still life for the demo and pose tests: three spheres on a round table top,
    black surroundings. Albedo is multi-octave value noise (a seeded random lattice sampled
    trilinearly), so every surface has the fine, non-repeating texture that SIFT needs; Lambertian
    shading from a head light (0.35 + 0.65·cos). World axes as OpenCV cameras: y points down."""

    seed: int = 0
    table_y: float = 0.5
    table_radius: float = 1.3
    spheres: list[tuple[tuple[float, float, float], float, tuple[float, float, float]]] = field(
        default_factory=lambda: [((0.0, 0.05, 0.0), 0.45, (0.9, 0.45, 0.2)), ((0.75, 0.2, -0.45), 0.3, (0.2, 0.7, 0.3)),
                                 ((-0.7, 0.2, 0.5), 0.3, (0.25, 0.35, 0.9))])

    def __post_init__(self) -> None:
        g = torch.Generator().manual_seed(self.seed)
        self._lattices = [torch.rand(1, 1, n, n, n, generator=g) for n in (12, 40, 96)]

    @property
    def aabb(self) -> torch.Tensor:
        r = self.table_radius
        return torch.tensor([[-r, -0.6, -r], [r, self.table_y + 0.05, r]])

    def albedo(self, x: torch.Tensor) -> torch.Tensor:
        """Noise in [0, 1] at points ``x (R, 3)`` (the lattices span the box [-1.5, 1.5]³)."""
        grid = (x / 1.5).clamp(-1, 1).reshape(1, -1, 1, 1, 3)
        v = sum(w * F.grid_sample(lat, grid, align_corners=True).reshape(-1)
                for w, lat in zip((0.3, 0.4, 0.3), self._lattices, strict=True))
        return ((v - 0.5) * 2.2 + 0.5).clamp(0, 1)

    def trace(self, origins: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Colour ``(R, 3)`` (linear) and depth ``(R,)`` (inf where nothing is hit)."""
        best = torch.full(origins.shape[:1], float("inf"))
        base = torch.zeros(origins.shape[0], 3)
        normal = torch.zeros(origins.shape[0], 3)
        t = (self.table_y - origins[:, 1]) / torch.where(dirs[:, 1].abs() < 1e-9, 1e-9, dirs[:, 1])
        p = origins + dirs * t[:, None]
        hit = (t > 0) & (p[:, 0] ** 2 + p[:, 2] ** 2 < self.table_radius**2)
        best = torch.where(hit, t, best)
        base = torch.where(hit[:, None], torch.tensor([0.75, 0.7, 0.6]), base)
        normal = torch.where(hit[:, None], torch.tensor([0.0, -1.0, 0.0]), normal)
        for c, r, col in self.spheres:
            oc = origins - torch.tensor(c)
            b = (oc * dirs).sum(-1)
            disc = b * b - ((oc * oc).sum(-1) - r * r)
            ts = -b - torch.sqrt(disc.clamp_min(0))
            h = (disc > 0) & (ts > 0) & (ts < best)
            best = torch.where(h, ts, best)
            base = torch.where(h[:, None], torch.tensor(col), base)
            normal = torch.where(h[:, None], (oc + dirs * ts[:, None]) / r, normal)
        hit_any = torch.isfinite(best)
        pts = origins + dirs * torch.where(hit_any, best, 0.0)[:, None]
        shade = 0.35 + 0.65 * (-(normal * dirs).sum(-1)).clamp(0, 1)
        colour = base * (0.25 + 0.75 * self.albedo(pts))[:, None] * shade[:, None]
        return torch.where(hit_any[:, None], colour, torch.zeros_like(colour)), best


@dataclass
class Spheres:
    """Three coloured spheres (the main one of radius 0.5 at the origin) before a grey backdrop, shaded
    so shapes read; exact by ray–sphere intersection. :meth:`sdf` is the analytic signed distance of
    their union (exact outside, a bound inside): the ground truth of surface reconstruction."""

    centres: list[tuple[float, float, float]] = field(default_factory=lambda: [(0.0, 0.0, 0.0), (0.7, 0.2, -0.3),
                                                                              (-0.6, -0.2, 0.4)])
    radii: list[float] = field(default_factory=lambda: [0.5, 0.3, 0.3])
    colours: list[tuple[float, float, float]] = field(default_factory=lambda: [(0.8, 0.3, 0.1), (0.1, 0.6, 0.2),
                                                                              (0.15, 0.25, 0.9)])
    background: tuple[float, float, float] = (0.05, 0.05, 0.05)

    @property
    def aabb(self) -> torch.Tensor:
        return torch.tensor([[-1.2, -1.2, -1.2], [1.2, 1.2, 1.2]])

    def sdf(self, pts: torch.Tensor) -> torch.Tensor:
        """Signed distance of the union of the spheres at ``pts (P, 3)`` (world units, > 0 outside)."""
        d = [(pts - torch.tensor(c, dtype=pts.dtype)).norm(dim=-1) - r for c, r in zip(self.centres, self.radii,
                                                                                       strict=True)]
        return torch.stack(d).amin(0)

    def level_error(self, sdf, sphere: int = 0, n: int = 4000, seed: int = 1) -> dict[str, float]:
        """How far a learned zero level set lies from sphere ``sphere``'s true surface, along ``n`` random
        radial directions from its centre that land on the union's surface (the parts another sphere
        covers are left out): per direction the first inside→outside crossing of ``sdf`` (a callable on
        world points ``(P, 3)``) between 0.5 and 1.5 radii, by 501 samples and linear interpolation.
        Returns, as fractions of the radius, ``median``, ``mean`` and ``p90`` of |r − R|, ``signed`` (mean
        r − R: < 0 inside), and ``missing``, the fraction of directions with no crossing there (counted
        apart, not in the statistics)."""
        g = torch.Generator().manual_seed(seed)
        u = torch.randn(n, 3, generator=g, dtype=torch.float64)
        u = u / u.norm(dim=1, keepdim=True)
        c, big_r = torch.tensor(self.centres[sphere], dtype=torch.float64), float(self.radii[sphere])
        u = u[self.sdf(c + big_r * u) > -1e-9]
        t = torch.linspace(0.5 * big_r, 1.5 * big_r, 501, dtype=torch.float64)
        with torch.no_grad():
            s = torch.cat([sdf((c + u[i:i + 256, None, :] * t[None, :, None]).reshape(-1, 3).float()).double()
                           .reshape(-1, len(t)) for i in range(0, len(u), 256)])
        cross = (s[:, :-1] < 0) & (s[:, 1:] >= 0)
        found = cross.any(1)
        k = cross.float().argmax(1)
        rows = torch.arange(len(u))
        s0, s1 = s[rows, k], s[rows, k + 1]
        r = (t[k] + (t[k + 1] - t[k]) * -s0 / (s1 - s0).clamp_min(1e-12))[found]
        err = (r - big_r).abs() / big_r
        if not len(err):  # no crossing anywhere (a field with no surface yet)
            return {"median": float("nan"), "mean": float("nan"), "p90": float("nan"), "signed": float("nan"),
                    "missing": 1.0}
        return {"median": float(err.median()), "mean": float(err.mean()), "p90": float(err.quantile(0.9)),
                "signed": float(((r - big_r) / big_r).mean()), "missing": float(1 - found.double().mean())}

    def trace(self, origins: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Colour ``(R, 3)`` and depth ``(R,)`` (inf for the backdrop) along unit rays. Sphere
        shading: colour × (0.6 + 0.4·cos(normal, −dir)) so that shapes read in the images."""
        best = torch.full(origins.shape[:1], float("inf"))
        colour = torch.tensor(self.background).expand(origins.shape[0], 3).clone()
        for c, r, col in zip(self.centres, self.radii, self.colours, strict=True):
            oc = origins - torch.tensor(c)
            b = (oc * dirs).sum(-1)
            disc = b * b - ((oc * oc).sum(-1) - r * r)
            t = -b - torch.sqrt(disc.clamp_min(0))
            hit = (disc > 0) & (t > 0) & (t < best)
            n = (oc + dirs * t[:, None]) / r
            shade = 0.6 + 0.4 * (-(n * dirs).sum(-1)).clamp(0, 1)
            colour = torch.where(hit[:, None], torch.tensor(col) * shade[:, None], colour)
            best = torch.where(hit, t, best)
        return colour, best


def orbit_cameras(n: int, size: int = 32, radius: float = 3.0, fov_deg: float = 45.0, elevation: float = 0.3,
                  cfa: str | None = "RGGB", seed: int = 0) -> list[Camera]:
    """``n`` cameras on a circle around the origin, looking at it (OpenCV convention)."""
    cams = []
    f = 0.5 * size / np.tan(np.radians(fov_deg) / 2)
    for i in range(n):
        a = 2 * np.pi * i / n + 0.1 * seed
        pos = np.array([radius * np.cos(a), elevation * radius * np.sin(2 * a) * 0.3 + elevation, radius * np.sin(a)])
        fwd = -pos / np.linalg.norm(pos)
        right = np.cross(fwd, [0.0, -1.0, 0.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        c2w = np.stack([right, down, fwd, pos], 1)
        cams.append(Camera(size, size, f, f, size / 2, size / 2, c2w, cfa=cfa))
    return cams


def sphere_cameras(n: int, size: int = 64, radius: float = 3.0, fov_deg: float = 45.0,
                   cfa: str | None = None) -> list[Camera]:
    """``n`` cameras spread evenly over a sphere of ``radius`` around the origin (a Fibonacci lattice:
    the all-around scan of an object, as a turntable with several elevations gives it), looking at the
    origin (OpenCV convention). Unlike :func:`orbit_cameras`' near-equatorial ring, every part of a
    convex object is seen near-frontally by some camera, so its silhouettes pin the whole surface."""
    cams = []
    f = 0.5 * size / np.tan(np.radians(fov_deg) / 2)
    golden = np.pi * (3.0 - np.sqrt(5.0))
    for i in range(n):
        y = 1.0 - 2.0 * (i + 0.5) / n
        pos = radius * np.array([np.sqrt(1 - y * y) * np.cos(golden * i), y, np.sqrt(1 - y * y) * np.sin(golden * i)])
        fwd = -pos / np.linalg.norm(pos)
        up = np.array([0.0, -1.0, 0.0]) if abs(fwd[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        right = np.cross(fwd, up)
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        cams.append(Camera(size, size, f, f, size / 2, size / 2, np.stack([right, down, fwd, pos], 1), cfa=cfa))
    return cams


def arc_cameras(n: int, width: int = 160, height: int = 120, radius: float = 3.2, arc_deg: float = 100.0,
                height_above: float = 1.4, fov_deg: float = 50.0, cfa: str | None = "RGGB") -> list[Camera]:
    """``n`` cameras on a horizontal arc of ``arc_deg`` at ``height_above`` the table's centre,
    looking at the origin — a handheld, forward-facing capture (OpenCV, y down)."""
    cams = []
    f = 0.5 * width / np.tan(np.radians(fov_deg) / 2)
    for a in np.radians(np.linspace(-arc_deg / 2, arc_deg / 2, n)):
        pos = np.array([radius * np.sin(a), -height_above + 0.1 * np.cos(3 * a), -radius * np.cos(a)])
        fwd = -pos / np.linalg.norm(pos)
        right = np.cross([0.0, 1.0, 0.0], fwd)
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        cams.append(Camera(width, height, f, f, width / 2, height / 2, np.stack([right, down, fwd, pos], 1), cfa=cfa))
    return cams


def write_tabletop_burst(outdir, *, frames: int = 16, width: int = 320, height: int = 240, iso: float = 800.0,
                         shutter: float | None = None, bracket: bool = False, seed: int = 0,
                         true_cameras: bool = False):
    """Simulate a low-light raw burst of :class:`Tabletop` from :func:`arc_cameras` (6° apart, at
    most 100° in all) and write it as
    DNGs ``outdir/frame_NNN.dng`` (the project's noise model at ``iso``; ``shutter`` default keeps
    the scene at the reference brightness, ``bracket`` alternates it with one stop less);
    ``true_cameras`` also writes them as ``outdir/transforms.json`` (``rawfield train`` then uses
    them instead of structure from motion). Returns ``(paths, cameras, clean)`` — the true cameras
    and clean linear renders ``(3, H, W)``."""
    from pathlib import Path

    from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, simulate_capture, write_capture

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    scene, cams = Tabletop(seed=seed), arc_cameras(frames, width, height, arc_deg=min(100.0, 6.0 * frames))
    sensor = Sensor()
    base = shutter or (1 / 100) * sensor.base_iso / iso
    paths, clean = [], []
    for i, cam in enumerate(cams):
        img, _ = render_truth(scene, cam)
        st = CaptureSettings(shutter=base / (2 if bracket and i % 2 else 1), iso=iso, seed=seed * 1000 + i)
        cap = simulate_capture(Scene(img), sensor, st)
        paths.append(write_capture(outdir / f"frame_{i:03d}.dng", cap, sensor,
                                   datetime=f"2026:01:01 12:00:{i:02d}" if i < 60 else None))
        clean.append(img)
    if true_cameras:
        from rawfield.capture.poses import Poses, to_transforms

        poses = Poses([p.stem for p in paths], np.stack([c.c2w for c in cams]),
                      np.asarray([(c.width, c.height) for c in cams], dtype=np.int64),
                      np.asarray([(c.fx, c.fy, c.cx, c.cy) for c in cams]), np.asarray([c.distortion for c in cams]))
        to_transforms(poses, outdir / "transforms.json", [p.name for p in paths], {"rawfield": {"scene": "tabletop"}})
    return paths, cams, clean
