"""Camera poses: the :class:`Poses` model (:mod:`.model`), importers per format behind a detecting
registry (:mod:`.formats`: COLMAP, ``transforms.json``, LLFF) and structure from motion on the
raws' own ISP previews (:mod:`.sfm`, pycolmap)."""

from rawfield.capture.poses.formats import (
    FORMATS,
    detect_format,
    from_colmap,
    from_llff,
    from_transforms,
    load_poses,
    read_transforms,
    to_colmap,
    to_llff,
    to_transforms,
)
from rawfield.capture.poses.model import OPENGL_TO_OPENCV, Poses, look_at_centre
from rawfield.capture.poses.sfm import estimate_poses, make_previews, run_sfm

__all__ = ["FORMATS", "OPENGL_TO_OPENCV", "Poses", "detect_format", "estimate_poses", "from_colmap", "from_llff",
           "from_transforms", "load_poses", "look_at_centre", "make_previews", "read_transforms", "run_sfm",
           "to_colmap", "to_llff", "to_transforms"]
