"""Colour calibration from a ColorChecker capture, through colour-science.

Methods (:data:`CCM_METHODS`): ``cheung2004`` (3x3 linear, Cheung et al. 2004, "A comparative
study of the characterisation of colour cameras by means of neural networks and polynomial
transforms") and ``finlayson2015`` (root-polynomial degree 2, Finlayson, Mackiewicz & Hurlbert
2015, "Color correction using root-polynomial regression": exposure-invariant). The fit maps
white-balanced camera RGB of the 24 patches to their CIE XYZ; accuracy is CIE ΔE2000 per patch
(CIELAB under the scene white), in-sample and leave-one-out.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rawfield import _lazy
from rawfield.errors import CalibrationError, InvalidInputError, unknown_method
from rawfield.metrics import delta_e2000

CCM_METHODS = {"cheung2004": ("Cheung 2004", {"terms": 3}),
               "finlayson2015": ("Finlayson 2015", {"degree": 2, "root_polynomial_expansion": True})}


def _expand(rgb: np.ndarray, method: str) -> np.ndarray:
    colour = _lazy.colour()
    name, kw = CCM_METHODS[method]
    return np.asarray(colour.characterisation.polynomial_expansion(rgb, name, **kw))


def fit_ccm(camera_rgb: np.ndarray, target_xyz: np.ndarray, method: str = "cheung2004") -> np.ndarray:
    """Matrix ``(3, K)`` of the method (K = 3 for Cheung 3x3, 6 for root-polynomial degree 2)."""
    if method not in CCM_METHODS:
        raise unknown_method("colour-correction method", method, list(CCM_METHODS))
    rgb, xyz = np.asarray(camera_rgb, np.float64), np.asarray(target_xyz, np.float64)
    if rgb.shape != xyz.shape or rgb.ndim != 2 or rgb.shape[1] != 3 or rgb.shape[0] < 4:
        raise CalibrationError(f"need matching (N, 3) patch arrays with N >= 4, got {rgb.shape} and {xyz.shape}")
    if not (np.all(np.isfinite(rgb)) and np.all(np.isfinite(xyz))):
        raise CalibrationError("patch values hold NaN or inf")
    name, kw = CCM_METHODS[method]
    return np.asarray(_lazy.colour().characterisation.matrix_colour_correction(rgb, xyz, name, **kw))


def apply_ccm(camera_rgb: np.ndarray, matrix: np.ndarray, method: str = "cheung2004") -> np.ndarray:
    """XYZ ``(..., 3)`` of camera RGB through a fitted matrix."""
    return _expand(np.asarray(camera_rgb, np.float64), method) @ np.asarray(matrix).T


@dataclass
class CCMReport:
    method: str
    matrix: np.ndarray
    delta_e: np.ndarray
    delta_e_loo: np.ndarray

    def to_json(self) -> dict:
        return {"method": self.method, "matrix": self.matrix.tolist(), "delta_e2000": self.delta_e.round(4).tolist(),
                "mean_delta_e2000": float(self.delta_e.mean()), "max_delta_e2000": float(self.delta_e.max()),
                "loo_mean_delta_e2000": float(self.delta_e_loo.mean()),
                "loo_max_delta_e2000": float(self.delta_e_loo.max())}


def calibrate_ccm(camera_rgb: np.ndarray, target_xyz: np.ndarray, white_xyz: np.ndarray,
                  method: str = "cheung2004") -> CCMReport:
    """Fit on all patches, with ΔE2000 in-sample and leave-one-out (each patch predicted by a fit
    on the other patches)."""
    rgb, xyz = np.asarray(camera_rgb, np.float64), np.asarray(target_xyz, np.float64)
    m = fit_ccm(rgb, xyz, method)
    de = delta_e2000(apply_ccm(rgb, m, method), xyz, white_xyz)
    loo = np.empty(len(rgb))
    for i in range(len(rgb)):
        keep = np.arange(len(rgb)) != i
        mi = fit_ccm(rgb[keep], xyz[keep], method)
        loo[i] = delta_e2000(apply_ccm(rgb[i : i + 1], mi, method), xyz[i : i + 1], white_xyz)[0]
    return CCMReport(method, m, de, loo)


# -- references and synthetic captures ---------------------------------------------------------
def colorchecker_xyz(illuminant_xy: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(24, 3)`` XYZ of the ColorChecker (colour-science "After November 2014", D50), adapted
    (Bradford) to ``illuminant_xy`` when given, and that white's XYZ (Y = 1)."""
    colour = _lazy.colour()
    cc = colour.CCS_COLOURCHECKERS["ColorChecker24 - After November 2014"]
    xyz = colour.xyY_to_XYZ(np.array(list(cc.data.values())))
    src = np.asarray(cc.illuminant)
    dst = src if illuminant_xy is None else np.asarray(illuminant_xy)
    if illuminant_xy is not None:
        xyz = colour.chromatic_adaptation(xyz, colour.xy_to_XYZ(src), colour.xy_to_XYZ(dst), method="Von Kries",
                                          transform="Bradford")
    return xyz, colour.xy_to_XYZ(dst)


def load_rawtoaces_camera(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Wavelengths ``(K,)`` nm and sensitivities ``(K, 3)`` from a rawtoaces camera JSON."""
    d = json.loads(Path(path).read_text())["spectral_data"]["data"]["main"]
    wl = np.array(sorted(float(k) for k in d))
    return wl, np.array([d[f"{w:g}"] if f"{w:g}" in d else d[str(int(w))] for w in wl], dtype=np.float64)


def load_reflectances_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Wavelengths ``(K,)`` and reflectances ``(K, 24)`` from the ColorChecker CSV."""
    a = np.genfromtxt(path, delimiter=",", skip_header=1)
    return a[:, 0], a[:, 1:]


def spectral_capture(camera_wl: np.ndarray, sensitivities: np.ndarray, refl_wl: np.ndarray,
                     reflectances: np.ndarray, illuminant: str = "D65") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Synthetic ColorChecker capture: camera RGB ``Σ S(λ) R(λ) E(λ)`` white-balanced by the
    perfect white, and reference XYZ ``Σ x̄ R E / Σ ȳ E`` (CIE 1931 2°), both on the camera's
    wavelengths (reflectances interpolated). Returns (camera_rgb (24, 3), xyz (24, 3), white_xyz)."""
    colour = _lazy.colour()
    wl = camera_wl
    refl = np.stack([np.interp(wl, refl_wl, reflectances[:, i]) for i in range(reflectances.shape[1])], 1)
    ill = colour.SDS_ILLUMINANTS[illuminant]
    e = np.interp(wl, ill.wavelengths, ill.values)
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    cmf = np.stack([np.interp(wl, cmfs.wavelengths, cmfs.values[:, k]) for k in range(3)], 1)
    rgb = (refl * e[:, None]).T @ sensitivities
    white_rgb = e @ sensitivities
    norm = e @ cmf[:, 1]
    xyz = (refl * e[:, None]).T @ cmf / norm
    return rgb / white_rgb, xyz, (e @ cmf) / norm


def grid_patches(corners: list[tuple[float, float]], rows: int = 4, cols: int = 6) -> np.ndarray:
    """Patch centres ``(rows·cols, 2)`` (x, y) bilinearly interpolated from the centres of the four
    corner patches: top-left, top-right, bottom-left, bottom-right (row-major order out)."""
    tl, tr, bl, br = (np.asarray(c, np.float64) for c in corners)
    out = []
    for r in range(rows):
        v = r / (rows - 1)
        left, right = tl + (bl - tl) * v, tr + (br - tr) * v
        for c in range(cols):
            out.append(left + (right - left) * (c / (cols - 1)))
    return np.array(out)


def patch_means(rgb: np.ndarray, centres: np.ndarray, half: int = 10) -> np.ndarray:
    """Mean ``(N, 3)`` of ``(2·half)²`` boxes of a linear ``(H, W, 3)`` image at (x, y) centres."""
    out = []
    h, w = rgb.shape[:2]
    for x, y in np.round(centres).astype(int):
        if not (half <= x < w - half and half <= y < h - half):
            raise CalibrationError(f"patch centre ({x}, {y}) is outside the image {w}x{h}")
        out.append(rgb[y - half : y + half, x - half : x + half].reshape(-1, 3).mean(0))
    return np.array(out)


def camera_rgb_of_raw(raw, centres: np.ndarray, white_patch: int = 18, half: int = 10) -> np.ndarray:
    """White-balanced camera RGB ``(24, 3)`` of the patches of a ColorChecker raw: levels, white
    balance measured on ``white_patch`` (index 18 = the white patch), bilinear demosaic, no matrix."""
    import torch

    from rawfield.isp import apply_white_balance, demosaic

    x = raw.normalised()
    rgb = demosaic(x, raw.cfa, "bilinear") if raw.cfa else x
    img = rgb.permute(1, 2, 0).numpy()
    white = patch_means(img, centres[white_patch : white_patch + 1], half)[0]
    if np.any(white <= 0):
        raise CalibrationError("the white patch has no signal", path=raw.path, hint="check the patch positions")
    gains = white[1] / white
    img = apply_white_balance(torch.from_numpy(img).permute(2, 0, 1), gains).permute(1, 2, 0).numpy()
    return patch_means(img, centres, half)


def detect_patches(raw, working_width: int = 1440) -> np.ndarray:
    """Find the 24-patch ColorChecker in a raw capture and return its patch centres ``(24, 2)``
    (x, y), row-major from dark skin. Detection by colour-checker-detection's segmentation method
    on a quick grey-world develop; the chart's orientation (which corner is dark skin) is chosen
    so that the bottom row is the neutral ramp, white to black."""
    try:
        import colour_checker_detection as ccd
    except ImportError:
        raise CalibrationError("automatic patch detection needs colour-checker-detection",
                               hint="pip install colour-checker-detection, or give --patches/--grid") from None

    from rawfield.isp import develop

    lin = develop(raw, encoding="linear", bits=32, wb="grey-world", clip_highlights=True)
    disp = np.clip(lin / max(np.percentile(lin, 99), 1e-6), 0, 1) ** (1 / 2.2)
    found = ccd.detect_colour_checkers_segmentation(disp.astype(np.float32), additional_data=True)
    if not found:
        raise CalibrationError("no ColorChecker found", path=raw.path, hint="give --patches FILE or --grid")
    quad = np.asarray(found[0].quadrilateral, dtype=np.float64) * (lin.shape[1] / working_width)
    best, best_score = None, -np.inf
    for shift in range(4):
        for flip in (False, True):
            q = np.roll(quad[::-1] if flip else quad, shift, axis=0)  # q[0..3] = tl, tr, br, bl
            tl, tr, br, bl = q
            if np.linalg.norm(tr - tl) < np.linalg.norm(bl - tl):
                continue  # landscape: 6 columns along the long side
            centres = []
            for r in range(4):
                v = (r + 0.5) / 4
                left, right = tl + (bl - tl) * v, tr + (br - tr) * v
                for c in range(6):
                    centres.append(left + (right - left) * ((c + 0.5) / 6))
            centres = np.array(centres)
            half = max(2, int(0.25 * np.linalg.norm(tr - tl) / 6))
            try:
                means = patch_means(lin, centres, half)
            except CalibrationError:
                continue
            grey = means[18:24].mean(1)
            chroma = np.abs(means[18:24] / np.maximum(means[18:24].mean(1, keepdims=True), 1e-9) - 1).mean()
            score = float(np.sum(np.diff(grey) < 0)) - 5 * chroma + float(grey[0] > grey[-1])
            if score > best_score:
                best, best_score = centres, score
    if best is None:
        raise CalibrationError("the detected chart is not a 6x4 ColorChecker", path=raw.path)
    return best


def parse_grid(grid: str) -> list[tuple[float, float]]:
    """``'x,y;x,y;x,y;x,y'`` (the centres of the 4 corner patches) → four ``(x, y)`` pairs."""
    try:
        corners = [tuple(float(v) for v in c.split(",")) for c in grid.split(";")]
    except ValueError:
        corners = []
    if len(corners) != 4 or any(len(c) != 2 for c in corners):
        raise InvalidInputError(f"bad --grid {grid!r}", hint="four 'x,y' pairs separated by ';'")
    return corners


def calibrate_raw(raw_file: str | Path, *, patches: str | Path | None = None, grid: str | None = None,
                  detect: bool = False, method: str = "cheung2004", profile: str | Path | None = None) -> dict:
    """Fit a colour-correction matrix from a raw capture of a ColorChecker 24.

    The patches are located by exactly one of ``patches`` (a JSON list of 24 ``[x, y]`` centres,
    row-major), ``grid`` (:func:`parse_grid`, the others interpolated) or ``detect``
    (:func:`detect_patches`). With ``profile`` the matrix is written into that profile
    (:func:`rawfield.calibration.profile.add_ccm`). Returns the :meth:`CCMReport.to_json` report
    with ``file`` added."""
    from rawfield.capture import read_raw

    if sum([patches is not None, grid is not None, detect]) != 1:
        raise InvalidInputError("give exactly one of --patches FILE, --grid 'x,y;x,y;x,y;x,y' or --detect")
    raw = read_raw(raw_file)
    if detect:
        centres = detect_patches(raw)
    elif patches is not None:
        try:
            centres = np.asarray(json.loads(Path(patches).read_text()), dtype=float)
        except (OSError, ValueError) as exc:
            raise InvalidInputError(f"cannot read the patch centres ({exc})", path=patches,
                                    hint="a JSON list of 24 [x, y] pairs") from None
    else:
        centres = grid_patches(parse_grid(grid))
    if centres.shape != (24, 2):
        raise InvalidInputError(f"need 24 patch centres, got {centres.shape}", path=patches)
    xyz, white = colorchecker_xyz()
    report = calibrate_ccm(camera_rgb_of_raw(raw, centres), xyz, white, method).to_json()
    if profile is not None:
        from rawfield.calibration.profile import add_ccm

        md = raw.metadata
        add_ccm(profile, method, report["matrix"], " ".join(filter(None, [md.make, md.model])) or "unknown")
    return {"file": str(raw_file), **report}

