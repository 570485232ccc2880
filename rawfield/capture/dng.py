"""Write real DNG files with tifffile (synthetic captures, simulated bursts, test fixtures).

The files follow DNG 1.4 closely enough that LibRaw (rawpy) and Adobe readers decode them: one
uncompressed 16-bit IFD, CFA (PhotometricInterpretation 32803) or LinearRaw (34892) data, with
the colour, white-balance, level, exposure and noise tags. Writes are atomic (temporary file,
then rename).
"""

from __future__ import annotations

import os
import struct
from fractions import Fraction
from pathlib import Path

import numpy as np

from rawfield._fs import atomic_path
from rawfield.errors import InvalidInputError
from rawfield.isp.cfa import check_cfa

_CFA_CODES = {"R": 0, "G": 1, "B": 2}
_EXIF_PLACEHOLDER = 34664  # the tag just below ExifIFD (34665), so IFD0 stays sorted


def _srational(values, den: int = 1_000_000) -> tuple[int, ...]:
    out: list[int] = []
    for v in np.ravel(values):
        out += [int(round(float(v) * den)), den]
    return tuple(out)


def _rational(values) -> tuple[int, ...]:
    out: list[int] = []
    for v in np.ravel(values):
        f = Fraction(float(v)).limit_denominator(1_000_000)
        out += [f.numerator, f.denominator]
    return tuple(out)


def write_dng(path: str | Path, data: np.ndarray, *, cfa: str | None = "RGGB",
              black_level: float | np.ndarray = 0.0, white_level: int = 65535,
              as_shot_neutral: np.ndarray | None = None, color_matrix: np.ndarray | None = None,
              calibration_illuminant: int = 21, color_matrix2: np.ndarray | None = None,
              calibration_illuminant2: int = 17, forward_matrix: np.ndarray | None = None,
              exposure_time: float | None = None, iso: float | None = None, f_number: float | None = None,
              focal_length: float | None = None, noise_profile: list[tuple[float, float]] | None = None,
              baseline_exposure: float | None = None, make: str | None = "rawfield", model: str | None = "Synthetic",
              unique_camera_model: str | None = None, orientation: int = 1, datetime: str | None = None,
              gain_maps: list | None = None) -> Path:
    """Write ``data`` as a DNG and return its path.

    Args:
        data: ``(H, W)`` uint16 Bayer mosaic (with ``cfa``) or ``(H, W, 3)`` uint16 LinearRaw (``cfa=None``).
        black_level: scalar, or a ``(2, 2)`` pattern (BlackLevelRepeatDim 2x2) for Bayer data.
        white_level: saturation level in counts.
        as_shot_neutral: camera neutral ``(3,)`` (WB multipliers are its reciprocal).
        color_matrix: XYZ→camera ``(3, 3)`` under ``calibration_illuminant`` (EXIF code; 21 = D65).
        noise_profile: ``[(S, O)]`` per plane (or one pair for all): variance = S·x + O, x in [0, 1].
        gain_maps: :class:`rawfield.capture.opcodes.GainMap` list written as OpcodeList2 (lens shading).
        make, model: TIFF Make/Model (None: left out); ``unique_camera_model`` defaults to "make model".
    """
    import tifffile

    path = Path(path)
    data = np.asarray(data)
    if data.dtype != np.uint16:
        raise InvalidInputError(f"write_dng: data must be uint16, got {data.dtype}", path=path)
    linear = cfa is None
    if linear != (data.ndim == 3):
        raise InvalidInputError("write_dng: give (H, W) with a cfa, or (H, W, 3) with cfa=None", path=path)
    unique = unique_camera_model or " ".join(v for v in (make, model) if v) or "unknown"
    tags: list[tuple] = [
        (254, "I", 1, 0, True),  # NewSubfileType: main image
        *([(271, "s", 0, make, True)] if make else []),
        *([(272, "s", 0, model, True)] if model else []),
        (274, "H", 1, int(orientation), True),
        (50706, "B", 4, (1, 4, 0, 0), True),  # DNGVersion
        (50707, "B", 4, (1, 1, 0, 0), True),  # DNGBackwardVersion
        (50708, "s", 0, unique, True),  # UniqueCameraModel
        (50717, "I", 1, int(white_level), True),
    ]
    black = np.asarray(black_level, dtype=np.float64)
    if black.ndim == 0:
        tags.append((50714, "2I", 1, _rational([black])[:2], True))
    else:
        if black.shape != (2, 2) or linear:
            raise InvalidInputError("write_dng: a black-level pattern must be (2, 2) on Bayer data", path=path)
        tags.append((50713, "H", 2, (2, 2), True))  # BlackLevelRepeatDim
        tags.append((50714, "2I", 4, _rational(black), True))
    if not linear:
        name = check_cfa(cfa)
        tags += [(33421, "H", 2, (2, 2), True), (33422, "B", 4, tuple(_CFA_CODES[c] for c in name), True),
                 (50710, "B", 3, (0, 1, 2), True)]  # CFAPlaneColor
    if color_matrix is not None:
        tags += [(50721, "2i", 9, _srational(color_matrix, 10000), True),
                 (50778, "H", 1, int(calibration_illuminant), True)]
    if color_matrix2 is not None:
        tags += [(50722, "2i", 9, _srational(color_matrix2, 10000), True),
                 (50779, "H", 1, int(calibration_illuminant2), True)]
    if forward_matrix is not None:
        tags.append((50964, "2i", 9, _srational(forward_matrix, 10000), True))
    if as_shot_neutral is not None:
        tags.append((50728, "2I", 3, _rational(as_shot_neutral), True))
    exif: list[tuple[int, int, bytes]] = []  # also in an EXIF IFD, where LibRaw reads them
    if exposure_time is not None:
        tags.append((33434, "2I", 1, _rational([exposure_time]), True))
        exif.append((33434, 5, struct.pack("<2I", *_rational([exposure_time]))))
    if f_number is not None:
        tags.append((33437, "2I", 1, _rational([f_number]), True))
        exif.append((33437, 5, struct.pack("<2I", *_rational([f_number]))))
    if iso is not None:
        tags.append((34855, "H", 1, int(round(iso)), True))
        exif.append((34855, 3, struct.pack("<H", int(round(iso)))))
    if exif:
        tags.append((_EXIF_PLACEHOLDER, "I", 1, 0, True))  # becomes the ExifIFD pointer after writing
    if focal_length is not None:
        tags.append((37386, "2I", 1, _rational([focal_length]), True))
    if datetime is not None:
        tags.append((36867, "s", 0, datetime, True))
    if baseline_exposure is not None:
        tags.append((50730, "2i", 1, _srational([baseline_exposure], 1000), True))
    if noise_profile is not None:
        flat = [float(v) for pair in noise_profile for v in pair]
        tags.append((51041, "d", len(flat), tuple(flat), True))

    if gain_maps:
        from rawfield.capture.opcodes import opcode_list_bytes

        blob = opcode_list_bytes(gain_maps)
        tags.append((51009, 7, len(blob), blob, True))  # OpcodeList2, UNDEFINED

    with atomic_path(path, ".dng") as tmp:
        tifffile.imwrite(tmp, data, photometric=34892 if linear else 32803, planarconfig="contig",
                         extratags=tags, metadata=None, software="rawfield", byteorder="<")
        if exif:
            _append_exif_ifd(tmp, exif)
    return path


def _append_exif_ifd(path: str, entries: list[tuple[int, int, bytes]]) -> None:
    """Append a little-endian EXIF IFD to a TIFF and point IFD0's ExifIFD tag (34665) at it."""
    import tifffile

    with tifffile.TiffFile(path) as tif:
        tag = tif.pages[0].tags[_EXIF_PLACEHOLDER]
        entry, pointer = tag.offset, tag.valueoffset
    with open(path, "r+b") as f:
        f.seek(0, os.SEEK_END)
        start = f.tell() + (f.tell() & 1)
        entries = sorted(entries)
        data_at = start + 2 + 12 * len(entries) + 4
        table, blob = b"", b""
        for tag, typ, value in entries:
            size = {3: 2, 4: 4, 5: 8}[typ]
            count = len(value) // size
            if len(value) <= 4:
                table += struct.pack("<HHI", tag, typ, count) + value.ljust(4, b"\0")
            else:
                table += struct.pack("<HHII", tag, typ, count, data_at + len(blob))
                blob += value
        f.seek(start)
        f.write(struct.pack("<H", len(entries)) + table + struct.pack("<I", 0) + blob)
        f.seek(pointer)
        f.write(struct.pack("<I", start))
        f.seek(entry)  # tifffile will not write tag 34665 itself: rename the placeholder (order kept)
        f.write(struct.pack("<H", 34665))

