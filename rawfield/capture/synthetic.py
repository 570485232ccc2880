"""Synthetic captures the project makes itself: a test chart scene and DNGs of it.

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
from rawfield.capture.dng import write_dng
from rawfield.isp.unprocess import unprocess

# A plausible sensor: the rose14bit capture's D65 ColorMatrix2 (see ../shared/data/README.md).
DEFAULT_XYZ_TO_CAMERA = np.array([[0.9020, -0.2890, -0.0715], [-0.4535, 1.2436, 0.2348], [-0.0934, 0.1919, 0.7086]])


def normalised_colour_matrix(xyz_to_camera: np.ndarray) -> np.ndarray:
    """Scale an XYZ→camera matrix so that the D65 white (Y = 1) gives a neutral whose largest
    component is 1 (the DNG convention: white at the white level)."""
    from rawfield.isp.camera_colour import D65_XY, xy_to_xyz

    m = np.asarray(xyz_to_camera, dtype=np.float64)
    return m / (m @ xy_to_xyz(D65_XY)).max()


def colorchecker_linear_srgb() -> np.ndarray:
    """``(24, 3)`` linear sRGB (D65) of the ColorChecker patches, row-major from dark skin."""
    colour = _lazy.colour()
    cc = colour.CCS_COLOURCHECKERS["ColorChecker24 - After November 2014"]
    xyz = colour.xyY_to_XYZ(np.array(list(cc.data.values())))
    return np.asarray(colour.XYZ_to_RGB(xyz, "sRGB", cc.illuminant, chromatic_adaptation_transform="Bradford",
                                        apply_cctf_encoding=False))


def test_chart(height: int = 400, width: int = 600) -> torch.Tensor:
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
                        shot_noise: float = 5e-5, seed: int = 0, exposure_time: float = 1 / 100,
                        iso: float = 100, **dng_kw) -> Path:
    """Unprocess ``scene`` (linear sRGB ``(3, H, W)``, default :func:`test_chart`) into a 14-bit DNG.

    Adds Poisson-Gaussian noise (variance ``shot·x + read`` in normalised units, Foi 2008), writes
    the matching NoiseProfile, AsShotNeutral and D65 ColorMatrix, so that developing the file with
    as-shot white balance reproduces the scene.
    """
    scene = test_chart() if scene is None else scene
    xyz_to_camera = normalised_colour_matrix(xyz_to_camera)
    raw, neutral = unprocess(scene, xyz_to_camera=xyz_to_camera, cfa=cfa, ev=ev)
    rng = torch.Generator().manual_seed(seed)
    x = raw.clamp_min(0.0)
    noisy = x + torch.randn(x.shape, generator=rng) * torch.sqrt(shot_noise * x + read_noise)
    counts = black_level + noisy * (white_level - black_level)
    data = counts.round().clamp(0, white_level).to(torch.int32).numpy().astype(np.uint16)
    data = data[0] if cfa is not None else np.ascontiguousarray(data.transpose(1, 2, 0))
    return write_dng(path, data, cfa=cfa, black_level=black_level, white_level=white_level,
                     as_shot_neutral=neutral, color_matrix=xyz_to_camera, calibration_illuminant=21,
                     noise_profile=[(shot_noise, read_noise)] * 3, exposure_time=exposure_time, iso=iso,
                     **dng_kw)
