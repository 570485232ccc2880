"""Image files through OpenImageIO: atomic writes of EXR/TIFF/PNG/JPEG, and reads; MP4 video.

Arrays here are ``(H, W, C)`` numpy (the file layout, as OpenImageIO reads and writes them):
uint8, uint16 or float32 (EXR is stored as half or float). Tensors elsewhere are ``(..., C, H, W)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rawfield import _lazy
from rawfield._fs import atomic_path
from rawfield.errors import ImageWriteError, InvalidInputError

if TYPE_CHECKING:
    import torch

FORMATS = {"exr": ".exr", "tiff": ".tif", "png": ".png", "jpg": ".jpg"}

PNG_LEVEL, PNG_FILTER = 4, 0x40
"""zlib level and row filter (libpng's PNG_FILTER_AVG) of PNG files. libpng's defaults (level 6, every filter
tried on every row) took 0.80–1.0 s to write a developed 2 MP frame — most of a one-file develop; level 4
with the average filter takes 0.24–0.28 s for a file 2.3% larger (3.21 against 3.14 MB; the other single
filters are faster still but 6–9% larger; measured 2026-12-17 on canon550d_colorchecker.dng)."""


def write_image(path: str | Path, pixels: np.ndarray, *, attributes: dict[str, Any] | None = None,
                half: bool = False, quality: int = 95) -> Path:
    """Write ``pixels (H, W, C)`` atomically (temp file + rename) and return the path.

    ``attributes`` become OIIO metadata (strings, ints, floats; lists of 16 floats as matrices are
    not special-cased). ``half=True`` stores EXR as 16-bit float; JPEG uses ``quality``.
    """
    oiio = _lazy.oiio()
    path = Path(path)
    a = np.ascontiguousarray(pixels)
    if a.ndim != 3:
        raise InvalidInputError(f"write_image: expected (H, W, C), got {a.shape}", path=path)
    fmt = {np.dtype(np.uint8): oiio.UINT8, np.dtype(np.uint16): oiio.UINT16,
           np.dtype(np.float32): oiio.FLOAT}.get(a.dtype)
    if fmt is None:
        raise InvalidInputError(f"write_image: unsupported dtype {a.dtype}", path=path)
    ext = path.suffix.lower()
    out_fmt = oiio.HALF if (ext == ".exr" and half) else fmt
    if ext in (".jpg", ".jpeg") and a.dtype != np.uint8:
        raise InvalidInputError("JPEG needs 8-bit data", path=path, hint="use --format tiff or exr for 16/32 bit")
    spec = oiio.ImageSpec(a.shape[1], a.shape[0], a.shape[2], out_fmt)
    if ext in (".jpg", ".jpeg"):
        spec.attribute("Compression", f"jpeg:{int(quality)}")
    if ext == ".exr":
        spec.attribute("compression", "zip")
    if ext == ".png":
        spec.attribute("png:compressionLevel", PNG_LEVEL)
        spec.attribute("png:filter", PNG_FILTER)
    for k, v in (attributes or {}).items():
        if v is None:
            continue
        if isinstance(v, (list, tuple)) and all(isinstance(t, float | int) for t in v):
            spec.attribute(k, oiio.TypeDesc(f"float[{len(v)}]"), tuple(float(t) for t in v))
        elif isinstance(v, bool):
            spec.attribute(k, int(v))
        elif isinstance(v, int | float | str):
            spec.attribute(k, v)
        else:
            spec.attribute(k, str(v))
    with atomic_path(path, ext) as tmp:
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise ImageWriteError(f"cannot open for writing: {oiio.geterror()}", path=path)
        ok = out.write_image(a)
        out.close()
        if not ok:
            raise ImageWriteError(f"write failed: {oiio.geterror()}", path=path)
    return path


def _header(path: str | Path):
    oiio = _lazy.oiio()
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InvalidInputError(f"cannot read image: {oiio.geterror()}", path=path)
    spec = inp.spec()
    inp.close()
    return spec


def image_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of an image file from its header (no pixels decoded)."""
    spec = _header(path)
    return int(spec.width), int(spec.height)


def has_alpha(path: str | Path) -> bool:
    """Whether an image file carries an alpha channel, from its header (no pixels decoded)."""
    spec = _header(path)
    return spec.alpha_channel >= 0 or spec.nchannels in (2, 4)


def is_display_referred(path: str | Path) -> bool:
    """Whether an image file holds integer (8/16-bit) pixels, which :func:`load_linear` takes as sRGB-encoded
    display values, from its header; float files (EXR, float TIFF) are scene-linear."""
    spec = _header(path)
    return str(spec.format) not in ("half", "float", "double")


def read_image(path: str | Path, float32: bool = False) -> tuple[np.ndarray, dict[str, Any]]:
    """Read an image with OIIO → ``(pixels (H, W, C), attributes)``; native dtype unless ``float32``."""
    oiio = _lazy.oiio()
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InvalidInputError(f"cannot read image: {oiio.geterror()}", path=path)
    try:
        spec = inp.spec()
        pixels = inp.read_image(oiio.FLOAT if float32 else spec.format)
        attrs = {a.name: a.value for a in spec.extra_attribs}
        attrs["oiio:format"] = str(spec.format)
    finally:
        inp.close()
    return np.asarray(pixels), attrs


def load_linear(path: str | Path, *, background: float = 1.0, max_size: int | None = None) -> torch.Tensor:
    """Linear ``(3, H, W)`` float32 tensor from an image file: 8/16-bit files are taken as
    sRGB-encoded and decoded to linear, float files (EXR) as linear; RGBA is composited over the
    linear grey ``background``; ``max_size`` area-downscales so the longer side fits."""
    import torch
    import torch.nn.functional as F

    from rawfield.isp.encode import decode

    path = Path(path)
    if not path.is_file():
        raise InvalidInputError("image not found", path=path, hint="check the path")
    pixels, _ = read_image(path)
    a = np.asarray(pixels)
    is_int = np.issubdtype(a.dtype, np.integer)
    x = torch.from_numpy(a.astype(np.float32) / (np.iinfo(a.dtype).max if is_int else 1.0)).permute(2, 0, 1)
    if x.shape[0] == 1:
        x = x.expand(3, -1, -1)
    alpha = x[3:4] if x.shape[0] == 4 else None
    rgb = x[:3].contiguous()
    if is_int:
        rgb = decode(rgb, "srgb")
    if alpha is not None:
        rgb = rgb * alpha + background * (1 - alpha)
    if max_size and max(rgb.shape[-2:]) > max_size:
        s = max_size / max(rgb.shape[-2:])
        size = (max(1, round(rgb.shape[-2] * s)), max(1, round(rgb.shape[-1] * s)))
        rgb = F.interpolate(rgb[None], size=size, mode="area")[0]
    return rgb.clamp_min(0).contiguous()


def write_video(path: str | Path, frames: list[np.ndarray], fps: int = 24) -> Path:
    """Write ``(H, W, 3)`` uint8 RGB frames as an MP4 (mp4v, OpenCV's writer), atomically.

    Raises:
        InvalidInputError: OpenCV is not installed (the ``video`` extra) or there are no frames.
    """
    try:
        import cv2
    except ImportError:
        raise InvalidInputError("mp4 output needs OpenCV", path=path,
                                hint="pip install 'rawfield[video]', or use --format png") from None
    if not frames:
        raise InvalidInputError("no frames to write", path=path)
    h, w = frames[0].shape[:2]
    with atomic_path(Path(path), ".mp4") as tmp:
        vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        for f in frames:
            vw.write(np.ascontiguousarray(f[..., ::-1]))
        vw.release()
    return Path(path)
