"""Scene layouts read as one type: :class:`Dataset` (posed frames, raw or image files, exposure per
frame, train/test split, optional ground truth), whatever layout the scene folder uses.

Layouts (:data:`LAYOUTS`, detected in this order by :func:`detect_layout`):

============  ===========================================================================================
``rawnerf``   RawNeRF / multinerf: ``raw/<stem>.dng`` + ``raw/<stem>.json`` (exiftool), poses from
              ``sparse/0`` matched by stem, near/far from ``poses_bounds.npy``; test scenes have
              ``raw/train``, ``raw/test`` and ``hdrplus_test/merged.dng`` (the ground truth)
``transforms``  nerfstudio / instant-ngp / Blender ``transforms*.json``; ``file_path`` may be a DNG;
              ``transforms_test.json`` frames are held out
``colmap``    ``sparse/0`` (or ``sparse``) + ``images/``
``llff``      ``poses_bounds.npy`` + ``images*/`` (LLFF's [down, right, back] axes)
``raws``      a plain folder of raw files, no poses (structure from motion runs on them)
============  ===========================================================================================

Every reader refuses a broken scene with an :class:`~rawfield.errors.InvalidInputError` naming the
file: a raw without its JSON, a pose without a file, a file without a pose, mixed cameras.
"""

from __future__ import annotations

from rawfield.capture.datasets.layouts import LAYOUTS, detect_layout, load_dataset, read_exiftool_json
from rawfield.capture.datasets.model import Dataset, DatasetFrame, ImageFrames

__all__ = ["LAYOUTS", "Dataset", "DatasetFrame", "ImageFrames", "detect_layout", "load_dataset",
           "read_exiftool_json"]
