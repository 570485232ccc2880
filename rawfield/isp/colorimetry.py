"""The colorimetry the develop path needs, hand-written so that developing a file never imports
colour-science (about a second of start-up, and OpenImageIO with it). colour-science is the oracle
in ``tests/isp/test_colorimetry.py`` for every function here.

- :func:`xy_to_cct`: correlated colour temperature, Robertson 1968 (isotemperature lines in CIE 1960
  UCS, the table of Wyszecki & Stiles 1982);
- :func:`cct_to_xy`: the Planckian locus, Kang et al. 2002 (cubic splines, 1667–25000 K);
- :func:`adaptation_matrix`: von Kries-type chromatic adaptation in XYZ with the Bradford (Lam 1985),
  CAT02 (CIECAM02), CAT16 (Li et al. 2017) or von Kries (Hunt–Pointer–Estevez) cone spaces;
- :func:`rgb_to_xyz_matrix`: the normalised primary matrix of an RGB space (SMPTE RP 177-1993) from
  :data:`PRIMARIES` (sRGB/BT.709, BT.2020, Display P3, ACEScg).

Chromaticities are ``(x, y)`` float64 arrays; XYZ has Y = 1 for whites; matrices are ``(3, 3)``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from rawfield.errors import unknown_method

# (reciprocal megakelvin, u, v, slope) of the 31 isotemperature lines, Wyszecki & Stiles 1982 table 1(3.11)
# (u at 325 MK⁻¹ is 0.24792; the DNG SDK's 0.24702 is a typo).
_ROBERTSON = np.array([
    (0, 0.18006, 0.26352, -0.24341), (10, 0.18066, 0.26589, -0.25479), (20, 0.18133, 0.26846, -0.26876),
    (30, 0.18208, 0.27119, -0.28539), (40, 0.18293, 0.27407, -0.30470), (50, 0.18388, 0.27709, -0.32675),
    (60, 0.18494, 0.28021, -0.35156), (70, 0.18611, 0.28342, -0.37915), (80, 0.18740, 0.28668, -0.40955),
    (90, 0.18880, 0.28997, -0.44278), (100, 0.19032, 0.29326, -0.47888), (125, 0.19462, 0.30141, -0.58204),
    (150, 0.19962, 0.30921, -0.70471), (175, 0.20525, 0.31647, -0.84901), (200, 0.21142, 0.32312, -1.0182),
    (225, 0.21807, 0.32909, -1.2168), (250, 0.22511, 0.33439, -1.4512), (275, 0.23247, 0.33904, -1.7298),
    (300, 0.24010, 0.34308, -2.0637), (325, 0.24792, 0.34655, -2.4681), (350, 0.25591, 0.34951, -2.9641),
    (375, 0.26400, 0.35200, -3.5814), (400, 0.27218, 0.35407, -4.3633), (425, 0.28039, 0.35577, -5.3762),
    (450, 0.28863, 0.35714, -6.7262), (475, 0.29685, 0.35823, -8.5955), (500, 0.30505, 0.35907, -11.324),
    (525, 0.31320, 0.35968, -15.628), (550, 0.32129, 0.36011, -23.325), (575, 0.32931, 0.36038, -40.770),
    (600, 0.33724, 0.36051, -116.45),
])

CONE_SPACES: dict[str, np.ndarray] = {
    "Bradford": np.array([[0.8951, 0.2664, -0.1614], [-0.7502, 1.7135, 0.0367], [0.0389, -0.0685, 1.0296]]),
    "CAT02": np.array([[0.7328, 0.4296, -0.1624], [-0.7036, 1.6975, 0.0061], [0.0030, 0.0136, 0.9834]]),
    "CAT16": np.array([[0.401288, 0.650173, -0.051461], [-0.250268, 1.204414, 0.045854],
                       [-0.002079, 0.048952, 0.953127]]),
    "Von Kries": np.array([[0.40024, 0.70760, -0.08081], [-0.22630, 1.16532, 0.04570], [0.0, 0.0, 0.91822]]),
}
"""XYZ → cone-response matrices of the chromatic adaptation transforms."""

D65 = (0.3127, 0.3290)
ACES_WHITE = (0.32168, 0.33767)
PRIMARIES: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "sRGB": ((0.64, 0.33), (0.30, 0.60), (0.15, 0.06), D65),
    "ITU-R BT.709": ((0.64, 0.33), (0.30, 0.60), (0.15, 0.06), D65),
    "ITU-R BT.2020": ((0.708, 0.292), (0.170, 0.797), (0.131, 0.046), D65),
    "Display P3": ((0.680, 0.320), (0.265, 0.690), (0.150, 0.060), D65),
    "ACEScg": ((0.713, 0.293), (0.165, 0.830), (0.128, 0.044), ACES_WHITE),
}
"""RGB space → (red, green, blue, white) chromaticities."""

WORKING_SPACES: dict[str, str | None] = {
    "srgb": "sRGB",
    "rec709": "ITU-R BT.709",
    "rec2020": "ITU-R BT.2020",
    "display-p3": "Display P3",
    "acescg": "ACEScg",
    "xyz-d50": None,
}
"""Working/output space names of the ISP → RGB space of :data:`PRIMARIES` (None: XYZ D50 itself)."""
CAT_METHODS: dict[str, str] = {"bradford": "Bradford", "cat16": "CAT16", "cat02": "CAT02", "von-kries": "Von Kries"}
"""Chromatic adaptation names of the ISP → cone space of :data:`CONE_SPACES`."""
D50 = (0.34567, 0.35850)


def xy_to_xyz(xy) -> np.ndarray:
    """Chromaticity ``(x, y)`` → XYZ with Y = 1."""
    x, y = float(xy[0]), float(xy[1])
    return np.array([x / y, 1.0, (1.0 - x - y) / y])


def xy_to_cct(xy) -> float:
    """Correlated colour temperature (K) of chromaticity ``xy`` by Robertson 1968: the signed
    distances of its CIE 1960 ``(u, v)`` to the isotemperature lines change sign between two lines;
    interpolate the reciprocal temperature there. Returns NaN outside the table (below ~1667 K, above
    the line at infinite temperature)."""
    x, y = float(xy[0]), float(xy[1])
    den = -2.0 * x + 12.0 * y + 3.0
    u, v = 4.0 * x / den, 6.0 * y / den
    r, ui, vi, t = _ROBERTSON.T
    d = ((v - vi) - t * (u - ui)) / np.sqrt(1.0 + t * t)
    for i in range(1, len(d)):
        if d[i] == 0.0:
            return 1e6 / r[i] if r[i] > 0 else float("inf")
        if d[i - 1] * d[i] < 0.0:  # crossed between lines i-1 and i
            f = d[i - 1] / (d[i - 1] - d[i])
            mired = r[i - 1] + f * (r[i] - r[i - 1])
            return 1e6 / mired if mired > 0 else float("inf")
    return float("nan")


def cct_to_xy(cct: float) -> np.ndarray:
    """Chromaticity of the Planckian radiator at ``cct`` kelvin, Kang et al. 2002 (valid 1667–25000 K)."""
    t = float(cct)
    if t < 4000.0:
        x = -0.2661239e9 / t**3 - 0.2343589e6 / t**2 + 0.8776956e3 / t + 0.179910
    else:
        x = -3.0258469e9 / t**3 + 2.1070379e6 / t**2 + 0.2226347e3 / t + 0.240390
    if t < 2222.0:
        y = -1.1063814 * x**3 - 1.34811020 * x**2 + 2.18555832 * x - 0.20219683
    elif t < 4000.0:
        y = -0.9549476 * x**3 - 1.37418593 * x**2 + 2.09137015 * x - 0.16748867
    else:
        y = 3.0817580 * x**3 - 5.87338670 * x**2 + 3.75112997 * x - 0.37001483
    return np.array([x, y])


def adaptation_matrix(src_xy, dst_xy, transform: str = "Bradford") -> np.ndarray:
    """``(3, 3)`` von Kries adaptation in XYZ from white ``src_xy`` to ``dst_xy``:
    ``M⁻¹ · diag(M·w_dst / M·w_src) · M`` with ``M`` the cone space of ``transform``."""
    m = CONE_SPACES[transform]
    gain = (m @ xy_to_xyz(dst_xy)) / (m @ xy_to_xyz(src_xy))
    return np.linalg.inv(m) @ np.diag(gain) @ m


# sRGB's matrices as IEC 61966-2-1:1999 publishes them (4 decimals; each is not the other's exact inverse).
_SRGB = (np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]),
         np.array([[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]]))


def rgb_to_xyz_matrix(space: str) -> np.ndarray:
    """``(3, 3)`` linear RGB → XYZ of ``space`` (:data:`PRIMARIES`): the primaries' XYZ scaled so
    that RGB (1, 1, 1) gives the white with Y = 1 (SMPTE RP 177); sRGB's published matrix."""
    if space == "sRGB":
        return _SRGB[0].copy()
    r, g, b, w = PRIMARIES[space]
    p = np.stack([xy_to_xyz(r), xy_to_xyz(g), xy_to_xyz(b)], 1)
    return p * np.linalg.solve(p, xy_to_xyz(w))[None, :]


def xyz_to_rgb_matrix(space: str) -> np.ndarray:
    """``(3, 3)`` XYZ → linear RGB of ``space`` (the inverse of :func:`rgb_to_xyz_matrix`;
    sRGB's published matrix)."""
    return _SRGB[1].copy() if space == "sRGB" else np.linalg.inv(rgb_to_xyz_matrix(space))


def whitepoint(space: str) -> np.ndarray:
    """White chromaticity ``(x, y)`` of an RGB space."""
    return np.array(PRIMARIES[space][3])


@lru_cache(maxsize=64)
def _xyz_d50_to_working(space: str, cat: str) -> tuple[tuple[float, ...], ...]:
    if space not in WORKING_SPACES:
        raise unknown_method("working space", space, list(WORKING_SPACES))
    if cat not in CAT_METHODS:
        raise unknown_method("chromatic adaptation", cat, list(CAT_METHODS))
    name = WORKING_SPACES[space]
    if name is None:
        return tuple(map(tuple, np.eye(3)))
    m = xyz_to_rgb_matrix(name) @ adaptation_matrix(D50, whitepoint(name), CAT_METHODS[cat])
    return tuple(map(tuple, m))


def xyz_d50_to_working_matrix(space: str = "srgb", cat: str = "bradford") -> np.ndarray:
    """``(3, 3)`` float64: XYZ (D50) → linear ``space`` RGB (:data:`WORKING_SPACES`), adapting D50 to
    the space's white with ``cat`` (:data:`CAT_METHODS`)."""
    return np.array(_xyz_d50_to_working(space, cat))


def camera_to_working_matrix(camera_to_xyz_d50: np.ndarray, space: str = "srgb", cat: str = "bradford") -> np.ndarray:
    """``(3, 3)``: white-balanced camera RGB → working space (white (1,1,1) stays (1,1,1) up to the
    space's normalisation)."""
    return xyz_d50_to_working_matrix(space, cat) @ np.asarray(camera_to_xyz_d50, dtype=np.float64)
