"""The :class:`Dataset` type: a scene's posed frames, whatever layout it came in.

Exposure of a frame (ARCHITECTURE conventions): ``shutter [s] × ISO / f-number²``; ``gain`` is that
exposure relative to the longest training frame (a linear factor, 1 for the reference).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rawfield.capture.burst import Burst, Frame, bin2x2
from rawfield.capture.metadata import CameraMetadata
from rawfield.capture.poses.model import Poses
from rawfield.capture.raw import RawImage


@dataclass
class DatasetFrame:
    """One frame: ``name`` (the file stem, the key into :attr:`Dataset.poses`), its file, ``kind``
    (``raw`` or ``image``), ``split`` (``train`` or ``test``) and its capture: ``shutter`` (s),
    ``iso``, ``f_number`` when known (from the exiftool JSON of a RawNeRF scene, else the raw's EXIF)."""

    name: str
    path: Path
    kind: str = "raw"
    split: str = "train"
    shutter: float | None = None
    iso: float | None = None
    f_number: float | None = None

    @property
    def exposure(self) -> float | None:
        """``shutter × ISO / N²`` (N = 1 when unknown), None without shutter and ISO."""
        if self.shutter is None or self.iso is None:
            return None
        return self.shutter * self.iso / (self.f_number**2 if self.f_number else 1.0)


@dataclass
class Dataset:
    """A scene: frames, their poses (source units, one per frame, same names), the layout it was
    read from, and the ground truth of a test scene (a merged raw, e.g. ``hdrplus_test/merged.dng``).

    Attributes:
        root: the scene folder. layout: a key of :data:`~rawfield.capture.datasets.LAYOUTS`.
        frames: in file-name order. poses: :class:`~rawfield.capture.poses.Poses` (``names`` = frame names;
            ``near``/``far`` in source units when the layout gives them).
    """

    root: Path
    layout: str
    frames: list[DatasetFrame]
    poses: Poses | None
    ground_truth: Path | None = None
    notes: list[str] = field(default_factory=list)

    def names(self, split: str | None = "train") -> list[str]:
        """Frame names of ``split`` (None: all)."""
        return [f.name for f in self.frames if split is None or f.split == split]

    def frame(self, name: str) -> DatasetFrame:
        return next(f for f in self.frames if f.name == name)

    @property
    def kind(self) -> str:
        """``raw`` or ``image`` (a scene holds one kind)."""
        return self.frames[0].kind

    def burst(self, split: str | None = "train", binning: int = 1, size: int | None = None) -> Burst | ImageFrames:
        """The frames of ``split`` as a lazily decoded :class:`~rawfield.capture.burst.Burst` (raw
        frames; headers checked for one camera and size) or :class:`ImageFrames`, ``binning`` 1 or 2;
        image frames area-resized so their longer side is at most ``size`` px (None: as stored).
        Gains are exposures relative to the longest training frame."""
        chosen = [f for f in self.frames if split is None or f.split == split]
        exposures = {f.name: f.exposure for f in self.frames if f.split == "train"}
        ref = max((e for e in exposures.values() if e), default=None)
        if self.kind == "image":
            return ImageFrames([f.path for f in chosen], binning=binning, size=size)
        burst = Burst.from_files([f.path for f in chosen], binning=binning)
        if ref is not None and all(f.exposure for f in chosen):
            by_name = {f.name: f for f in chosen}
            for fr in burst.frames:
                fr.gain = by_name[fr.name].exposure / ref
        return burst


class ImageFrames(Burst):
    """Image files (PNG/JPEG/EXR/TIFF) as a burst of linear RGB frames: a
    :class:`~rawfield.capture.burst.Burst` whose ``frames[i]`` decodes to a
    :class:`~rawfield.capture.raw.RawImage` with ``cfa`` None, black 0, white 1 (``binning`` 2: a 2×2
    area mean). 8/16-bit files are sRGB-decoded to linear light; all gains are 1 (an image file's
    exposure is already baked in). ``size``: the longer side is area-downscaled in linear light to at
    most this many px (before binning; None: as stored)."""

    def __init__(self, paths: list[Path], *, binning: int = 1, size: int | None = None) -> None:
        from rawfield.imageio import image_size

        frames = []
        self.size = size
        for p in paths:
            w, h = image_size(p)
            if size and max(w, h) > size:
                s = size / max(w, h)
                w, h = max(1, round(w * s)), max(1, round(h * s))
            frames.append(Frame(Path(p), w // binning, h // binning, None, CameraMetadata(), 1.0, (w, h)))
        super().__init__(frames, binning=binning, apply_opcodes=False)

    def __getitem__(self, i: int) -> RawImage:
        from rawfield.imageio import load_linear

        x = load_linear(self.frames[i].path, max_size=self.size).numpy()
        if self.binning == 2:
            x = np.ascontiguousarray(bin2x2(x, None))
        one = np.ones((1, 1, 1), dtype=np.float32)
        return RawImage(x, 0 * one, one, None, CameraMetadata(), self.frames[i].path)

    @property
    def camera(self) -> str:
        return "image files"
