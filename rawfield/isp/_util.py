"""Shared helpers of the ISP stages: input checks, dtype handling, per-frame parameters."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from rawfield.errors import InvalidInputError

Number = float | int
ParamLike = Number | Sequence[Number] | torch.Tensor


def check_image(x: torch.Tensor, stage: str, channels: int | None = None) -> None:
    """Raise :class:`InvalidInputError` unless ``x`` is a finite float tensor ``(..., C, H, W)``."""
    if not isinstance(x, torch.Tensor):
        raise InvalidInputError(f"{stage}: expected a torch.Tensor, got {type(x).__name__}")
    if x.ndim < 3:
        raise InvalidInputError(f"{stage}: expected shape (..., C, H, W), got {tuple(x.shape)}")
    if channels is not None and x.shape[-3] != channels:
        raise InvalidInputError(f"{stage}: expected {channels} channel(s), got shape {tuple(x.shape)}")
    if not x.is_floating_point():
        raise InvalidInputError(f"{stage}: expected a float tensor, got {x.dtype}",
                                hint="convert with x.float() (levels() takes raw counts as float)")
    # a sum propagates NaN/inf and costs one fast pass; only an overflowing sum needs the exact check
    if not bool(torch.isfinite(x.sum())) and not bool(torch.isfinite(x).all()):
        raise InvalidInputError(f"{stage}: input holds NaN or inf",
                                hint="check the previous stage or the raw data; linear values must be finite")


def compute_dtype(x: torch.Tensor) -> torch.dtype:
    """float32 for half/bfloat16 inputs (their range and precision break the maths), else x.dtype."""
    return torch.float32 if x.dtype in (torch.float16, torch.bfloat16) else x.dtype


def per_frame(p: ParamLike, x: torch.Tensor, trailing: int) -> torch.Tensor:
    """Turn a scalar, a ``(B,)`` or ``(B, K)`` parameter into a tensor broadcastable to ``x``.

    ``trailing`` is the number of image dims after the parameter's own dims (e.g. 3 for a
    per-frame scalar against ``(B, C, H, W)``, 2 for a per-channel vector ``(B, C)``).
    """
    t = torch.as_tensor(p, dtype=compute_dtype(x), device=x.device)
    if not bool(torch.isfinite(t).all()):
        raise InvalidInputError("parameter holds NaN or inf")
    return t.reshape(t.shape + (1,) * trailing) if t.ndim else t
