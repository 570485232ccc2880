"""Raw files in: decoding (rawpy), metadata (EXIF/DNG tags), DNG writing."""

from rawfield.capture.dng import write_dng
from rawfield.capture.metadata import CameraMetadata
from rawfield.capture.raw import RawImage, read_bayer_array, read_raw

__all__ = ["CameraMetadata", "RawImage", "read_bayer_array", "read_raw", "write_dng"]
