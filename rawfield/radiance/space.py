"""Scene spaces: how a capture's world maps to the coordinates the field lives in, and where samples go.

One object per kind, handed to :class:`~rawfield.radiance.model.RadianceModel` (it never branches on the kind):

- :class:`BoxSpace` — a bounded box (an object on its background); stratified samples between the box's entry
  and exit; the box may shrink to the occupied cells (TensoRF).
- :class:`ContractedSpace` — mip-NeRF 360's contraction (Barron et al. 2022 eq. 10, with the L∞ norm, as MERF):
  the inner box maps onto ``[-1, 1]³``, the rest of the world into ``[-2, 2]³``; half the samples uniform inside
  the box, half uniform in disparity beyond, to :data:`FAR_RATIO` × the box exit.
- :class:`NDCSpace` — LLFF's normalised device coordinates for forward-facing captures (Mildenhall et al. 2019;
  NeRF 2020 appendix C): in the frame of the average camera (OpenCV axes, z forward), a point maps to
  ``(ax·x/z, ay·y/z, 1 − 2n/z)`` with ``ax = 2fx/W``, ``ay = 2fy/H`` and the near plane ``z = n``; rays start on
  the near plane and run to infinity; samples are uniform in NDC depth, i.e. linear in disparity.

Naming (every function): ``o, d`` ray origins and unit directions ``(R, 3)`` in world units; ``t`` interval
endpoints ``(R, N+1)`` in world distance along the ray; ``s`` the same endpoints in normalised ray distance
``[0, 1]`` (what the distortion loss and the depth cues measure); ``box (2, 3)`` the scene box in world units.
Densities are per unit of *field* length (:meth:`SceneSpace.optical_t`): a far cell of a contracted or NDC
space is as thick as a near one.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch

from rawfield.radiance.samplers import stratified

SpaceKind = Literal["box", "contract", "ndc"]
CaptureKind = Literal["forward", "inward", "360"]

FAR_RATIO = 1000.0
"""Contracted rays end at this multiple of their box-exit distance (contracted radius ≈ 2 − 1/1000)."""

NDC_FIELD_BOX = ((-1.5, -1.7, -1.0), (1.5, 1.7, 1.0))
"""Where an NDC field lives: the reference camera's frustum is ``[-1, 1]²`` in x, y; the other cameras of a
forward-facing capture see a little past it (TensoRF's LLFF box)."""


def contract(pts: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """World points ``(..., 3)`` → contracted coordinates in ``[-2, 2]³``: the box ``[lo, hi]`` maps
    affinely onto ``[-1, 1]³``; beyond, ``u ↦ (2 − 1/‖u‖∞) u / ‖u‖∞`` (continuous, monotone along rays
    from the box; mip-NeRF 360's contraction with the L∞ norm)."""
    u = (pts - (hi + lo) / 2) / ((hi - lo) / 2)
    n = u.abs().amax(-1, keepdim=True).clamp_min(1.0)
    return u * ((2.0 - 1.0 / n) / n)


def contracted_t(s: torch.Tensor, near: torch.Tensor, exit: torch.Tensor) -> torch.Tensor:
    """Sample positions ``s (R, N+1)`` in ``[0, 1]`` → distances: ``s ≤ ½`` uniform from ``near (R,)`` to
    the box exit ``exit (R,)``, beyond uniform in disparity from ``exit`` to ``FAR_RATIO · exit``
    (mip-NeRF 360's s-space with g(t) = 1/t, Barron et al. 2022 §4, piecewise). Monotone in ``s``."""
    near, exit = near[..., None], exit[..., None]
    t_in = near + (exit - near) * (2 * s).clamp(max=1.0)
    r = (2 * s - 1).clamp(min=0.0)
    t_out = 1.0 / ((1 - r) / exit + r / (FAR_RATIO * exit))
    return torch.where(s <= 0.5, t_in, t_out)


def box_near_far(box: torch.Tensor, o: torch.Tensor, d: torch.Tensor,
                 near_min: float = 0.05) -> tuple[torch.Tensor, torch.Tensor]:
    """Ray/box intersection (slab method): entry (at least ``near_min``) and exit distances ``(R,)``."""
    inv = 1.0 / torch.where(d.abs() < 1e-9, torch.full_like(d, 1e-9), d)
    t0, t1 = (box[0] - o) * inv, (box[1] - o) * inv
    near = torch.minimum(t0, t1).amax(-1).clamp_min(near_min)
    far = torch.maximum(t0, t1).amin(-1)
    return near, torch.maximum(far, near + 1e-3)


class SceneSpace:
    """The protocol every space follows (see the module doc for the names)."""

    kind: SpaceKind = "box"
    shrinkable = False
    """Whether the box may shrink to the occupied cells during training (TensoRF)."""
    near_min: float = 0.05
    """No sample nearer a camera than this (world units; ``RadianceConfig.near``)."""

    def __init__(self, near: float = 0.0) -> None:
        if near > 0:
            self.near_min = float(near)

    def field_box(self, box: torch.Tensor) -> torch.Tensor:
        """The box ``(2, 3)`` in field coordinates where the field and its occupancy grid live."""
        return box

    def to_field(self, pts: torch.Tensor, box: torch.Tensor) -> torch.Tensor:
        """World points ``(..., 3)`` → field coordinates."""
        return pts

    def near_far(self, o: torch.Tensor, d: torch.Tensor, box: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Where each ray's samples start and end, world distances ``(R,)``."""
        return box_near_far(box, o, d, self.near_min)

    def s_to_t(self, s: torch.Tensor, o: torch.Tensor, d: torch.Tensor, box: torch.Tensor) -> torch.Tensor:
        """Normalised ray distance ``s (R, N+1)`` → world distance ``t``."""
        near, far = (v[..., None] for v in self.near_far(o, d, box))
        return near + (far - near) * s

    def t_to_s(self, t: torch.Tensor, o: torch.Tensor, d: torch.Tensor, box: torch.Tensor) -> torch.Tensor:
        """The inverse of :meth:`s_to_t`, clamped to ``[0, 1]``."""
        near, far = (v[..., None] for v in self.near_far(o, d, box))
        return ((t - near) / (far - near)).clamp(0.0, 1.0)

    def ray_t(self, o: torch.Tensor, d: torch.Tensor, n: int, box: torch.Tensor, *, randomized: bool = False,
              generator: torch.Generator | None = None, jitter: torch.Tensor | None = None) -> torch.Tensor:
        """``n`` stratified intervals in ``s`` → world endpoints ``t (R, n+1)``; ``jitter (R, n+1)`` the
        stratified sampler's randoms (default drawn from ``generator``)."""
        z = torch.zeros(o.shape[:-1], device=o.device, dtype=o.dtype)
        s = stratified(z, z + 1, n, randomized=randomized, generator=generator, u=jitter)
        return self.s_to_t(s, o, d, box)

    def optical_t(self, t: torch.Tensor, o: torch.Tensor, d: torch.Tensor, box: torch.Tensor) -> torch.Tensor:
        """The endpoints density is integrated over: the arc length of the ray in field coordinates
        (from 0 at ``t[..., 0]``); ``t`` itself where the map is the identity."""
        c = self.to_field(o[..., None, :] + d[..., None, :] * t[..., None], box)
        seg = (c[..., 1:, :] - c[..., :-1, :]).norm(dim=-1)
        return torch.cat([torch.zeros_like(seg[..., :1]), torch.cumsum(seg, -1)], -1)

    def describe(self) -> dict:
        return {"kind": self.kind}


class BoxSpace(SceneSpace):
    """A bounded box: the field lives in world coordinates (module doc)."""

    kind: SpaceKind = "box"
    shrinkable = True

    def ray_t(self, o, d, n, box, *, randomized=False, generator=None, jitter=None):
        near, far = self.near_far(o, d, box)
        return stratified(near, far, n, randomized=randomized, generator=generator, u=jitter)

    def optical_t(self, t, o, d, box):
        return t


class ContractedSpace(SceneSpace):
    """Scene contraction around the inner box (module doc)."""

    kind: SpaceKind = "contract"

    def field_box(self, box):
        return torch.tensor([[-2.0] * 3, [2.0] * 3], device=box.device, dtype=box.dtype)

    def to_field(self, pts, box):
        return contract(pts, box[0], box[1])

    def s_to_t(self, s, o, d, box):
        near, far = self.near_far(o, d, box)
        return contracted_t(s, near, far)

    def t_to_s(self, t, o, d, box):
        near, far = (v[..., None] for v in self.near_far(o, d, box))
        s_in = 0.5 * (t - near) / (far - near)
        r = (1.0 / far - 1.0 / t.clamp_min(1e-9)) / ((1.0 - 1.0 / FAR_RATIO) / far)
        return torch.where(t <= far, s_in, 0.5 * (1.0 + r)).clamp(0.0, 1.0)


class NDCSpace(SceneSpace):
    """LLFF's NDC (module doc). ``frame``: 15 numbers, the average camera's rotation ``R`` (3×3, columns = its
    axes in world, row-major), its centre ``c`` (3), then ``ax``, ``ay`` and the near plane ``n`` (world
    units along its axis): a world point ``p`` is ``R^T (p − c)`` in that camera's frame."""

    kind: SpaceKind = "ndc"
    S_MAX = 1.0 - 1e-3
    """The last sample's NDC depth: 1000 × the near plane (NDC's 1 is infinity)."""

    def __init__(self, frame: tuple[float, ...] | list[float]) -> None:
        if len(frame) != 15:
            from rawfield.errors import ConfigError

            raise ConfigError(f"an NDC frame has 15 numbers, {len(frame)} given",
                              hint="R (9, row-major), centre (3), ax, ay, near")
        f = [float(v) for v in frame]
        self.frame = tuple(f)
        self._rt = torch.tensor(f[:9], dtype=torch.float32).reshape(3, 3).T.contiguous()  # R^T
        self._c = torch.tensor(f[9:12], dtype=torch.float32)
        self.ax, self.ay, self.near = f[12], f[13], f[14]

    @classmethod
    def for_cameras(cls, c2w: np.ndarray, intrinsics: np.ndarray, sizes: np.ndarray, near: float) -> NDCSpace:
        """The NDC of a forward-facing rig: the average camera (LLFF's ``poses_avg``: mean forward axis, mean
        down axis made orthogonal to it, mean centre), the mean focal lengths, and the near plane at 0.75 of
        the nearest scene depth ``near`` (world units; LLFF scales the scene so it lies at 1/0.75 of the plane)."""
        z = c2w[:, :, 2].sum(0)
        z /= np.linalg.norm(z)
        y = c2w[:, :, 1].sum(0)
        x = np.cross(y, z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        r = np.stack([x, y, z], 1)
        c = c2w[:, :, 3].mean(0)
        ax = float(np.mean(2 * intrinsics[:, 0] / sizes[:, 0]))
        ay = float(np.mean(2 * intrinsics[:, 1] / sizes[:, 1]))
        return cls([*r.reshape(-1).tolist(), *c.tolist(), ax, ay, 0.75 * float(near)])

    def _frame_on(self, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``R^T`` and the centre on ``v``'s device and dtype (moved once per device, not every call)."""
        key = (v.device, v.dtype)
        if getattr(self, "_on", None) is None or self._on[0] != key:
            self._on = (key, self._rt.to(v), self._c.to(v))
        return self._on[1], self._on[2]

    def _local(self, v: torch.Tensor, point: bool = True) -> torch.Tensor:
        rt, c = self._frame_on(v)
        return ((v - c) if point else v) @ rt.T

    def field_box(self, box):
        return torch.tensor(NDC_FIELD_BOX, device=box.device, dtype=box.dtype)

    def to_field(self, pts, box):
        p = self._local(pts)
        z = p[..., 2:].clamp_min(1e-6)
        return torch.cat([self.ax * p[..., :1] / z, self.ay * p[..., 1:2] / z, 1.0 - 2.0 * self.near / z], -1)

    def _dz(self, o: torch.Tensor, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        oz = self._local(o)[..., 2]
        dz = self._local(d, point=False)[..., 2].clamp_min(1e-4)  # rays of a forward-facing rig look forward
        return oz, dz

    def s_to_t(self, s, o, d, box):
        oz, dz = (v[..., None] for v in self._dz(o, d))
        z = self.near / (1.0 - s * self.S_MAX)
        return ((z - oz) / dz).clamp_min(0.0)

    def t_to_s(self, t, o, d, box):
        oz, dz = (v[..., None] for v in self._dz(o, d))
        z = (oz + t * dz).clamp_min(self.near)
        return ((1.0 - self.near / z) / self.S_MAX).clamp(0.0, 1.0)

    def near_far(self, o, d, box):
        z = torch.zeros(o.shape[:-1], device=o.device, dtype=o.dtype)
        t = self.s_to_t(torch.stack([z, z + 1], -1), o, d, box)
        return t[..., 0], torch.maximum(t[..., 1], t[..., 0] + 1e-3)

    def describe(self) -> dict:
        return {"kind": self.kind, "near_plane": self.near, "ax": self.ax, "ay": self.ay}


def make_space(kind: SpaceKind, ndc_frame: tuple[float, ...] = (), near: float = 0.0) -> SceneSpace:
    """The space of a config (``RadianceConfig.space``, ``ndc_frame`` and ``near``)."""
    if kind == "box":
        return BoxSpace(near)
    if kind == "contract":
        return ContractedSpace(near)
    if kind == "ndc":
        return NDCSpace(ndc_frame)
    from rawfield.errors import unknown_method

    raise unknown_method("scene space", kind, ["box", "contract", "ndc"])


def classify_capture(c2w: np.ndarray, forward_deg: float = 40.0) -> tuple[CaptureKind, dict]:
    """What kind of capture a rig of OpenCV cameras ``c2w (N, 3, 4)`` is, and the measures it was judged on:

    - ``forward``: every optical axis within ``forward_deg`` of the mean axis (LLFF: a few phone photos of a
      scene in front; fern's axes lie within ~10°);
    - ``inward``: the axes spread more but converge on a point in front of at least 90% of the cameras (an
      orbit around an object or a table: beer's arc, up to 84°; a full orbit such as lego);
    - ``360``: neither (cameras looking outward, a room or a street all around).
    """
    from rawfield.capture.poses.model import look_at_centre

    z = c2w[:, :, 2] / np.linalg.norm(c2w[:, :, 2], axis=1, keepdims=True)
    m = z.mean(0)
    spread = float(np.degrees(np.arccos(np.clip(z @ (m / max(np.linalg.norm(m), 1e-12)), -1, 1))).max())
    centre = look_at_centre(c2w)
    to_c = centre - c2w[:, :, 3]
    dist = np.linalg.norm(to_c, axis=1)
    in_front = float(np.mean((to_c * z).sum(1) > 0))
    # how far each axis passes from the centre, relative to the camera's distance to it
    miss = np.linalg.norm(np.cross(z, to_c), axis=1) / np.maximum(dist, 1e-12)
    measures = {"axis_spread_deg": round(spread, 2), "mean_axis_norm": round(float(np.linalg.norm(m)), 3),
                "centre_in_front": round(in_front, 3), "median_axis_miss": round(float(np.median(miss)), 3)}
    if spread <= forward_deg:
        return "forward", measures
    if in_front >= 0.9 and float(np.median(miss)) < 0.5:
        return "inward", measures
    return "360", measures
