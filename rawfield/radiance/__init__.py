"""The RawNeRF radiance backend (Mildenhall et al. 2022, "NeRF in the Dark").

Cameras and rays (:mod:`cameras`), samplers (:mod:`samplers`), encodings (:mod:`encodings`),
fields (:mod:`fields`), volume rendering (:mod:`rendering`), losses (:mod:`losses`), the model
and presets (:mod:`model`), training (:mod:`train`) and rendering with refocus and
re-exposure (:mod:`render`). Public entry points::

    from rawfield.radiance import volume_render, rawnerf_loss, Trainer, RayBatchSource, get_preset
"""

from rawfield.radiance.losses import ldr_l2_loss, noise_nll_loss, rawnerf_loss
from rawfield.radiance.model import PRESETS, RadianceConfig, RadianceModel, get_preset
from rawfield.radiance.render import autofocus, reexpose, render_view
from rawfield.radiance.rendering import volume_render
from rawfield.radiance.train import RayBatchSource, Trainer

__all__ = ["PRESETS", "RadianceConfig", "RadianceModel", "RayBatchSource", "Trainer", "autofocus", "get_preset",
           "ldr_l2_loss", "noise_nll_loss", "rawnerf_loss", "reexpose", "render_view", "volume_render"]
