"""Display encodings (transfer functions) and quantisation.

Registry :data:`ENCODINGS`: ``srgb`` (IEC 61966-2-1 piecewise curve), ``rec709`` (ITU-R BT.709 OETF),
``linear``. Each has an exact inverse (:func:`decode`) used by the unprocess direction. The
encoders accept any real input: negatives follow the linear toe, values above 1 the power segment
(extended range); clipping happens only in :func:`quantise`. The power branch is evaluated on
inputs clamped above the breakpoint, so gradients are finite everywhere (no ``where`` NaN trap).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from rawfield.errors import InvalidInputError, unknown_method
from rawfield.isp._util import check_image, compute_dtype


def _piecewise(x: torch.Tensor, cut: float, slope: float, a: float, gamma: float) -> torch.Tensor:
    xf = x.to(compute_dtype(x))
    power = (1 + a) * xf.clamp_min(cut) ** gamma - a
    return torch.where(xf <= cut, slope * xf, power)


def _piecewise_inv(v: torch.Tensor, cut: float, slope: float, a: float, gamma: float) -> torch.Tensor:
    vf = v.to(compute_dtype(v))
    vcut = slope * cut
    power = ((vf.clamp_min(vcut) + a) / (1 + a)) ** (1 / gamma)
    return torch.where(vf <= vcut, vf / slope, power)


_SRGB = (0.0031308, 12.92, 0.055, 1 / 2.4)
_REC709 = (0.018, 4.5, 0.099, 0.45)

ENCODINGS: dict[str, tuple[Callable[[torch.Tensor], torch.Tensor], Callable[[torch.Tensor], torch.Tensor]]] = {
    "srgb": (lambda x: _piecewise(x, *_SRGB), lambda v: _piecewise_inv(v, *_SRGB)),
    "rec709": (lambda x: _piecewise(x, *_REC709), lambda v: _piecewise_inv(v, *_REC709)),
    "linear": (lambda x: x.to(compute_dtype(x)), lambda v: v.to(compute_dtype(v))),
}


def _lookup(name: str):
    try:
        return ENCODINGS[name]
    except KeyError:
        raise unknown_method("encoding", name, list(ENCODINGS)) from None


def encode(x: torch.Tensor, encoding: str = "srgb") -> torch.Tensor:
    """Display-linear ``x (..., C, H, W)`` → encoded values (1 stays 1)."""
    check_image(x, f"encode {encoding}")
    return _lookup(encoding)[0](x)


def decode(v: torch.Tensor, encoding: str = "srgb") -> torch.Tensor:
    """Exact inverse of :func:`encode`."""
    check_image(v, f"decode {encoding}")
    return _lookup(encoding)[1](v)


def quantise(x: torch.Tensor, bits: int = 8) -> np.ndarray:
    """Clip to [0, 1] and round to ``uint8`` (bits=8) or ``uint16`` (bits=16); returns numpy.
    Not differentiable (the one stage that is not)."""
    if bits not in (8, 16):
        raise InvalidInputError(f"quantise: bits must be 8 or 16, got {bits}")
    check_image(x, "quantise")
    top = 2**bits - 1
    q = torch.round(x.detach().to(torch.float32).clamp(0.0, 1.0) * top)
    return q.cpu().numpy().astype(np.uint8 if bits == 8 else np.uint16)


class Encode(nn.Module):
    """Module twin of :func:`encode`."""

    def __init__(self, encoding: str = "srgb") -> None:
        super().__init__()
        _lookup(encoding)
        self.encoding = encoding

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return encode(x, self.encoding)
