"""Renderers: how a field's samples along rays become density and colour, an object handed to the model.

Protocol (:class:`Renderer`): ``query(model, field, origins (R, 3), dirs (R, 3), t (R, N+1)) -> (sigma (R, N),
rgb (R, N, 3), samples)`` on the intervals ``t`` (ray distance, world units); ``samples`` counts the field's
density queries (for batch sizing). The model composites the result (:func:`rawfield.radiance.volrend.volume_render`).

- :class:`DensityRenderer` — density fields (NeRF, Mildenhall et al. 2020) and VolSDF's Laplace density of an
  SDF (Yariv et al. 2021): density at the interval midpoints, only in occupied cells, colour only where a
  sample matters.
- :class:`NeuSRenderer` — NeuS's unbiased opacity per interval from the signed distances at its endpoints
  (Wang et al. 2021).

:func:`make_renderer` picks one from the config (``field`` and ``sdf_render``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, Protocol

import torch

from rawfield.radiance.volrend import compute_weights

if TYPE_CHECKING:
    from rawfield.radiance.config import RadianceConfig
    from rawfield.radiance.fields import RadianceField
    from rawfield.radiance.model import RadianceModel


class Renderer(Protocol):
    kind: Literal["density", "neus"]

    def query(self, model: RadianceModel, field: RadianceField, origins: torch.Tensor, dirs: torch.Tensor,
              t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, int]: ...


class DensityRenderer:
    """Density at the interval midpoints of ``t``, only in the model's occupied cells (all without an
    occupancy grid); colour only where a sample matters: weight above ``colour_threshold`` (TensoRF's
    appearance mask), or any density when it is 0."""

    kind: Literal["density", "neus"] = "density"

    def __init__(self, colour_threshold: float = 0.0) -> None:
        self.colour_threshold = colour_threshold

    def query(self, model: RadianceModel, field: RadianceField, origins: torch.Tensor, dirs: torch.Tensor,
              t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, int]:
        mid = 0.5 * (t[..., 1:] + t[..., :-1])
        pts = model.to_field((origins[..., None, :] + dirs[..., None, :] * mid[..., None]).reshape(-1, 3))
        keep = model.grid.mask(pts).nonzero()[:, 0] if model.grid is not None else None
        sigma = pts.new_zeros(pts.shape[0])
        rgb = pts.new_zeros(pts.shape[0], 3)
        p_keep = pts if keep is None else pts[keep]
        if p_keep.shape[0]:
            s, h = field.density(p_keep)
            sigma = s.to(sigma.dtype) if keep is None else sigma.index_put((keep,), s.to(sigma.dtype))
        else:
            h = None
        sigma = sigma.reshape(mid.shape)
        if self.colour_threshold > 0:
            sel = compute_weights(sigma.detach(), model.optical_t(t, origins, dirs))[0] > self.colour_threshold
        else:
            sel = sigma.detach() > 0
        sel = sel.reshape(-1) if keep is None else sel.reshape(-1)[keep]
        idx = sel.nonzero()[:, 0]  # into the queried points
        if idx.numel():
            flat = idx if keep is None else keep[idx]
            d = dirs[..., None, :].expand(*mid.shape, 3).reshape(-1, 3)
            c = field.appearance(pts[flat], d[flat], None if h is None else h[idx])
            rgb = rgb.index_put((flat,), c.to(rgb.dtype))
        return sigma, rgb.reshape(*mid.shape, 3), p_keep.shape[0]


class NeuSRenderer:
    """Signed distances at the interval endpoints, NeuS's α per interval as optical depth
    (:meth:`rawfield.radiance.fields.SDFField.interval_density`), colour at the midpoints from the endpoints'
    mean feature (every interval: an SDF field has no occupancy grid)."""

    kind: Literal["density", "neus"] = "neus"

    def query(self, model: RadianceModel, field: RadianceField, origins: torch.Tensor, dirs: torch.Tensor,
              t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, int]:
        mid = 0.5 * (t[..., 1:] + t[..., :-1])
        ends = model.to_field(origins[..., None, :] + dirs[..., None, :] * t[..., None])
        sigma, h = field.interval_density(ends, (t[..., 1:] - t[..., :-1]).clamp_min(0.0))
        sigma = sigma.to(t.dtype)
        pts = model.to_field(origins[..., None, :] + dirs[..., None, :] * mid[..., None])
        d = dirs[..., None, :].expand(*mid.shape, 3)
        rgb = field.appearance(pts.reshape(-1, 3), d.reshape(-1, 3), h.reshape(-1, h.shape[-1]))
        return sigma, rgb.to(t.dtype).reshape(*mid.shape, 3), ends.shape[0] * ends.shape[1]


def make_renderer(cfg: RadianceConfig) -> Renderer:
    """NeuS for an SDF field with ``sdf_render="neus"``, else the density renderer."""
    if cfg.field == "sdf" and cfg.sdf_render == "neus":
        return NeuSRenderer()
    return DensityRenderer(cfg.colour_threshold)
