"""Camera metadata of a raw file: EXIF basics, white balance, colour calibration, noise profile.

TIFF-based raws (DNG, NEF, CR2, ARW, KDC ...) have their tags read with tifffile from IFD0, the
EXIF IFD and the SubIFDs (the raw IFD, NewSubfileType 0, wins for per-image tags); LibRaw (rawpy)
fills what the tags lack (ISO, shutter, aperture, focal length, timestamp, white balance, and the
Adobe XYZ→camera matrix for non-DNG files).
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rawfield.isp.camera_colour import ILLUMINANT_CCT, ColourCalibration

# TIFF/EXIF/DNG tag codes used here.
TAG = {
    "Make": 271, "Model": 272, "Orientation": 274, "DateTime": 306, "ExifIFD": 34665,
    "ExposureTime": 33434, "FNumber": 33437, "ISO": 34855, "DateTimeOriginal": 36867, "FocalLength": 37386,
    "NewSubfileType": 254, "DNGVersion": 50706, "UniqueCameraModel": 50708,
    "BlackLevelRepeatDim": 50713, "BlackLevel": 50714, "BlackLevelDeltaH": 50715, "BlackLevelDeltaV": 50716,
    "WhiteLevel": 50717, "ColorMatrix1": 50721, "ColorMatrix2": 50722, "CameraCalibration1": 50723,
    "CameraCalibration2": 50724, "AnalogBalance": 50727, "AsShotNeutral": 50728, "AsShotWhiteXY": 50729,
    "BaselineExposure": 50730, "CalibrationIlluminant1": 50778, "CalibrationIlluminant2": 50779,
    "ForwardMatrix1": 50964, "ForwardMatrix2": 50965, "NoiseProfile": 51041, "OpcodeList2": 51009,
}
_EXIF_NAMES = {"ExposureTime": "ExposureTime", "FNumber": "FNumber", "ISOSpeedRatings": "ISO",
               "DateTimeOriginal": "DateTimeOriginal", "FocalLength": "FocalLength"}


def parse_shutter(value: str | float) -> float:
    """A shutter speed in seconds from the ways cameras and people write it: ``"1/60"``,
    ``"1/8000"``, ``"0.5"``, ``"2"``, ``'2"'`` (seconds, some cameras' EXIF text), ``"1/3s"``, or a
    number. Raises :class:`~rawfield.errors.InvalidInputError` for anything else or ≤ 0."""
    from rawfield.errors import InvalidInputError

    if isinstance(value, int | float) and not isinstance(value, bool):
        seconds = float(value)
    else:
        text = str(value).strip().lower().removesuffix("s").rstrip('"').replace("sec", "").strip()
        try:
            if text.count("/") == 1:
                num, den = (float(p) for p in text.split("/"))
                seconds = num / den
            else:
                seconds = float(text)
        except (ValueError, ZeroDivisionError):
            seconds = float("nan")
    if not (np.isfinite(seconds) and seconds > 0):
        raise InvalidInputError(f"{value!r} is not a shutter speed",
                                hint='write it as 1/60, 0.5, 2 or 2" (seconds)')
    return seconds


def _num(v: Any) -> np.ndarray:
    """TIFF values (ints, floats, flattened rationals num,den,...) → float array."""
    a = np.atleast_1d(np.asarray(v, dtype=np.float64)) if not isinstance(v, bytes) else np.frombuffer(v, np.uint8)
    return a


def _rational(v: Any, kind: str) -> np.ndarray:
    """Decode (S)RATIONAL tuples as stored by tifffile (num, den pairs flattened)."""
    a = _num(v)
    if kind == "rational" and a.size % 2 == 0 and a.size >= 2:
        num, den = a[0::2], a[1::2]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(den != 0, num / np.where(den == 0, 1, den), 0.0)
    return a


def _is_rational(tag) -> bool:
    return int(tag.dtype) in (5, 10) if hasattr(tag, "dtype") else False


def read_tiff_tags(path: str | Path) -> dict[str, Any]:
    """All tags named in :data:`TAG` found in a TIFF-based file, decoded to Python/numpy values.

    Returns an empty dict for files that are not TIFF-based (e.g. some Kodak/Canon CRW formats).
    """
    import tifffile

    inv = {v: k for k, v in TAG.items()}
    found: dict[str, Any] = {}
    try:
        tif = tifffile.TiffFile(str(path))
    except Exception:  # not a TIFF container: LibRaw alone provides the metadata
        return found
    with tif:
        ifds = []
        for page in tif.pages:
            ifds.append(page)
            try:
                ifds.extend(page.pages or [])  # SubIFDs
            except Exception:
                pass

        def is_raw(p) -> bool:
            t = p.tags.get(TAG["NewSubfileType"])
            return t is not None and int(t.value) == 0

        # IFD0 first, then the raw IFD overrides per-image tags
        order = [ifds[0]] + [p for p in ifds[1:] if is_raw(p)] if ifds else []
        for p in order:
            for code, name in inv.items():
                tag = p.tags.get(code)
                if tag is None:
                    continue
                if code == TAG["ExifIFD"]:
                    for k, v in dict(tag.value).items():
                        if k in _EXIF_NAMES and _EXIF_NAMES[k] not in found:
                            found[_EXIF_NAMES[k]] = v
                    continue
                val = tag.value
                if _is_rational(tag):
                    val = _rational(val, "rational")
                found[name] = val
    return found


def _matrix(tags: dict, name: str) -> np.ndarray | None:
    v = tags.get(name)
    if v is None:
        return None
    a = np.asarray(v, dtype=np.float64).ravel()
    if a.size < 9:
        return None
    return a[:9].reshape(3, 3)


@dataclass
class CameraMetadata:
    """What a raw file says about its capture. Units: seconds, millimetres, ISO arithmetic.

    ``as_shot_wb`` are R, G, B multipliers with G = 1 (``1 / AsShotNeutral``), or None when the file
    has none. ``calibration`` carries the colour matrices (None when the camera is unknown, e.g. the
    Kodak DC50: colour is then left in camera RGB). ``noise_profile`` is the DNG NoiseProfile as
    ``[(S, O), ...]`` per CFA plane: variance = S·x + O for x in [0, 1].
    """

    make: str | None = None
    model: str | None = None
    iso: float | None = None
    exposure_time: float | None = None
    f_number: float | None = None
    focal_length: float | None = None
    timestamp: _dt.datetime | None = None
    orientation: int = 1
    as_shot_wb: np.ndarray | None = None
    as_shot_white_xy: np.ndarray | None = None
    calibration: ColourCalibration | None = None
    noise_profile: list[tuple[float, float]] | None = None
    baseline_exposure: float | None = None
    is_dng: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def camera_to_xyz(self) -> np.ndarray | None:
        """``(3, 3)`` white-balanced camera RGB → XYZ (D50) at the as-shot white (DNG §6), or None."""
        if self.calibration is None or self.as_shot_wb is None:
            return None
        return self.calibration.camera_to_xyz_d50(1.0 / np.asarray(self.as_shot_wb))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        d = {k: v for k, v in asdict(self).items() if k not in ("calibration", "extra")}
        for k, v in list(d.items()):
            if isinstance(v, np.ndarray):
                d[k] = [float(t) for t in v]
            elif isinstance(v, _dt.datetime):
                d[k] = v.isoformat()
        m = self.camera_to_xyz
        d["camera_to_xyz"] = None if m is None else np.round(m, 6).tolist()
        d["colour_source"] = None if self.calibration is None else self.calibration.source
        return d


_LIBRAW_FLIP_TO_EXIF = {0: 1, 3: 3, 5: 8, 6: 6}


def _positive(v: Any) -> float | None:
    try:
        f = float(np.asarray(_rational(v, "rational") if isinstance(v, tuple) else v, dtype=np.float64).ravel()[0])
    except (TypeError, ValueError, IndexError):
        return None
    return f if np.isfinite(f) and f > 0 else None


def _exif_value(v: Any) -> float | None:
    if isinstance(v, tuple) and len(v) == 2:
        return _positive(v[0] / v[1]) if v[1] else None
    return _positive(v)


def _camera_names(tags: dict[str, Any]) -> tuple[str | None, str | None]:
    """Make and model from the TIFF Make/Model tags, else from UniqueCameraModel (DNG: the model
    string, its first word the make) — LibRaw leaves them unset for some DNGs."""
    def text(name: str) -> str | None:
        v = tags.get(name)
        if isinstance(v, bytes):
            v = v.decode("utf-8", "replace")
        v = str(v).strip().strip("\x00").strip() if v is not None else ""
        return v or None

    make, model, unique = text("Make"), text("Model"), text("UniqueCameraModel")
    if model is None and unique is not None:
        model = unique
    if make is None and model is not None:
        make = model.split()[0]
    return make, model


def build_metadata(path: Path, raw, tags: dict[str, Any]) -> CameraMetadata:
    """Combine TIFF/DNG tags with what LibRaw decoded (``raw`` is an open ``rawpy.RawPy``)."""
    md = CameraMetadata(is_dng="DNGVersion" in tags)
    md.make, md.model = _camera_names(tags)
    other = raw.other
    def pick(name: str, libraw_value: float) -> float | None:
        # a tag that is present wins, even when it says "unknown" (0); LibRaw fills absent tags
        return _exif_value(tags[name]) if name in tags else _positive(libraw_value)

    md.iso = pick("ISO", other.iso_speed)
    md.exposure_time = pick("ExposureTime", other.shutter_speed)
    md.f_number = pick("FNumber", other.aperture)
    md.focal_length = pick("FocalLength", other.focal_length)
    ts = other.timestamp
    md.timestamp = ts if isinstance(ts, _dt.datetime) and ts.year > 1970 else None
    md.orientation = int(tags["Orientation"]) if "Orientation" in tags else _LIBRAW_FLIP_TO_EXIF.get(raw.sizes.flip, 1)

    # colour calibration: DNG tags, else LibRaw's Adobe matrix (XYZ(D65)→camera)
    cm1, cm2 = _matrix(tags, "ColorMatrix1"), _matrix(tags, "ColorMatrix2")
    if cm1 is not None:
        il1 = ILLUMINANT_CCT.get(int(np.ravel(tags.get("CalibrationIlluminant1", 21))[0]), 6504.0)
        il2 = ILLUMINANT_CCT.get(int(np.ravel(tags.get("CalibrationIlluminant2", 21))[0]), 6504.0)
        cms, ccts = [cm1], [il1]
        fms = [m for m in (_matrix(tags, "ForwardMatrix1"),) if m is not None]
        ccs = [m for m in (_matrix(tags, "CameraCalibration1"),) if m is not None]
        if cm2 is not None:
            cms.append(cm2)
            ccts.append(il2)
            fm2, cc2 = _matrix(tags, "ForwardMatrix2"), _matrix(tags, "CameraCalibration2")
            fms = fms + [fm2] if fms and fm2 is not None else []
            ccs = ccs + [cc2] if ccs and cc2 is not None else []
        ab = np.asarray(tags.get("AnalogBalance", np.ones(3)), dtype=np.float64).ravel()[:3]
        md.calibration = ColourCalibration(tuple(cms), tuple(ccts), tuple(fms), tuple(ccs), ab, "dng")
    else:
        m = np.asarray(raw.rgb_xyz_matrix, dtype=np.float64)[:3]
        if np.abs(m).sum() > 0 and abs(np.linalg.det(m)) > 1e-9:
            md.calibration = ColourCalibration((m,), (6504.0,), source="libraw")

    # white balance
    if "AsShotNeutral" in tags:
        n = np.asarray(tags["AsShotNeutral"], dtype=np.float64).ravel()[:3]
        if np.all(n > 0):
            md.as_shot_wb = n[1] / n
    elif "AsShotWhiteXY" in tags and md.calibration is not None:
        xy = np.asarray(tags["AsShotWhiteXY"], dtype=np.float64).ravel()[:2]
        md.as_shot_white_xy = xy
        n = md.calibration.xy_to_neutral(xy)
        md.as_shot_wb = n[1] / n
    if md.as_shot_wb is None:
        wb = np.asarray(raw.camera_whitebalance, dtype=np.float64)[:3]
        if np.all(wb > 0):
            md.as_shot_wb = wb / wb[1]

    if "NoiseProfile" in tags:
        npf = np.asarray(tags["NoiseProfile"], dtype=np.float64).ravel()
        md.noise_profile = [(float(npf[i]), float(npf[i + 1])) for i in range(0, npf.size - 1, 2)]
    if "BaselineExposure" in tags:
        md.baseline_exposure = float(np.ravel(tags["BaselineExposure"])[0])
    return md
