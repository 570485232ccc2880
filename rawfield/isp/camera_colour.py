"""Camera colour calibration as the DNG specification (1.6, chapter 6) defines it.

A camera is described by XYZ→camera colour matrices ``CM_i`` measured under calibration
illuminants of correlated colour temperature ``T_i`` (ColorMatrix1/2, CalibrationIlluminant1/2),
optional CameraCalibration ``CC_i``, AnalogBalance ``AB`` and ForwardMatrix ``FM_i``.
For a scene white of temperature ``T`` the matrices are interpolated linearly in ``1/T``
between the two illuminants (clamped outside them). Names used throughout:

- *neutral*: the camera's raw response to the scene white (AsShotNeutral), ``(3,)``;
- *white-balanced camera RGB*: raw RGB divided by the neutral (so white is (1, 1, 1));
- ``camera_to_xyz_d50(neutral)``: ``(3, 3)`` matrix from white-balanced camera RGB to CIE XYZ
  adapted to D50 (the DNG profile connection space), white → D50 with Y = 1.

For non-DNG files the single LibRaw/Adobe matrix (XYZ(D65)→camera) is used for both illuminants.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rawfield.errors import InvalidInputError
from rawfield.isp import colorimetry as _cm
from rawfield.isp.colorimetry import xy_to_xyz  # noqa: F401 (part of this module's API)

# EXIF LightSource codes → correlated colour temperature in kelvin (CIE values where defined).
ILLUMINANT_CCT: dict[int, float] = {
    1: 5500.0, 2: 4150.0, 3: 2856.0, 4: 5500.0, 9: 5500.0, 10: 6500.0, 11: 7500.0, 12: 6430.0,
    13: 5000.0, 14: 4150.0, 15: 3450.0, 16: 2940.0, 17: 2856.0, 18: 4874.0, 19: 6774.0,
    20: 5503.0, 21: 6504.0, 22: 7504.0, 23: 5003.0, 24: 3200.0,
}
D50_XY = np.array([0.34567, 0.35850])
D65_XY = np.array([0.31270, 0.32900])


def xy_to_cct(xy: np.ndarray) -> float:
    """Correlated colour temperature (K) of a chromaticity, Robertson 1968 (as the DNG SDK does),
    clipped to 1000–50000 K (6504 K where it is undefined)."""
    cct = _cm.xy_to_cct(np.asarray(xy, dtype=np.float64))
    return float(np.clip(cct, 1000.0, 50000.0)) if np.isfinite(cct) else 6504.0


def cct_to_xy(cct: float) -> np.ndarray:
    """Planckian-locus chromaticity of ``cct`` kelvin (Kang et al. 2002, clipped to 1667–25000 K)."""
    return _cm.cct_to_xy(float(np.clip(cct, 1667.0, 25000.0)))


def chromatic_adaptation(src_xy: np.ndarray, dst_xy: np.ndarray, transform: str = "Bradford") -> np.ndarray:
    """``(3, 3)`` von Kries-type adaptation matrix in XYZ (Bradford, CAT16, CAT02, Von Kries)."""
    return _cm.adaptation_matrix(src_xy, dst_xy, transform)


@dataclass(frozen=True)
class ColourCalibration:
    """The colour tags of a camera (see module doc). Matrices are float64 ``(3, 3)``."""

    colour_matrices: tuple[np.ndarray, ...]
    illuminant_cct: tuple[float, ...]
    forward_matrices: tuple[np.ndarray, ...] = ()
    camera_calibrations: tuple[np.ndarray, ...] = ()
    analog_balance: np.ndarray = field(default_factory=lambda: np.ones(3))
    source: str = "dng"

    def __post_init__(self) -> None:
        if not self.colour_matrices or len(self.colour_matrices) != len(self.illuminant_cct):
            raise InvalidInputError("ColourCalibration needs one colour matrix per illuminant")
        for m in self.colour_matrices:
            if np.asarray(m).shape != (3, 3) or not np.all(np.isfinite(m)) or abs(np.linalg.det(m)) < 1e-12:
                raise InvalidInputError("colour matrix must be a finite, invertible 3x3")

    # -- interpolation -------------------------------------------------------------------------
    def _weight(self, cct: float) -> float:
        if len(self.illuminant_cct) == 1:
            return 1.0
        t1, t2 = self.illuminant_cct[0], self.illuminant_cct[1]
        if abs(t1 - t2) < 1e-6:
            return 1.0
        w = (1.0 / cct - 1.0 / t2) / (1.0 / t1 - 1.0 / t2)
        return float(np.clip(w, 0.0, 1.0))

    def _mix(self, mats: tuple[np.ndarray, ...], cct: float) -> np.ndarray:
        if len(mats) == 1:
            return np.asarray(mats[0], dtype=np.float64)
        w = self._weight(cct)
        return w * np.asarray(mats[0], dtype=np.float64) + (1 - w) * np.asarray(mats[1], dtype=np.float64)

    def _ab_cc(self, cct: float) -> np.ndarray:
        cc = self._mix(self.camera_calibrations, cct) if self.camera_calibrations else np.eye(3)
        return np.diag(np.asarray(self.analog_balance, dtype=np.float64)[:3]) @ cc

    def xyz_to_camera(self, cct: float) -> np.ndarray:
        """``AB · CC(T) · CM(T)``: XYZ → raw camera RGB at temperature ``cct`` (K)."""
        return self._ab_cc(cct) @ self._mix(self.colour_matrices, cct)

    # -- white -----------------------------------------------------------------------------------
    def neutral_to_xy(self, neutral: np.ndarray, iterations: int = 50) -> np.ndarray:
        """Scene-white chromaticity of a camera neutral, by the DNG fixed-point iteration."""
        n = np.asarray(neutral, dtype=np.float64)[:3]
        xy = D50_XY.copy()
        for _ in range(iterations):
            xyz = np.linalg.solve(self.xyz_to_camera(xy_to_cct(xy)), n)
            new = xyz[:2] / max(xyz.sum(), 1e-12)
            if not np.all(np.isfinite(new)):
                break
            if np.abs(new - xy).max() < 1e-7:
                return new
            xy = new
        return xy

    def xy_to_neutral(self, xy: np.ndarray) -> np.ndarray:
        """Camera neutral (G = 1) for a scene white of chromaticity ``xy`` (AsShotWhiteXY)."""
        n = self.xyz_to_camera(xy_to_cct(xy)) @ xy_to_xyz(xy)
        return n / n[1]

    def neutral_for_kelvin(self, kelvin: float) -> np.ndarray:
        """Camera neutral for a Planckian illuminant of ``kelvin``."""
        return self.xy_to_neutral(cct_to_xy(kelvin))

    def camera_to_xyz_d50(self, neutral: np.ndarray, transform: str = "Bradford") -> np.ndarray:
        """``(3, 3)``: white-balanced camera RGB → XYZ (D50), white (1,1,1) → D50 with Y = 1.

        Uses ForwardMatrix when present (DNG 1.6 §6.3), otherwise the inverted colour matrix
        followed by a chromatic adaptation from the scene white to D50.
        """
        n = np.asarray(neutral, dtype=np.float64)[:3]
        xy = self.neutral_to_xy(n)
        cct = xy_to_cct(xy)
        if self.forward_matrices:
            ab_cc = self._ab_cc(cct)
            ref = np.linalg.solve(ab_cc, n)
            m = self._mix(self.forward_matrices, cct) @ np.diag(1.0 / ref) @ np.linalg.inv(ab_cc) @ np.diag(n)
        else:
            m = chromatic_adaptation(xy, D50_XY, transform) @ np.linalg.inv(self.xyz_to_camera(cct)) @ np.diag(n)
        white = m @ np.ones(3)
        return m / white[1]
