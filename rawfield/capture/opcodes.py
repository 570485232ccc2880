"""DNG opcode lists: the lens-shading ``GainMap`` (opcode 9) of OpcodeList2.

Phone DNGs carry their lens-shading (vignetting and colour-shading) correction as GainMap
opcodes in OpcodeList2 — usually four, one per Bayer site (``row_pitch = col_pitch = 2``).
LibRaw's PyPI wheels do not apply DNG opcodes, so :func:`rawfield.capture.read_raw` applies them
itself. Format (Adobe, *DNG Specification* 1.6, chapter 7; all values big-endian): a uint32
count, then per opcode ``id, version, flags, byte_count`` (uint32) and its parameters. A GainMap's
parameters are the area ``top, left, bottom, right, plane, planes, row_pitch, col_pitch`` (uint32),
``points_v, points_h`` (uint32), ``spacing_v, spacing_h, origin_v, origin_h`` (float64, in
coordinates relative to the image: 0 = top/left edge, 1 = bottom/right edge), ``map_planes``
(uint32) and the gains, float32 ``(points_v, points_h, map_planes)`` row-major.

A pixel at row ``r`` samples the map at ``((r + 0.5) / H − origin_v) / spacing_v`` (likewise for
columns), bilinearly, clamped at the map's edges; the gain multiplies the linearised value
(0 = black, 1 = white) and the result is clipped at 1 — as the DNG SDK's ``dng_opcode_GainMap``.
Opcodes other than GainMap are reported by :func:`parse_opcode_list` and left unapplied.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from rawfield.errors import InvalidInputError

GAIN_MAP = 9
OPCODE_NAMES = {1: "WarpRectilinear", 2: "WarpFisheye", 3: "FixVignetteRadial", 4: "FixBadPixelsConstant",
                5: "FixBadPixelsList", 6: "TrimBounds", 7: "MapTable", 8: "MapPolynomial", 9: "GainMap",
                10: "DeltaPerRow", 11: "DeltaPerColumn", 12: "ScalePerRow", 13: "ScalePerColumn",
                14: "WarpRectilinear2"}


@dataclass
class GainMap:
    """One GainMap opcode. ``gains (points_v, points_h, map_planes)`` float32; the area and pitch
    select the pixels it applies to (``bottom``/``right`` exclusive)."""

    gains: np.ndarray
    top: int = 0
    left: int = 0
    bottom: int = 2**31
    right: int = 2**31
    plane: int = 0
    planes: int = 1
    row_pitch: int = 1
    col_pitch: int = 1
    spacing: tuple[float, float] | None = None
    origin: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        self.gains = np.asarray(self.gains, dtype=np.float32)
        if self.gains.ndim == 2:
            self.gains = self.gains[..., None]
        pv, ph = self.gains.shape[:2]
        if self.spacing is None:  # points spread evenly from edge to edge
            self.spacing = (1.0 / max(pv - 1, 1), 1.0 / max(ph - 1, 1))

    def to_bytes(self) -> bytes:
        pv, ph, mp = self.gains.shape
        params = struct.pack(">8I", self.top, self.left, self.bottom, self.right, self.plane, self.planes,
                             self.row_pitch, self.col_pitch)
        params += struct.pack(">2I4dI", pv, ph, *self.spacing, *self.origin, mp)
        params += self.gains.astype(">f4").tobytes()
        return struct.pack(">4I", GAIN_MAP, 0x01030000, 0, len(params)) + params

    def gain_at(self, rows: np.ndarray, cols: np.ndarray, height: int, width: int, plane: int = 0) -> np.ndarray:
        """Bilinear gain ``(len(rows), len(cols))`` at pixel rows/columns of an ``height × width`` image."""
        g = self.gains[..., min(plane, self.gains.shape[2] - 1)].astype(np.float64)

        def axis(px: np.ndarray, size: int, origin: float, spacing: float, n: int):
            f = np.clip(((px + 0.5) / size - origin) / spacing, 0, n - 1)
            i0 = np.minimum(np.floor(f).astype(np.int64), n - 1)
            i1 = np.minimum(i0 + 1, n - 1)
            return i0, i1, f - i0

        r0, r1, fr = axis(np.asarray(rows, np.float64), height, self.origin[0], self.spacing[0], g.shape[0])
        c0, c1, fc = axis(np.asarray(cols, np.float64), width, self.origin[1], self.spacing[1], g.shape[1])
        top = g[r0][:, c0] * (1 - fc) + g[r0][:, c1] * fc
        bot = g[r1][:, c0] * (1 - fc) + g[r1][:, c1] * fc
        return top * (1 - fr[:, None]) + bot * fr[:, None]


def parse_opcode_list(blob: bytes) -> tuple[list[GainMap], list[str]]:
    """Decode an OpcodeList tag: its GainMaps, and the names of the other opcodes (not applied)."""
    blob = bytes(blob)
    try:
        (count,) = struct.unpack_from(">I", blob, 0)
        pos, maps, others = 4, [], []
        for _ in range(count):
            op, _version, _flags, size = struct.unpack_from(">4I", blob, pos)
            pos += 16
            body = blob[pos : pos + size]
            if len(body) != size:
                raise ValueError("truncated opcode")
            pos += size
            if op != GAIN_MAP:
                others.append(OPCODE_NAMES.get(op, f"opcode {op}"))
                continue
            area = struct.unpack_from(">8I", body, 0)
            pv, ph, sv, sh, ov, oh, mp = struct.unpack_from(">2I4dI", body, 32)
            gains = np.frombuffer(body, dtype=">f4", count=pv * ph * mp, offset=76).reshape(pv, ph, mp)
            maps.append(GainMap(gains.astype(np.float32), *area, spacing=(sv, sh), origin=(ov, oh)))
    except (struct.error, ValueError) as exc:
        raise InvalidInputError(f"malformed DNG opcode list ({exc})",
                                hint="the file's OpcodeList2 is damaged; re-export the DNG") from None
    return maps, others


def opcode_list_bytes(maps: list[GainMap]) -> bytes:
    """Encode GainMaps as an OpcodeList tag value (for writing DNGs)."""
    return struct.pack(">I", len(maps)) + b"".join(m.to_bytes() for m in maps)


def apply_gain_maps(x, maps: list[GainMap]):
    """Apply GainMaps to linearised data ``x (C, H, W)`` (0 = black, 1 = white; a numpy array or a
    tensor): each selected pixel is multiplied by its gain and clipped at 1 (DNG SDK). Returns a
    new array of the same kind."""
    is_np = isinstance(x, np.ndarray)
    out = np.array(x if is_np else x.detach().cpu().numpy(), dtype=np.float32, copy=True)
    c, h, w = out.shape
    for m in maps:
        rows = np.arange(m.top, min(m.bottom, h), m.row_pitch)
        cols = np.arange(m.left, min(m.right, w), m.col_pitch)
        if rows.size == 0 or cols.size == 0:
            continue
        for p in range(m.plane, min(m.plane + m.planes, c)):
            gain = m.gain_at(rows, cols, h, w, p - m.plane).astype(np.float32)
            sub = out[p][rows[:, None], cols[None, :]]
            out[p][rows[:, None], cols[None, :]] = np.minimum(sub * gain, 1.0)
    if is_np:
        return out
    import torch

    return torch.from_numpy(out).to(x)


def radial_gain_maps(strength: float, points: int = 9, cfa_sites: bool = True,
                     colour: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)) -> list[GainMap]:
    """Test/simulation helper: GainMaps that undo a radial falloff ``1 / (1 + strength·r²)``
    (``r`` = 1 at the corners), one per Bayer site (scaled per site by ``colour``) or one for all."""
    u = np.linspace(0, 1, points)
    r2 = ((u[:, None] - 0.5) ** 2 + (u[None, :] - 0.5) ** 2) / 0.5
    base = (1 + strength * r2).astype(np.float32)
    if not cfa_sites:
        return [GainMap(base)]
    return [GainMap(base * colour[2 * i + j], top=i, left=j, row_pitch=2, col_pitch=2)
            for i in range(2) for j in range(2)]
