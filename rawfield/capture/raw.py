"""Reading raw files: :func:`read_raw` (rawpy/LibRaw) and :func:`read_bayer_array` (headerless data).

Supported: Bayer CFAs (RGGB, BGGR, GRBG, GBRG) and 3-colour LinearRaw / already-demosaiced files
(rawpy ``RawType.Stack``: DNG LinearRaw such as Apple ProRAW, film-scanner NEFs, Kodak YRGB), read
as 3-channel linear data so that the ISP skips demosaicing. Non-Bayer CFAs (Fuji X-Trans 6x6,
CYGM and other 4-colour sensors) raise :class:`UnsupportedRawError` naming the pattern.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rawfield.capture.metadata import CameraMetadata, build_metadata, read_tiff_tags
from rawfield.errors import InvalidInputError, RawDecodeError, UnsupportedRawError
from rawfield.isp.cfa import BAYER_PATTERNS, check_cfa, tile_pattern

if TYPE_CHECKING:
    import torch


class RawImage:
    """A decoded raw frame, in raw counts (not normalised).

    Attributes:
        data: float32 tensor ``(1, H, W)`` Bayer mosaic of the visible area, or ``(3, H, W)`` linear RGB.
        black: float32 black level broadcastable to ``data``: a per-pixel ``(1, H, W)`` map for
            Bayer data whose CFA sites differ, ``(1, 1, 1)`` when they agree, ``(3, 1, 1)`` per
            channel for linear data.
        white: float32 white (saturation) level, same broadcasting as ``black``.
        cfa: canonical Bayer name, or None for linear (no-CFA) data.
        metadata: :class:`CameraMetadata`.
        path: source file (None for in-memory arrays).
        black_periodic: True when ``black`` repeats with the 2x2 CFA tile (no DNG row/column deltas).

    The arrays are held as numpy and become tensors (sharing memory) on first access of ``data``,
    ``black`` or ``white``, so the fused develop path, which reads :attr:`array`, never imports torch.
    Arguments may be numpy arrays or tensors.
    """

    def __init__(self, data, black, white, cfa: str | None, metadata: CameraMetadata | None = None,
                 path: Path | None = None, black_periodic: bool = True) -> None:
        self._arrays = {"data": data, "black": black, "white": white}
        self.cfa = cfa
        self.metadata = metadata if metadata is not None else CameraMetadata()
        self.path = path
        self.black_periodic = black_periodic

    def _tensor(self, key: str) -> torch.Tensor:
        v = self._arrays[key]
        if isinstance(v, np.ndarray):
            import torch

            v = self._arrays[key] = torch.from_numpy(v)
        return v

    def _numpy(self, key: str) -> np.ndarray:
        v = self._arrays[key]
        return v if isinstance(v, np.ndarray) else v.detach().cpu().numpy()

    @property
    def data(self) -> torch.Tensor:
        return self._tensor("data")

    @property
    def black(self) -> torch.Tensor:
        return self._tensor("black")

    @property
    def white(self) -> torch.Tensor:
        return self._tensor("white")

    @property
    def array(self) -> np.ndarray:
        """``data`` as a float32 numpy array (no copy)."""
        return self._numpy("data")

    @property
    def height(self) -> int:
        return int(self._arrays["data"].shape[-2])

    @property
    def width(self) -> int:
        return int(self._arrays["data"].shape[-1])

    @property
    def is_linear(self) -> bool:
        """True for 3-channel LinearRaw data (no demosaic needed)."""
        return self.cfa is None

    @property
    def saturated(self) -> torch.Tensor:
        """Bool mask (shape of ``data``) of samples at or above the white level."""
        from rawfield.isp.levels import saturation_mask

        return saturation_mask(self.data, self.white)

    def normalised(self) -> torch.Tensor:
        """``levels(data, black, white)``: 0 = black, 1 = white, unclamped."""
        from rawfield.isp.levels import levels

        return levels(self.data, self.black, self.white)

    def black_level_2x2(self) -> list[float]:
        """Black level of the 2x2 CFA positions in row-major order (per channel R, G, B, G for linear)."""
        black = self._numpy("black")
        if self.is_linear:
            v = black.flatten().tolist()
            return [v[0], v[1], v[2], v[1]]
        b = black[0]
        if b.shape[-2] < 2 or b.shape[-1] < 2:
            return [float(b.flatten()[0])] * 4
        return [float(b[0, 0]), float(b[0, 1]), float(b[1, 0]), float(b[1, 1])]

    def white_level_2x2(self) -> list[float]:
        """White level of the 2x2 CFA positions (row-major), like :meth:`black_level_2x2`."""
        white = self._numpy("white")
        if white.size == 1 or self.is_linear:
            return [float(white.max())] * 4
        return [float(white[0, 0, 0]), float(white[0, 0, 1]), float(white[0, 1, 0]), float(white[0, 1, 1])]

    def white_level_max(self) -> float:
        return float(self._numpy("white").max())


def _cfa_name(raw, path: Path) -> str:
    pattern = raw.raw_pattern
    desc = raw.color_desc.decode("ascii", "replace")
    if pattern is None:
        raise UnsupportedRawError("no CFA pattern reported", path=path)
    letters = [[desc[int(c)] if int(c) < len(desc) else "?" for c in row] for row in np.asarray(pattern)]
    text = "/".join("".join(r) for r in letters)
    if np.asarray(pattern).shape != (2, 2):
        raise UnsupportedRawError(
            f"non-Bayer CFA {np.asarray(pattern).shape[0]}x{np.asarray(pattern).shape[1]} ({text})",
            path=path, hint="X-Trans and other non-2x2 sensors are not supported; convert to a LinearRaw DNG")
    name = "".join(letters[0] + letters[1])
    if name not in BAYER_PATTERNS:
        raise UnsupportedRawError(f"CFA {text} (colours {desc!r}) is not an RGB Bayer pattern", path=path,
                                  hint="4-colour (CYGM, RGBE) sensors are not supported")
    return name


def _libraw_error(exc: Exception, path: Path) -> Exception:
    import rawpy

    if isinstance(exc, rawpy.LibRawFileUnsupportedError):
        return UnsupportedRawError("LibRaw cannot decode this file (unsupported format, or not a raw file)",
                                   path=path, hint="convert it to DNG (e.g. Adobe DNG Converter) or check the file")
    if isinstance(exc, rawpy.LibRawIOError | rawpy.LibRawDataError):
        return RawDecodeError(f"truncated or corrupt raw data ({exc})", path=path,
                              hint="copy the file again from the camera/card; the file on disk is incomplete")
    return RawDecodeError(f"raw decode failed: {exc}", path=path, hint="check that this is a camera raw file")


def read_raw(path: str | Path, *, apply_opcodes: bool = True) -> RawImage:
    """Decode a raw file with rawpy into a :class:`RawImage` (see module doc for what is supported).

    ``apply_opcodes``: apply the DNG OpcodeList2 lens-shading GainMaps (:mod:`rawfield.capture.opcodes`;
    LibRaw's wheels skip them); the names of opcodes applied and skipped go to ``metadata.extra``.

    Raises:
        RawDecodeError: missing, truncated or corrupt files, non-raw files.
        UnsupportedRawError: formats LibRaw refuses (e.g. GoPro GPR) and non-Bayer CFAs.
    """
    import rawpy

    path = Path(path)
    if not path.is_file():
        raise RawDecodeError("file not found", path=path, hint="check the path")
    try:
        with rawpy.imread(str(path)) as raw:
            kind = raw.raw_type
            visible = np.array(raw.raw_image_visible, copy=True)
            black_pc = np.asarray(raw.black_level_per_channel, dtype=np.float32)
            white_pc = raw.camera_white_level_per_channel
            white_level = float(raw.white_level)
            if kind == rawpy.RawType.Flat:
                cfa = _cfa_name(raw, path)
                colors = np.asarray(raw.raw_colors_visible)
            else:
                cfa, colors = None, None
                if raw.num_colors != 3:
                    raise UnsupportedRawError(f"linear raw with {raw.num_colors} colours", path=path,
                                              hint="only 3-colour linear data is supported")
            tags = read_tiff_tags(path)
            metadata = build_metadata(path, raw, tags)
    except (RawDecodeError, InvalidInputError):
        raise
    except rawpy.LibRawError as exc:
        raise _libraw_error(exc, path) from None
    except (OSError, ValueError) as exc:
        raise RawDecodeError(f"cannot read file: {exc}", path=path) from None

    if cfa is not None:
        data = visible.astype(np.float32)[None]
        h, w = data.shape[-2:]
        tile = np.ascontiguousarray(colors[:2, :2]).astype(np.int64)  # colour index per 2x2 site
        black = _site_map(black_pc[tile], h, w)
        if white_pc is not None and any(white_pc):
            white = _site_map(np.asarray(white_pc, dtype=np.float32)[tile], h, w)
        else:
            white = np.full((1, 1, 1), white_level, np.float32)
        deltas = _black_deltas(tags, h, w)
        periodic = deltas is None
        if deltas is not None:
            black = np.broadcast_to(black, (1, h, w)) + deltas
    else:
        rgb = visible[..., :3] if visible.ndim == 3 else np.repeat(visible[..., None], 3, -1)
        data = np.ascontiguousarray(rgb.transpose(2, 0, 1)).astype(np.float32)
        black = black_pc[:3].copy().reshape(3, 1, 1)
        if float(data.max()) > white_level:  # LibRaw rescaled 8-bit data to 16 bits
            white_level = 65535.0
        white = np.full((3, 1, 1), white_level, np.float32)
        periodic = True
    if apply_opcodes and tags.get("OpcodeList2") is not None:
        data = _apply_opcode_list(data, black, white, tags["OpcodeList2"], metadata, path)
    return RawImage(data=data, black=black, white=white, cfa=cfa, metadata=metadata, path=path,
                    black_periodic=periodic)


def _apply_opcode_list(data: np.ndarray, black: np.ndarray, white: np.ndarray, blob, metadata, path: Path):
    from rawfield.capture.opcodes import apply_gain_maps, parse_opcode_list

    try:
        maps, others = parse_opcode_list(blob)
    except InvalidInputError as exc:
        raise RawDecodeError(exc.message, path=path, hint=exc.hint) from None
    if others:
        metadata.extra["opcodes_skipped"] = others
    if not maps:
        return data
    scale = white - black
    linear = apply_gain_maps((data - black) / scale, maps)
    metadata.extra["opcodes_applied"] = [f"GainMap x{len(maps)}"]
    return linear * scale + black


@dataclass
class RawHeader:
    """What a raw file says about itself without decoding its pixels."""

    path: Path
    width: int
    height: int
    cfa: str | None
    metadata: CameraMetadata


def read_raw_header(path: str | Path) -> RawHeader:
    """Size, CFA and :class:`CameraMetadata` of a raw file; the pixel data is not unpacked
    (milliseconds per file). Raises like :func:`read_raw`."""
    import rawpy

    path = Path(path)
    if not path.is_file():
        raise RawDecodeError("file not found", path=path, hint="check the path")
    try:
        with rawpy.imread(str(path)) as raw:
            cfa = _cfa_name(raw, path) if raw.raw_type == rawpy.RawType.Flat else None
            metadata = build_metadata(path, raw, read_tiff_tags(path))
            return RawHeader(path, int(raw.sizes.width), int(raw.sizes.height), cfa, metadata)
    except RawDecodeError:
        raise
    except rawpy.LibRawError as exc:
        raise _libraw_error(exc, path) from None
    except (OSError, ValueError) as exc:
        raise RawDecodeError(f"cannot read file: {exc}", path=path) from None


def _site_map(values: np.ndarray, h: int, w: int) -> np.ndarray:
    """A 2x2 per-site level as ``(1, 1, 1)`` when all four agree (no per-pixel map), else ``(1, H, W)``."""
    values = np.asarray(values, dtype=np.float32)
    if bool((values == values.flatten()[0]).all()):
        return values.flatten()[:1].reshape(1, 1, 1).copy()
    return np.ascontiguousarray(tile_pattern(values, h, w))[None]


def _black_deltas(tags: dict, h: int, w: int) -> np.ndarray | None:
    """DNG BlackLevelDeltaH (per column) + BlackLevelDeltaV (per row), or None when absent."""
    dh, dv = tags.get("BlackLevelDeltaH"), tags.get("BlackLevelDeltaV")
    if dh is None and dv is None:
        return None
    out = np.zeros((1, h, w), np.float32)
    if dh is not None and np.size(dh) == w:
        out = out + np.asarray(dh, dtype=np.float32).reshape(1, 1, w)
    if dv is not None and np.size(dv) == h:
        out = out + np.asarray(dv, dtype=np.float32).reshape(1, h, 1)
    return out


def read_bayer_array(array, *, cfa: str, black: float | np.ndarray = 0.0,
                     white: float = 65535.0, wb: np.ndarray | None = None,
                     xyz_to_camera: np.ndarray | None = None, metadata: CameraMetadata | None = None,
                     path: str | Path | None = None) -> RawImage:
    """Wrap a headerless Bayer array (e.g. ``np.fromfile(f, '<u2').reshape(512, 768)``) as a RawImage.

    Args:
        array: ``(H, W)`` raw counts.
        cfa: Bayer name. black: scalar or ``(2, 2)`` pattern (row-major CFA positions). white: level.
        wb: as-shot R, G, B multipliers (normalised to G = 1).
        xyz_to_camera: optional ``(3, 3)`` XYZ→camera matrix (a D65 ColorMatrix).
    """
    from rawfield.isp.camera_colour import ColourCalibration

    a = np.asarray(array.detach().cpu() if hasattr(array, "detach") else array, dtype=np.float32)
    if a.ndim != 2:
        raise InvalidInputError(f"read_bayer_array: expected (H, W), got {tuple(a.shape)}", path=path)
    name = check_cfa(cfa)
    b = np.asarray(black, dtype=np.float32)
    bmap = np.ascontiguousarray(tile_pattern(b.reshape(2, 2), *a.shape))[None] if b.ndim == 2 else b.reshape(1, 1, 1)
    md = metadata or CameraMetadata()
    if wb is not None:
        g = np.asarray(wb, dtype=np.float64)[:3]
        md.as_shot_wb = g / g[1]
    if xyz_to_camera is not None:
        md.calibration = ColourCalibration((np.asarray(xyz_to_camera, dtype=np.float64),), (6504.0,), source="user")
    return RawImage(data=np.ascontiguousarray(a)[None], black=bmap, white=np.full((1, 1, 1), float(white), np.float32),
                    cfa=name,
                    metadata=md, path=Path(path) if path is not None else None)


def describe(path: str | Path) -> dict:
    """The record ``rawfield inspect`` prints for one raw file: camera, size, CFA, black/white level,
    as-shot WB, exposure, orientation, colour calibration and noise profile (JSON-ready)."""
    raw = read_raw(path)
    md = raw.metadata.to_dict()
    return {
        "path": str(path),
        "make": md["make"],
        "model": md["model"],
        "width": raw.width,
        "height": raw.height,
        "cfa": raw.cfa,
        "black_level": raw.black_level_2x2(),
        "white_level": raw.white_level_max(),
        "as_shot_wb": md["as_shot_wb"],
        "iso": md["iso"],
        "exposure_time": md["exposure_time"],
        "f_number": md["f_number"],
        "focal_length": md["focal_length"],
        "timestamp": md["timestamp"],
        "orientation": md["orientation"],
        "linear_raw": raw.is_linear,
        "dng": md["is_dng"],
        "colour_source": md["colour_source"],
        "camera_to_xyz": md["camera_to_xyz"],
        "noise_profile": md["noise_profile"],
        "baseline_exposure": md["baseline_exposure"],
    }
