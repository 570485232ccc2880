"""The RawNeRF radiance backend (Mildenhall et al. 2022, "NeRF in the Dark").

Cameras and rays (:mod:`.cameras`), scene spaces — box, contraction, NDC (:mod:`.space`), samplers and
occupancy (:mod:`.samplers`), encodings (:mod:`.encodings`), fields behind one protocol and a registry
(:mod:`.fields`), renderers — density, NeuS (:mod:`.renderers`), volume rendering maths (:mod:`.volrend`),
losses (:mod:`.losses`), the config by component and the model (:mod:`.model`), presets and settings files
(:mod:`.presets`), the training setup (:mod:`.setup`) and training (:mod:`.train`), views with refocus and
re-exposure (:mod:`.views`), camera paths (:mod:`.camera_paths`, :mod:`.keyframes`) and posed bursts as training
data (:mod:`.dataset`).

Conventions: images ``(C, H, W)``, rays / points / directions ``(..., 3)``; EV in stops, a linear
exposure factor is a ``gain``. Run folders (poses → train → render) are a workflow:
:mod:`rawfield.workflows.radiance`. Public entry points::

    from rawfield.radiance import build_training, get_preset, render_view, volume_render, rawnerf_loss
"""

from rawfield.radiance.config import PRESETS, RadianceConfig, get_preset
from rawfield.radiance.fields import FIELDS, make_field
from rawfield.radiance.losses import LOSSES, ldr_l2_loss, noise_nll_loss, rawnerf_loss
from rawfield.radiance.model import RadianceModel
from rawfield.radiance.setup import build_training
from rawfield.radiance.train import RayBatchSource, Trainer
from rawfield.radiance.views import autofocus, reexpose, render_view
from rawfield.radiance.volrend import volume_render

__all__ = ["FIELDS", "LOSSES", "PRESETS", "RadianceConfig", "RadianceModel", "RayBatchSource", "Trainer", "autofocus",
           "build_training", "get_preset", "ldr_l2_loss", "make_field", "noise_nll_loss", "rawnerf_loss", "reexpose",
           "render_view", "volume_render"]
