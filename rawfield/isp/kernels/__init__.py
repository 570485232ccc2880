"""Fused kernels of the default develop, picked from a registry by demosaic method.

:data:`KERNELS` maps a demosaic name to its fused develop (``bilinear`` → :func:`.bilinear.fused_bilinear`,
``menon2007`` → :func:`.menon.fused_menon`, numba, or its numpy twin :func:`.menon_np.fused_menon_np`;
``ari2017`` → :func:`.ari.fused_ari`, numba);
:func:`can_fuse` says when the fused path reproduces the staged, differentiable
:class:`~rawfield.isp.Pipeline` (a registered demosaic, a tone curve in :data:`.tone.FAST_TONEMAPS`, no
defect repair, no denoising) — within one code value, tests check it. :mod:`.resample` holds the burst
merge's bicubic resampling (CPU; torch's ``grid_sample`` elsewhere). Every numba kernel is compiled
with ``cache=True``; :func:`use_jit` picks numba or numpy. Importing this package does not import numba.
"""

from __future__ import annotations

import sys
from typing import Any

from rawfield.isp.kernels.tone import FAST_TONEMAPS, tone_lut

JIT_PIXELS = 4_000_000
"""Frames above this many pixels take the numba kernels even in a process that has not loaded numba:
its start-up (importing numba, loading the cached kernels: 0.6–1.4 s on this 2-core machine, measured
2026-12-16/17) is then repaid by its speed (the numpy Menon: 0.2–0.4 s/MP; the numba one: ~0.015)."""


def keep_torch_threads() -> None:
    """Start numba's thread pool now, keeping torch's thread count. numba's OpenMP layer (the libgomp torch loaded)
    sets the calling thread's OpenMP thread count — the one torch reads — to numba's when it starts its pool, so a
    process that gave torch fewer threads (a test worker, a batch in threads) would silently get numba's count back
    at the first parallel kernel. Called on import by every module with ``parallel=True`` kernels; nothing to keep
    (and nothing started) when torch is not loaded."""
    torch = sys.modules.get("torch")
    if torch is None:
        return
    n = torch.get_num_threads()
    import numba

    numba.get_num_threads()  # starts the pool (once a process)
    if torch.get_num_threads() != n:
        torch.set_num_threads(n)


def use_jit(pixels: int) -> bool:
    """Numba for a lone frame of ``pixels``: yes when numba is already loaded or the frame is large
    (:data:`JIT_PIXELS`); else numpy. (A batch asks for numba itself: its start-up is paid once.)"""
    return "numba" in sys.modules or pixels > JIT_PIXELS


def _menon(*args: Any, jit: bool = True, **kw: Any):
    if jit:
        from rawfield.isp.kernels.menon import fused_menon as f
    else:
        from rawfield.isp.kernels.menon_np import fused_menon_np as f
    return f(*args, **kw)


def _bilinear(*args: Any, jit: bool = True, **kw: Any):
    from rawfield.isp.kernels.bilinear import fused_bilinear  # numba only (it is 3 ms/MP once loaded)

    return fused_bilinear(*args, **kw)


def _ari(*args: Any, jit: bool = True, **kw: Any):
    from rawfield.isp.kernels.ari import fused_ari  # numba only (numpy would be no faster than torch)

    return fused_ari(*args, **kw)


KERNELS = {"bilinear": _bilinear, "menon2007": _menon, "ari2017": _ari}
"""Demosaic method → fused develop ``f(counts, cfa, black2x2, white2x2, gains, matrix, ev, clip, *, tonemap_name,
tonemap_white, encoding, bits, jit) -> (H, W, 3)``."""


def can_fuse(config) -> bool:
    """True when a fused kernel reproduces the staged pipeline for ``config`` (a ``PipelineConfig``): ``local``
    (and ``auto``, which is ``local`` for display output) as the fused demosaic to linear, then the operator."""
    return (config.demosaic in KERNELS and config.tonemap in (*FAST_TONEMAPS, "auto", "local") and not config.defects
            and getattr(config, "denoise", "none") == "none")


_NUMBA = {"fused_bilinear": "bilinear", "fused_menon": "menon", "menon_planes": "menon", "fused_ari": "ari",
          "ari_planes": "ari"}


def __getattr__(name: str):  # the numba kernels, imported on first use
    if name in _NUMBA:
        import importlib

        return getattr(importlib.import_module(f"rawfield.isp.kernels.{_NUMBA[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["FAST_TONEMAPS", "JIT_PIXELS", "KERNELS", "ari_planes", "can_fuse", "fused_ari", "fused_bilinear",
           "fused_menon", "menon_planes", "tone_lut", "use_jit"]
