"""Sensor noise models (``rawfield.isp.noise``).

Units: signal ``x`` is normalised raw (0 = black, 1 = white level), per CFA channel. Terms, each
separate and skipped when zero (RawNeRF's advantage comes from modelling them):

- shot (Poisson) noise of gain ``a``: ``y = a · Poisson(x / a)`` (Foi et al. 2008, "Practical
  Poissonian-Gaussian noise modeling and fitting for single-image raw-data", eq. 1–3);
- read (Gaussian) noise of variance ``b`` → together ``var(y) = a·x + b``; the heteroscedastic
  Gaussian approximation ``y = x + sqrt(a·x + b)·N(0, 1)`` is ``sample(..., exact_poisson=False)``;
- row noise: one Gaussian offset per row, variance ``row`` (Wei et al. 2020, ELD, N_row);
- fixed-pattern noise: PRNU (per-pixel gain ``1 + N(0, prnu²)``) and DSNU (per-pixel offset
  ``N(0, dsnu²)``), fixed for a sensor by ``pattern_seed``;
- quantisation to ``bits`` over [black, white] (variance ``q²/12``) and clipping at white.

``shot`` and ``read`` are ``(3,)`` per R, G, B (both greens share G). Built from a DNG NoiseProfile
(:meth:`NoiseModel.from_dng`), a calibration profile (:meth:`from_profile`), or sampled like
Brooks et al. 2019 ("Unprocessing images for learned raw denoising", §3.2):
``log shot ~ U(log 1e-4, log 0.012)``, ``log read = 2.18·log shot + 1.20 + N(0, 0.26)``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import torch

from rawfield.errors import InvalidInputError
from rawfield.isp._util import check_image
from rawfield.isp.cfa import cfa_masks

_MIN_VAR = 1e-12


def _per_channel(v: Any, name: str) -> tuple[float, float, float]:
    a = np.broadcast_to(np.asarray(v, dtype=np.float64), (3,))
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise InvalidInputError(f"noise {name} must be finite and >= 0, got {a.tolist()}")
    return tuple(float(t) for t in a)  # type: ignore[return-value]


@dataclass(frozen=True)
class NoiseModel:
    """Parameters of the sensor noise (see module doc). All variances in normalised units²."""

    shot: tuple[float, float, float] = (0.0, 0.0, 0.0)
    read: tuple[float, float, float] = (0.0, 0.0, 0.0)
    row: float = 0.0
    prnu: float = 0.0
    dsnu: float = 0.0
    bits: int | None = None
    clip: bool = True
    pattern_seed: int = 0
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "shot", _per_channel(self.shot, "shot"))
        object.__setattr__(self, "read", _per_channel(self.read, "read"))
        for name in ("row", "prnu", "dsnu"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0:
                raise InvalidInputError(f"noise {name} must be finite and >= 0, got {v}")
        if self.bits is not None and not 1 <= int(self.bits) <= 32:
            raise InvalidInputError(f"noise bits must be in 1..32, got {self.bits}")

    # -- constructors -------------------------------------------------------------------------
    @classmethod
    def from_dng(cls, noise_profile: list[tuple[float, float]], **kw) -> NoiseModel:
        """DNG NoiseProfile ``[(S, O), ...]`` (one pair, or one per plane R, G, B): var = S·x + O."""
        pairs = list(noise_profile)
        if not pairs:
            raise InvalidInputError("empty NoiseProfile")
        if len(pairs) == 1:
            pairs = pairs * 3
        return cls(shot=[p[0] for p in pairs[:3]], read=[p[1] for p in pairs[:3]], **kw)

    @classmethod
    def from_profile(cls, profile: dict[str, Any]) -> NoiseModel:
        """From a calibration profile dict: ``{"shot": [...], "read": [...], "row": ..., ...}``
        (per CFA channel R, G, B; a 4-entry list for R, G1, G2, B averages the greens)."""
        p = dict(profile.get("noise", profile))

        def rgb(v):
            v = list(np.ravel(v))
            return [v[0], (v[1] + v[2]) / 2, v[3]] if len(v) == 4 else v

        keys = {"shot", "read", "row", "prnu", "dsnu", "bits", "clip", "pattern_seed"}
        kw = {k: p[k] for k in keys & set(p)}
        for k in ("shot", "read"):
            if k in kw:
                kw[k] = rgb(kw[k])
        return cls(**kw)

    @classmethod
    def sample_brooks2019(cls, generator: np.random.Generator, **kw) -> NoiseModel:
        """Random shot/read levels as in Brooks et al. 2019 (same level for all channels)."""
        log_shot = generator.uniform(math.log(1e-4), math.log(0.012))
        log_read = 2.18 * log_shot + 1.20 + generator.normal(0.0, 0.26)
        # as in their code: variance = x·shot + read with shot = exp(log_shot), read = exp(log_read)
        return cls(shot=[math.exp(log_shot)] * 3, read=[math.exp(log_read)] * 3, **kw)

    def to_profile(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("meta")
        d["shot"], d["read"] = list(self.shot), list(self.read)
        return d

    def scaled(self, gain: float) -> NoiseModel:
        """The model after a digital gain ``gain`` (e.g. brightness restored after less light):
        shot scales by ``gain``, variances of the additive terms by ``gain²``."""
        g = float(gain)
        return NoiseModel(shot=[s * g for s in self.shot], read=[r * g * g for r in self.read], row=self.row * g * g,
                          prnu=self.prnu, dsnu=self.dsnu * g, bits=self.bits, clip=self.clip,
                          pattern_seed=self.pattern_seed)

    # -- which terms are active (the simulator plans with these) --------------------------------
    def terms(self) -> list[str]:
        """Names of the non-zero terms, in the order :meth:`sample` applies them."""
        out = []
        if self.prnu > 0:
            out.append("prnu")
        if any(self.shot):
            out.append("shot")
        if any(self.read):
            out.append("read")
        if self.dsnu > 0:
            out.append("dsnu")
        if self.row > 0:
            out.append("row")
        if self.clip:
            out.append("clip")
        if self.bits:
            out.append("quantise")
        return out

    # -- maths -------------------------------------------------------------------------------------
    def _maps(self, x: torch.Tensor, cfa: str | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-pixel (shot, read) broadcastable to ``x`` ``(..., C, H, W)``."""
        s = torch.tensor(self.shot, dtype=x.dtype, device=x.device)
        r = torch.tensor(self.read, dtype=x.dtype, device=x.device)
        if x.shape[-3] == 3:
            return s[:, None, None], r[:, None, None]
        if x.shape[-3] == 1 and cfa is not None:
            m = cfa_masks(cfa, x.shape[-2], x.shape[-1], x.device, x.dtype)
            return torch.einsum("c,chw->hw", s, m)[None], torch.einsum("c,chw->hw", r, m)[None]
        if x.shape[-3] == 1 and len(set(self.shot)) == 1 and len(set(self.read)) == 1:
            return s[:1, None, None], r[:1, None, None]
        raise InvalidInputError("noise: a mosaic with per-channel parameters needs cfa=")

    def variance(self, x: torch.Tensor, cfa: str | None = None) -> torch.Tensor:
        """``var(y | x) = a·max(x, 0) + b + row + dsnu² + (prnu·x)² + q²/12`` (same shape as x)."""
        check_image(x, "noise variance")
        a, b = self._maps(x, cfa)
        xp = x.clamp_min(0)
        v = a * xp + b + self.row + self.dsnu**2 + (self.prnu * xp) ** 2
        if self.bits:
            v = v + (1.0 / (2**self.bits - 1)) ** 2 / 12
        return v.clamp_min(_MIN_VAR)

    def log_likelihood(self, y: torch.Tensor, x: torch.Tensor, cfa: str | None = None) -> torch.Tensor:
        """Heteroscedastic Gaussian log-likelihood ``log N(y; x, var(x))`` per pixel, differentiable in
        ``x`` (a training loss: ``-log_likelihood(...).mean()``). Finite for any finite input."""
        check_image(y, "noise log-likelihood")
        v = self.variance(x, cfa)
        return -0.5 * ((y - x) ** 2 / v + torch.log(v) + math.log(2 * math.pi))

    def fixed_pattern(self, shape: tuple[int, ...], dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
        """The sensor's PRNU gain and DSNU offset maps (deterministic in ``pattern_seed``)."""
        g = torch.Generator().manual_seed(int(self.pattern_seed))
        gain = 1.0 + self.prnu * torch.randn(shape, generator=g, dtype=dtype)
        offset = self.dsnu * torch.randn(shape, generator=g, dtype=dtype)
        return gain, offset

    def sample(self, x: torch.Tensor, cfa: str | None = None, *, generator: torch.Generator | None = None,
               exact_poisson: bool = True) -> torch.Tensor:
        """A noisy capture of the clean normalised signal ``x`` (``(..., C, H, W)``): the functions of
        :data:`NOISE_TERMS` for the non-zero terms only, in :meth:`terms` order. Seeded by ``generator``."""
        check_image(x, "noise sample")
        y = x.clamp_min(0)
        for name in self.terms():
            y = NOISE_TERMS[name](y, self, cfa, generator, exact_poisson)
        return y


def _prnu(y, model: NoiseModel, cfa, generator, exact):
    gain, _ = model.fixed_pattern(tuple(y.shape[-3:]), y.dtype)
    return y * gain


def _shot(y, model: NoiseModel, cfa, generator, exact):
    a, _ = model._maps(y, cfa)
    if exact:
        safe = a.clamp_min(1e-12)
        return torch.where(a > 0, torch.poisson(y.clamp_min(0) / safe, generator=generator) * safe, y)
    return y + torch.sqrt(a * y.clamp_min(0)) * torch.randn(y.shape, generator=generator, dtype=y.dtype)


def _read(y, model: NoiseModel, cfa, generator, exact):
    _, b = model._maps(y, cfa)
    return y + torch.sqrt(b) * torch.randn(y.shape, generator=generator, dtype=y.dtype)


def _dsnu(y, model: NoiseModel, cfa, generator, exact):
    _, offset = model.fixed_pattern(tuple(y.shape[-3:]), y.dtype)
    return y + offset


def _row(y, model: NoiseModel, cfa, generator, exact):
    rows = torch.randn((*y.shape[:-1], 1), generator=generator, dtype=y.dtype)
    return y + math.sqrt(model.row) * rows


def _clip(y, model: NoiseModel, cfa, generator, exact):
    return y.clamp(max=1.0)


def _quantise(y, model: NoiseModel, cfa, generator, exact):
    q = 2**model.bits - 1
    return torch.round(y * q) / q


NOISE_TERMS = {"prnu": _prnu, "shot": _shot, "read": _read, "dsnu": _dsnu, "row": _row, "clip": _clip,
               "quantise": _quantise}


# -- generalised Anscombe transform --------------------------------------------------------------
def anscombe(z: torch.Tensor, gain: float = 1.0, sigma: float = 0.0) -> torch.Tensor:
    """Generalised Anscombe transform (Murtagh et al. 1995; Mäkitalo & Foi 2013 eq. 4) for
    ``z = gain·Poisson(x/gain) + N(0, sigma²)``: ``(2/gain)·sqrt(gain·z + 3/8·gain² + sigma²)``,
    stabilising the variance to ≈ 1. Values below the root's zero map to 0."""
    arg = gain * z + 0.375 * gain * gain + sigma * sigma
    return (2.0 / gain) * torch.sqrt(arg.clamp_min(0.0))


def _expected_gat(x: np.ndarray, gain: float, sigma: float) -> np.ndarray:
    """E[anscombe(z)] for z = gain·Poisson(x/gain) + N(0, sigma²), by summing the Poisson pmf and
    Gauss–Hermite quadrature over the Gaussian (the 'exact' forward map of Mäkitalo & Foi 2013)."""
    from scipy.stats import poisson

    lam = np.asarray(x, np.float64) / gain
    kmax = int(np.max(lam) + 12 * np.sqrt(np.max(lam) + 1) + 20)
    k = np.arange(kmax + 1)
    pmf = poisson.pmf(k[None, :], lam[:, None])  # (n, K)
    nodes, weights = np.polynomial.hermite_e.hermegauss(48)
    weights = weights / weights.sum()
    z = gain * k[None, :, None] + sigma * nodes[None, None, :]
    f = (2.0 / gain) * np.sqrt(np.clip(gain * z + 0.375 * gain**2 + sigma**2, 0.0, None))
    return np.einsum("nk,nkq,q->n", pmf, f, weights)


@lru_cache(maxsize=32)
def _inverse_table(gain: float, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    xs = np.concatenate([[0.0], np.geomspace(1e-4, 400.0, 600)]) * max(gain, 1e-12)
    return xs, np.maximum.accumulate(_expected_gat(xs, gain, sigma))  # monotone for interpolation


def inverse_anscombe(d: torch.Tensor, gain: float = 1.0, sigma: float = 0.0) -> torch.Tensor:
    """Exact unbiased inverse of :func:`anscombe` (Mäkitalo & Foi 2013): the ``x`` whose expected
    transformed value is ``d``, i.e. ``inverse(E[anscombe(z) | x]) = x`` — apply it to a denoised
    (expected) value, not to single noisy samples. Tabulated numerically and interpolated
    (monotone), with the algebraic inverse beyond the table (where the two agree)."""
    xs, ed = _inverse_table(float(gain), float(sigma))
    dn = d.detach().cpu().numpy().astype(np.float64)
    x = np.interp(dn, ed, xs)
    algebraic = ((dn * gain / 2.0) ** 2 - 0.375 * gain**2 - sigma**2) / gain
    x = np.where(dn > ed[-1], algebraic, x)
    x = np.where(dn < ed[0], 0.0, x)
    return torch.as_tensor(x, dtype=d.dtype, device=d.device)


def noise_sigma(img) -> float:
    """Noise standard deviation of an image ``(C, H, W)`` (Immerkær 1996: mean absolute response
    of a Laplacian-difference mask, × √(π/2) / 6), averaged over channels."""
    import torch.nn.functional as F

    k = torch.tensor([[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]], device=img.device).reshape(1, 1, 3, 3)
    r = F.conv2d(img[:, None].float(), k)  # the mask on the image's device (alignment calls this on CUDA)
    return float(r.abs().mean()) * math.sqrt(math.pi / 2) / 6
