"""Radiance fields behind one protocol, and their registry :data:`FIELDS`.

Protocol (:class:`RadianceField`), points and directions ``(P, 3)`` in world units:

- ``density(pts) -> (sigma (P,), h (P, F) | None)``: density (1 / scene units, ≥ 0) and the
  geometry feature the colour needs (None when the colour branch reads its own features);
- ``appearance(pts, dirs, h) -> rgb (P, 3)``: linear HDR colour, for a subset of the points
  ``density`` saw (``h`` indexed the same way) — so renderers query the colour only where a sample
  matters;
- ``forward(pts, dirs) -> (sigma, rgb)`` both at once; ``grids()`` the modules whose parameters
  take the grid learning rate; ``set_box`` / ``upsample`` re-grid (no-ops for the MLP).

Fields (names say what they are): ``mlp`` — :class:`NeRFMLP`, the paper's MLP (Mildenhall 2020
Fig. 7): 8×256 ReLU layers, skip at layer 5, density head and a 128-wide view branch;
``planes`` — :class:`PlanesField`, TensoRF VM plane/line grids (Chen et al. 2022) for density and
appearance with tiny MLPs; ``hash`` — :class:`HashField`, a multiresolution hash grid (Müller et
al. 2022) and an MLP; ``sdf`` — :class:`SDFField`, a signed distance field (VolSDF density,
MonoSDF's grid variant) for surfaces and mesh export.

Colour uses RawNeRF's exp(x − 5) activation (linear HDR output, Mildenhall 2022 §3.3) with the
exponent clamped (no overflow); density is softplus. Points are normalised to ``[-1, 1]³`` by the
scene box ``aabb``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from rawfield.errors import unknown_method
from rawfield.radiance.encodings import HashGrid, PlaneLineGrid, PositionalEncoding

_EXP_CLAMP = 15.0


def hdr_activation(x: torch.Tensor) -> torch.Tensor:
    """RawNeRF colour activation ``exp(x − 5)``, exponent clamped at 15 (≈ 3e6)."""
    return torch.exp((x - 5.0).clamp(max=_EXP_CLAMP))


class _Normalise(nn.Module):
    def __init__(self, aabb: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("lo", aabb[0].float())
        self.register_buffer("hi", aabb[1].float())

    def forward(self, p: torch.Tensor) -> torch.Tensor:
        return ((p - self.lo) / (self.hi - self.lo) * 2 - 1).clamp(-1, 1)


class RadianceField(nn.Module):
    """Base of the fields: ``forward`` from ``density`` + ``appearance``; no grids, no re-gridding."""

    def density(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        raise NotImplementedError

    def appearance(self, pts: torch.Tensor, dirs: torch.Tensor, h: torch.Tensor | None) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, pts: torch.Tensor, dirs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        sigma, h = self.density(pts)
        return sigma, self.appearance(pts, dirs, h)

    def grids(self) -> list[nn.Module]:
        return []

    def set_box(self, lo: torch.Tensor, hi: torch.Tensor, opt_state: dict | None = None) -> None:
        """Re-grid onto the world box ``[lo, hi]`` (bounding-box shrinking); default: nothing to do."""

    def upsample(self, resolution: int, opt_state: dict | None = None) -> None:
        """Raise the grid resolution (coarse-to-fine); default: nothing to do."""


class NeRFMLP(RadianceField):
    """The paper's MLP; ``h`` is the trunk's last layer, shared by density and colour."""

    def __init__(self, aabb: torch.Tensor, depth: int = 8, width: int = 256, skip: int = 4, pos_levels: int = 10,
                 dir_levels: int = 4, density_shift: float = -1.0, **_: object) -> None:
        super().__init__()
        self.shift = density_shift  # multinerf's softplus(x - 1); -5 starts nearly transparent, as the grids
        self.norm = _Normalise(aabb)
        self.pe, self.de = PositionalEncoding(3, pos_levels), PositionalEncoding(3, dir_levels)
        layers, d = [], self.pe.out_dim
        for i in range(depth):
            layers.append(nn.Linear(d + (self.pe.out_dim if i == skip + 1 else 0), width))
            d = width
        self.layers = nn.ModuleList(layers)
        self.skip = skip + 1
        self.sigma = nn.Linear(width, 1)
        self.feature = nn.Linear(width, width)
        self.view = nn.Linear(width + self.de.out_dim, width // 2)
        self.rgb = nn.Linear(width // 2, 3)

    def density(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        e = self.pe(self.norm(pts))
        h = e
        for i, layer in enumerate(self.layers):
            if i == self.skip:
                h = torch.cat([h, e], -1)
            h = F.relu(layer(h))
        return F.softplus(self.sigma(h)[..., 0] + self.shift), h

    def appearance(self, pts: torch.Tensor, dirs: torch.Tensor, h: torch.Tensor | None) -> torch.Tensor:
        v = F.relu(self.view(torch.cat([self.feature(h), self.de(dirs)], -1)))
        return hdr_activation(self.rgb(v))


class _GridField(RadianceField):
    """Shared by the grid fields: box normalisation, the density activation
    ``σ = softplus(raw + shift) · scale`` and the colour MLP on (feature, encoded direction), which
    starts mid-grey and nearly transparent (no opaque fog to dig out of)."""

    def __init__(self, aabb: torch.Tensor, dir_levels: int, density_shift: float, density_scale: float) -> None:
        super().__init__()
        self.norm = _Normalise(aabb)
        self.shift, self.scale = density_shift, density_scale
        self.de = PositionalEncoding(3, dir_levels)

    def _make_colour(self, width: int, hidden: int) -> None:
        """The colour MLP (created after the grids, so a seed gives the same start as before)."""
        self.colour = nn.Sequential(nn.Linear(width + self.de.out_dim, hidden), nn.ReLU(), nn.Linear(hidden, 3))
        with torch.no_grad():
            self.colour[-1].bias.fill_(5.0 + math.log(0.3))

    def _sigma(self, raw: torch.Tensor) -> torch.Tensor:
        return F.softplus(raw + self.shift) * self.scale

    def _colour(self, h: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
        return hdr_activation(self.colour(torch.cat([h, self.de(dirs)], -1)))


class PlanesField(_GridField):
    """Two TensoRF VM grids (Chen et al. 2022): density straight from the summed density features,
    colour from appearance features through a linear basis and a small MLP with the view
    direction. ``set_box`` re-grids onto a sub-box (with the Adam moments), ``upsample`` raises the
    resolution (coarse-to-fine)."""

    def __init__(self, aabb: torch.Tensor, resolution: int = 96, components: int = 12, hidden: int = 64,
                 dir_levels: int = 2, density_components: int | None = None, app_dim: int = 27,
                 density_shift: float = -5.0, density_scale: float = 10.0) -> None:
        super().__init__(aabb, dir_levels, density_shift, density_scale)
        self.sigma_grid = PlaneLineGrid(resolution, density_components or components)
        self.app_grid = PlaneLineGrid(resolution, components)
        self.basis = nn.Linear(self.app_grid.out_dim, app_dim, bias=False)
        self._make_colour(app_dim, hidden)

    def grids(self) -> list[nn.Module]:
        return [self.sigma_grid, self.app_grid]

    def density(self, pts: torch.Tensor) -> tuple[torch.Tensor, None]:
        return self._sigma(self.sigma_grid(self.norm(pts)).sum(-1)), None

    def appearance(self, pts: torch.Tensor, dirs: torch.Tensor, h: torch.Tensor | None) -> torch.Tensor:
        return self._colour(self.basis(self.app_grid(self.norm(pts))), dirs)

    @torch.no_grad()
    def set_box(self, lo: torch.Tensor, hi: torch.Tensor, opt_state: dict | None = None) -> None:
        a, b = self.norm.lo, self.norm.hi
        nlo, nhi = (lo.to(a) - a) / (b - a) * 2 - 1, (hi.to(a) - a) / (b - a) * 2 - 1
        for g in self.grids():
            g.resample(g.resolution, nlo, nhi, opt_state)
        self.norm.lo.copy_(lo)
        self.norm.hi.copy_(hi)

    def upsample(self, resolution: int, opt_state: dict | None = None) -> None:
        for g in self.grids():
            g.resample(resolution, opt_state=opt_state)


class HashField(_GridField):
    """One multiresolution hash grid (Müller et al. 2022) and an MLP whose first output is the
    density and the rest the feature ``h`` the colour MLP reads."""

    def __init__(self, aabb: torch.Tensor, resolution: int = 96, hidden: int = 64, dir_levels: int = 2,
                 density_shift: float = -5.0, density_scale: float = 10.0, **_: object) -> None:
        super().__init__(aabb, dir_levels, density_shift, density_scale)
        self.enc = HashGrid(levels=8, features=2, log2_size=15, base=8, finest=resolution * 2)
        self.density_mlp = nn.Sequential(nn.Linear(self.enc.out_dim, hidden), nn.ReLU(), nn.Linear(hidden, 1 + hidden))
        self._make_colour(hidden, hidden)

    def grids(self) -> list[nn.Module]:
        return [self.enc]

    def density(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.density_mlp(self.enc(self.norm(pts)))
        return self._sigma(out[..., 0]), F.relu(out[..., 1:])

    def appearance(self, pts: torch.Tensor, dirs: torch.Tensor, h: torch.Tensor | None) -> torch.Tensor:
        return self._colour(h, dirs)


def neus_optical_depth(sdf: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """NeuS's discrete opacity (Wang et al. 2021, eq. 13) as optical depth per interval: for the signed
    distances ``sdf (..., N+1)`` at the interval endpoints, ``α_i = max(1 − Φ(f_{i+1})/Φ(f_i), 0)`` with
    ``Φ(f) = sigmoid(f/β)``, returned as ``τ_i = −log(1 − α_i) = max(softplus(−f_{i+1}/β) − softplus(−f_i/β), 0)``
    ``(..., N)`` (≥ 0, finite for any |sdf| and β > 0). Unbiased to first order: a ray through a plane has
    its weight peak at the zero level, and one passing at distance d outside the surface gathers opacity
    ``≈ 1 − Φ(d)/Φ(∞)`` whatever the curvature — the silhouette's half opacity lies on the zero level, where
    VolSDF's density (:func:`laplace_density`) widens it by a few β."""
    sp = F.softplus(-sdf / beta)
    return (sp[..., 1:] - sp[..., :-1]).clamp_min(0.0)


def laplace_density(sdf: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """VolSDF density (Yariv et al. 2021, eq. 2–3): ``σ = (1/β) Ψ_β(−sdf)`` with Ψ_β the CDF of a
    zero-mean Laplace of scale β — ``½ exp(−sdf/β)`` outside (sdf > 0), ``1 − ½ exp(sdf/β)`` inside.
    Bounded by 1/β; the exponent is never positive, so any |sdf| and β > 0 stay finite (and so do
    the gradients)."""
    e = 0.5 * torch.exp(-sdf.abs() / beta)
    return torch.where(sdf > 0, e, 1.0 - e) / beta


class SDFField(_GridField):
    """A signed distance field rendered by volume rendering (VolSDF density, :func:`laplace_density`;
    MonoSDF's grid variant, Yu et al. 2022, with TensoRF plane/line features): ``sdf(x) = ‖x_n‖·s − r₀s
    + MLP(grid(x_n))`` — a sphere of radius ``r₀`` (in the box's normalised units, ``s`` its mean
    half-size) to start from (geometric initialisation, Atzmon & Lipman 2020), the grid and MLP
    learning the rest; the MLP's other outputs are the feature the colour branch reads. β (world
    units) is learned, from ``beta_init``, floored at ``beta_min`` and capped by ``beta_cap`` (the trainer's
    schedule, :attr:`rawfield.radiance.model.RadianceConfig.beta_end`). :meth:`eikonal` is the
    regulariser ``E(‖∇sdf‖ − 1)²`` (Gropp et al. 2020) the trainer adds; :meth:`sdf` and
    :meth:`normals` serve mesh export. The box never re-grids (``set_box``/``upsample``: the sphere
    start is tied to the original box)."""

    def __init__(self, aabb: torch.Tensor, resolution: int = 96, components: int = 12, hidden: int = 64,
                 dir_levels: int = 2, radius: float = 0.6, beta_init: float = 0.05, beta_min: float = 1e-4,
                 **_: object) -> None:
        super().__init__(aabb, dir_levels, 0.0, 1.0)
        self.grid = PlaneLineGrid(resolution, components, init_scale=0.01)
        self.geo = nn.Sequential(nn.Linear(self.grid.out_dim + 3, hidden), nn.Softplus(beta=100),
                                 nn.Linear(hidden, 1 + hidden))
        with torch.no_grad():
            self.geo[-1].weight[0].zero_()
            self.geo[-1].bias[0] = 0.0
        self.radius, self.beta_min = radius, beta_min
        self.log_beta = nn.Parameter(torch.tensor(math.log(beta_init)))  # at the MLPs' learning rate
        # the trainer's schedule caps β (RadianceConfig.beta_end); a buffer, so a saved run renders with it
        self.register_buffer("beta_cap", torch.tensor(math.inf))
        self.beta_start = beta_init
        self.register_buffer("half_size", ((aabb[1] - aabb[0]) / 2).float().mean())
        self._make_colour(hidden, hidden)

    def grids(self) -> list[nn.Module]:
        return [self.grid]

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):  # runs saved before the β cap: none
        state_dict.setdefault(prefix + "beta_cap", torch.tensor(math.inf))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @property
    def beta(self) -> torch.Tensor:
        return torch.minimum(self.beta_min + torch.exp(self.log_beta), self.beta_cap)

    def _geometry(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        xn = self.norm(pts)
        out = self.geo(torch.cat([self.grid(xn), xn], -1))
        sdf = (xn.norm(dim=-1) - self.radius) * self.half_size + out[..., 0] * self.half_size
        return sdf, F.relu(out[..., 1:])

    def sdf(self, pts: torch.Tensor) -> torch.Tensor:
        """Signed distance (world units, > 0 outside) at ``pts (P, 3)``."""
        return self._geometry(pts)[0]

    def normals(self, pts: torch.Tensor) -> torch.Tensor:
        """Unit outward normals ``∇sdf / ‖∇sdf‖`` at ``pts (P, 3)`` (no graph kept)."""
        with torch.enable_grad():
            x = pts.detach().requires_grad_()
            (g,) = torch.autograd.grad(self.sdf(x).sum(), x)
        return F.normalize(g, dim=-1)

    def eikonal(self, pts: torch.Tensor) -> torch.Tensor:
        """``mean((‖∇sdf(pts)‖ − 1)²)``, differentiable in the parameters (double backward)."""
        x = pts.detach().requires_grad_()
        (g,) = torch.autograd.grad(self.sdf(x).sum(), x, create_graph=True)
        return ((g.norm(dim=-1) - 1.0) ** 2).mean()

    def density(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        sdf, h = self._geometry(pts)
        return laplace_density(sdf, self.beta), h

    def interval_density(self, pts: torch.Tensor, delta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """NeuS rendering (:func:`neus_optical_depth`): ``pts (R, N+1, 3)`` interval endpoints along each ray,
        ``delta (R, N)`` the interval lengths → densities ``(R, N)`` (optical depth / length, so that
        :func:`rawfield.radiance.volrend.volume_render` composites NeuS's α) and the interval features
        ``(R, N, F)`` (the endpoints' mean)."""
        sdf, h = self._geometry(pts.reshape(-1, 3))
        sdf, h = sdf.reshape(pts.shape[:-1]), h.reshape(*pts.shape[:-1], -1)
        tau = neus_optical_depth(sdf, self.beta)
        return tau / delta.clamp_min(1e-12), 0.5 * (h[..., 1:, :] + h[..., :-1, :])

    def appearance(self, pts: torch.Tensor, dirs: torch.Tensor, h: torch.Tensor | None) -> torch.Tensor:
        return self._colour(h, dirs)


FIELDS: dict[str, type[RadianceField]] = {"planes": PlanesField, "hash": HashField, "mlp": NeRFMLP, "sdf": SDFField}
"""Field name → class; every class takes ``(aabb, **settings)``."""

_OLD_NAMES = {"fast": "planes"}  # run folders written before 0.2 store field="fast"


def make_field(name: str, aabb: torch.Tensor, **settings) -> RadianceField:
    """A field of :data:`FIELDS` by name (unknown names raise, listing the valid ones)."""
    name = _OLD_NAMES.get(name, name)
    if name not in FIELDS:
        raise unknown_method("field", name, list(FIELDS))
    return FIELDS[name](aabb, **settings)
