"""Charts the project makes itself: a ColorChecker + ramp + zone-plate scene and DNGs of it.

Used by ``rawfield demo`` and by the tests, so that everything runs on a machine without
``../shared/data``. The chart holds the 24 ColorChecker patches (colour-science's
"ColorChecker24 - After November 2014" xyY, adapted D50 → D65, in linear sRGB), a neutral ramp and
a zone plate (fine detail for demosaicing).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rawfield import _lazy
from rawfield.sim.sensor import DEFAULT_XYZ_TO_CAMERA, CaptureSettings, Scene, Sensor, simulate_capture, write_capture


def colorchecker_linear_srgb() -> np.ndarray:
    """``(24, 3)`` linear sRGB (D65) of the ColorChecker patches, row-major from dark skin."""
    colour = _lazy.colour()
    cc = colour.CCS_COLOURCHECKERS["ColorChecker24 - After November 2014"]
    xyz = colour.xyY_to_XYZ(np.array(list(cc.data.values())))
    return np.asarray(colour.XYZ_to_RGB(xyz, "sRGB", cc.illuminant, chromatic_adaptation_transform="Bradford",
                                        apply_cctf_encoding=False))


def reference_chart(height: int = 400, width: int = 600) -> torch.Tensor:
    """Linear sRGB chart ``(3, H, W)`` in [0, ~1]: patches (top 2/3), ramp and zone plate (bottom)."""
    img = torch.full((3, height, width), 0.03)
    patches = torch.as_tensor(colorchecker_linear_srgb(), dtype=torch.float32)
    top = int(height * 2 / 3)
    ph, pw = top // 4, width // 6
    for i in range(24):
        r, c = divmod(i, 6)
        y0, x0 = r * ph + ph // 8, c * pw + pw // 8
        img[:, y0 : y0 + ph * 3 // 4, x0 : x0 + pw * 3 // 4] = patches[i][:, None, None]
    ramp = torch.linspace(0.0, 1.0, width // 2)
    img[:, top:, : width // 2] = ramp[None, None, :]
    yy, xx = torch.meshgrid(torch.arange(height - top).float(), torch.arange(width - width // 2).float(),
                            indexing="ij")
    cy, cx = (height - top) / 2, (width - width // 2) / 2
    zone = 0.5 + 0.4 * torch.cos(np.pi * ((yy - cy) ** 2 + (xx - cx) ** 2) / (2.2 * max(cy, cx)))
    img[:, top:, width // 2 :] = zone * torch.tensor([0.9, 0.7, 0.5])[:, None, None]
    return img


def write_synthetic_dng(path: str | Path, scene: torch.Tensor | None = None, *, cfa: str = "RGGB",
                        xyz_to_camera: np.ndarray = DEFAULT_XYZ_TO_CAMERA, ev: float = -0.5,
                        black_level: int = 512, white_level: int = 16383, read_noise: float = 2e-5,
                        shot_noise: float = 5e-5, seed: int = 0, iso: float = 100, **dng_kw) -> Path:
    """Simulate a capture of ``scene`` (linear sRGB ``(3, H, W)``, default :func:`reference_chart`) ``ev``
    stops under the reference exposure, with Poisson-Gaussian noise (variance ``shot·x + read``,
    Foi 2008), and write it as a 14-bit DNG whose as-shot develop reproduces the scene."""
    from rawfield.isp.noise import NoiseModel

    scene = reference_chart() if scene is None else scene
    camera = Sensor(xyz_to_camera=xyz_to_camera, cfa=cfa, black_level=black_level, white_level=white_level,
                    noise=NoiseModel(shot=[shot_noise] * 3, read=[read_noise] * 3), base_iso=iso,
                    make=dng_kw.pop("make", "rawfield"), model=dng_kw.pop("model", "Synthetic"))
    settings = CaptureSettings(shutter=2.0**ev / 100, iso=iso, reference_shutter=1 / 100, seed=seed)
    return write_capture(path, simulate_capture(Scene(scene), camera, settings), camera, **dng_kw)
