"""A folder of raw files as one burst: capture order, per-frame exposure, consistency checks,
Bayer-aware 2×2 binning and lazy loading.

Opening a burst reads only the file headers (:func:`read_raw_header`); pixels are decoded when a
frame is indexed, so a 30-frame 12 MP burst costs one frame of memory at a time (48 MB as float32
per 12 MP mosaic, a quarter of that binned).

Exposure of a frame (ARCHITECTURE conventions): ``shutter [s] × ISO / f-number²``, relative to
the burst's longest exposure (the reference, gain 1): a linear factor, called ``gain``. Binning
averages the four same-colour pixels of each 4×4 block, so a Bayer mosaic stays a Bayer mosaic of
the same CFA at half the size (noise variance ÷ 4, as the sum of four independent samples ÷ 4²).
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rawfield.capture.metadata import CameraMetadata
from rawfield.capture.raw import RawHeader, RawImage, read_raw, read_raw_header
from rawfield.errors import BurstError, InvalidInputError

RAW_EXTENSIONS = frozenset(
    ".dng .cr2 .cr3 .crw .nef .nrw .arw .srf .sr2 .raf .orf .rw2 .pef .srw .kdc .dcr .mrw .3fr .erf "
    ".mef .mos .raw .x3f .gpr .iiq .rwl".split())


def collect_inputs(inputs: Iterable[str | Path], recursive: bool = False) -> list[Path]:
    """Files as given plus raw files in given folders (extensions matched case-insensitively),
    sorted and de-duplicated. Missing paths raise :class:`InvalidInputError`."""
    out: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            it = p.rglob("*") if recursive else p.iterdir()
            out += sorted(f for f in it if f.is_file() and f.suffix.lower() in RAW_EXTENSIONS)
        elif p.is_file():
            out.append(p)
        else:
            raise InvalidInputError("no such file or folder", path=p, hint="check the path")
    seen: set[Path] = set()
    unique = []
    for f in out:
        key = f.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(f)
    return unique


def bin2x2(x, cfa: str | None):
    """Bayer-aware 2×2 binning of ``(C, H, W)`` (a numpy array or a tensor, returned in kind): a
    mosaic (``cfa`` set) averages the same-colour
    pixels of each 4×4 block into a half-size mosaic of the same CFA; linear RGB averages 2×2.
    ``H, W`` are cropped to multiples of 4 (mosaic) or 2 (RGB)."""
    c, h, w = x.shape
    if cfa is None:
        h2, w2 = h // 2 * 2, w // 2 * 2
        return x[:, :h2, :w2].reshape(c, h2 // 2, 2, w2 // 2, 2).mean((2, 4))
    h4, w4 = h // 4 * 4, w // 4 * 4
    if h4 == 0 or w4 == 0:
        raise InvalidInputError(f"a {h}x{w} mosaic is too small to bin (needs 4x4)")
    y = x[:, :h4, :w4].reshape(c, h4 // 4, 2, 2, w4 // 4, 2, 2)  # (block row, a, phase p, block col, b, phase q)
    return y.mean((2, 5)).reshape(c, h4 // 2, w4 // 2)


@dataclass
class Frame:
    """One frame's header: file, size (after binning), CFA, metadata and ``gain``, its exposure
    relative to the burst's reference (a linear factor, 1 for the longest exposure)."""

    path: Path
    width: int
    height: int
    cfa: str | None
    metadata: CameraMetadata
    gain: float = 1.0
    full_size: tuple[int, int] | None = None
    """``(width, height)`` of the file before binning (binning crops to a multiple of the block)."""

    @property
    def name(self) -> str:
        return self.path.stem


def _absolute_exposure(h: RawHeader) -> float | None:
    md = h.metadata
    if md.exposure_time is None or md.iso is None:
        return None
    return md.exposure_time * md.iso / (md.f_number**2 if md.f_number else 1.0)


class Burst:
    """Frames of one camera in capture order; ``burst[i]`` decodes frame ``i`` (binned if asked).

    Attributes:
        frames: :class:`Frame` headers in capture order (timestamp, then file name).
        binning: 1 (full resolution) or 2 (Bayer-aware 2×2 binning on load).
    """

    def __init__(self, frames: list[Frame], *, binning: int = 1, apply_opcodes: bool = True) -> None:
        if binning not in (1, 2):
            raise InvalidInputError(f"binning must be 1 or 2, got {binning}")
        self.frames, self.binning, self.apply_opcodes = frames, binning, apply_opcodes

    @classmethod
    def from_folder(cls, folder: str | Path, *, binning: int = 1, recursive: bool = False,
                    apply_opcodes: bool = True, min_frames: int = 1) -> Burst:
        """Open every raw file in ``folder`` (headers only). Raises :class:`BurstError` for an
        empty folder, fewer than ``min_frames`` frames, frames that differ in camera, size or
        CFA (naming the odd file), or exposure data present in some frames only."""
        folder = Path(folder)
        if not folder.is_dir():
            raise BurstError("not a folder", path=folder, hint="give the folder that holds the raw files")
        paths = collect_inputs([folder], recursive=recursive)
        if not paths:
            raise BurstError("no raw files in the folder", path=folder,
                             hint=f"put the burst's raw files here ({', '.join(sorted(RAW_EXTENSIONS)[:6])} ...)")
        if len(paths) < min_frames:
            raise BurstError(f"{len(paths)} raw file(s); at least {min_frames} are needed", path=folder,
                             hint="capture more frames of the scene from different viewpoints")
        return cls.from_files(paths, binning=binning, apply_opcodes=apply_opcodes)

    @classmethod
    def from_files(cls, paths: list[str | Path], *, binning: int = 1, apply_opcodes: bool = True) -> Burst:
        headers = [read_raw_header(p) for p in paths]
        if not headers:
            raise BurstError("no raw files given")
        ref = headers[0]
        for h in headers[1:]:
            for what, a, b in (("camera", (ref.metadata.make, ref.metadata.model), (h.metadata.make, h.metadata.model)),
                               ("size", (ref.width, ref.height), (h.width, h.height)),
                               ("CFA", ref.cfa, h.cfa)):
                if a != b:
                    raise BurstError(f"{what} {_fmt(b)} differs from {_fmt(a)} of {ref.path.name}", path=h.path,
                                     hint="a burst holds frames of one camera at one size; move this file out")
        exp = [_absolute_exposure(h) for h in headers]
        missing = [h.path.name for h, e in zip(headers, exp, strict=True) if e is None]
        if missing and len(missing) < len(headers):
            raise BurstError(f"no shutter/ISO in {', '.join(missing)} while other frames have them",
                             path=headers[0].path.parent, hint="use frames whose EXIF is intact")
        emax = max(exp) if not missing else 1.0
        epoch = _dt.datetime(1970, 1, 1)
        has_time = all(h.metadata.timestamp is not None for h in headers)
        order = sorted(range(len(headers)), key=lambda i: ((headers[i].metadata.timestamp or epoch) if has_time
                                                           else epoch, headers[i].path.name))
        frames = [Frame(headers[i].path, *_binned_size(headers[i], binning), headers[i].cfa, headers[i].metadata,
                        1.0 if missing else exp[i] / emax, (headers[i].width, headers[i].height)) for i in order]
        return cls(frames, binning=binning, apply_opcodes=apply_opcodes)

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> RawImage:
        f = self.frames[i]
        raw = read_raw(f.path, apply_opcodes=self.apply_opcodes)
        if self.binning == 2:
            data = raw.array

            def b(t: np.ndarray) -> np.ndarray:
                return np.ascontiguousarray(bin2x2(np.broadcast_to(t, data.shape), raw.cfa)) if t.shape[-1] > 1 else t

            raw = RawImage(np.ascontiguousarray(bin2x2(data, raw.cfa)), b(raw._numpy("black")), b(raw._numpy("white")),
                           raw.cfa, raw.metadata, raw.path, raw.black_periodic)
        return raw

    def __iter__(self) -> Iterator[RawImage]:
        return (self[i] for i in range(len(self)))

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.frames]

    @property
    def gains(self) -> np.ndarray:
        """Relative exposure per frame ``(N,)`` as linear gains, 1 for the longest."""
        return np.array([f.gain for f in self.frames])

    @property
    def camera(self) -> str:
        md = self.frames[0].metadata
        return " ".join(x for x in (md.make, md.model) if x) or "unknown camera"


def _binned_size(h: RawHeader, binning: int) -> tuple[int, int]:
    if binning == 1:
        return h.width, h.height
    block = 4 if h.cfa is not None else 2
    return h.width // block * block // 2, h.height // block * block // 2


def _fmt(v) -> str:
    if isinstance(v, tuple) and len(v) == 2 and all(isinstance(x, int) for x in v):
        return f"{v[0]}x{v[1]}"
    if isinstance(v, tuple):
        return " ".join(str(x) for x in v if x) or "unknown"
    return str(v)
