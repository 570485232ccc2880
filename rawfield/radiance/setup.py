"""``build_training``: the one place a :class:`~rawfield.radiance.train.Trainer` is made outside
``radiance/`` (workflows, ``rawfield bench``, ``benchmarks/`` and the tests all call it; a layout test keeps it
so), so what the bench trains cannot drift from what ``rawfield train`` trains.

It resolves what depends on the data: the rays of the frames (Bayer-masked, with each frame's gain), the
config sized to the frames (:func:`~rawfield.radiance.model.sized_for`), the SDF renderer for the cues given
(:func:`~rawfield.radiance.model.resolve_sdf_render`) and the NLL's scale from the frames' noise (in the
Trainer). The scene space and box come with the config and ``aabb``
(:func:`rawfield.workflows.radiance.scene_space` fits them to a capture).
"""

from __future__ import annotations

import torch

from rawfield.radiance.cameras import Camera
from rawfield.radiance.config import RadianceConfig
from rawfield.radiance.train import RayBatchSource, Trainer


def build_training(cfg: RadianceConfig, data: RayBatchSource | tuple[list[Camera], list[torch.Tensor]],
                   aabb: torch.Tensor, *, noise=None, noise_ids: list[int] | None = None, cues=None,
                   device: str | torch.device | None = None, log_every: int = 10) -> Trainer:
    """A trainer of ``cfg`` on ``data`` — rays, or ``(cameras, images)`` with images ``(1, H, W)`` mosaics or
    ``(3, H, W)`` linear RGB — in the scene box ``aabb (2, 3)``; ``noise`` one
    :class:`~rawfield.isp.noise.NoiseModel` or a list (``noise_ids[i]``: frame ``i``'s), ``cues``
    :class:`~rawfield.radiance.cues.DepthCues`, ``device`` as :func:`~rawfield.radiance.train.resolve_device`."""
    rays = data if isinstance(data, RayBatchSource) else RayBatchSource.from_frames(*data, noise_ids)
    return Trainer(cfg, rays, aabb, noise=noise, device=device, log_every=log_every, cues=cues)
