"""Training data from a raw burst: posed Bayer frames → cameras + normalised mosaics.

Each frame keeps its raw mosaic in linear sensor units (``levels``: 0 = black, 1 = white; noisy,
negative values kept) and its CFA, so the loss sees only the measured colour at each pixel
(Mildenhall 2022 §3.1); LinearRaw frames (Apple ProRAW) keep all three channels. Each camera's
``gain`` is the frame's relative exposure (shutter × ISO / N², 1 for the longest), a linear factor.
"""

from __future__ import annotations

import torch

from rawfield.errors import PoseEstimationError
from rawfield.radiance.cameras import Camera


def camera_from_pose(poses, i: int, frame, *, binning: int = 1) -> Camera:
    """Pose ``i`` of :class:`~rawfield.capture.poses.Poses` as a radiance :class:`Camera` at
    the size of ``frame`` (a :class:`~rawfield.capture.burst.Frame`), with its CFA, gain and the
    burst's ``binning``. A binned frame is the file cropped to a whole number of blocks, then
    halved: its intrinsics are the file's, halved exactly (the crop at the right and bottom moves
    nothing), not a rescale to the cropped size."""
    full = getattr(frame, "full_size", None)
    if binning == 1 or full is None:
        c = poses.camera(i, frame.width, frame.height)
    else:
        c = poses.camera(i, *full)
        c = {**c, "width": frame.width, "height": frame.height,
             **{k: c[k] / binning for k in ("fx", "fy", "cx", "cy")}}
    return Camera.from_dict(c, cfa=frame.cfa, gain=frame.gain, binning=binning)


def burst_frames(burst, poses, names: list[str] | None = None) -> tuple[list[Camera], list[torch.Tensor]]:
    """Cameras and images for the posed frames of ``burst`` (or only ``names``): images are
    ``(1, H, W)`` normalised mosaics, or ``(3, H, W)`` for LinearRaw frames.

    Raises:
        PoseEstimationError: no frame of the burst has a pose.
    """
    wanted = [n for n in (names or burst.names) if n in poses.names]
    if not wanted:
        raise PoseEstimationError("no frame of the burst has a pose",
                                  hint="the poses belong to another folder; re-run `rawfield poses`")
    cams, images = [], []
    for n in wanted:
        k = burst.names.index(n)
        raw = burst[k]
        cams.append(camera_from_pose(poses, poses.index(n), burst.frames[k], binning=burst.binning))
        images.append(raw.normalised())
    return cams, images
