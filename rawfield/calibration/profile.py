"""Camera profiles: what calibration measured, as TOML or JSON, loaded by the simulator and the ISP.

Form (the same as ``rawfield calibrate noise --json`` and ``rawfield simulate --json``)::

    {"camera": "Make Model",
     "profiles": [{"iso": 100, "frames": 16, "noise": {"R": {"shot": 3e-4, "read": 2e-5}, "G": ..., "B": ...}}],
     "ccm": {"method": "Cheung 2004", "matrix": [[...], [...], [...]]}}      # optional

Units: signal normalised to [0, 1] between black and white; ``shot`` is variance per unit
signal, ``read`` a variance.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from rawfield.errors import ConfigError


def load_profile(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        text = path.read_text()
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (OSError, ValueError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"cannot read profile: {exc}", path=path, hint="a .toml or .json camera profile") from None
    if not isinstance(data.get("profiles", []), list):
        raise ConfigError("'profiles' must be a list", path=path)
    return data


def save_profile(path: str | Path, profile: dict[str, Any]) -> Path:
    path = Path(path)
    if path.suffix.lower() == ".toml":
        path.write_text(_to_toml(profile))
    else:
        path.write_text(json.dumps(profile, indent=2))
    return path


def _to_toml(d: dict[str, Any]) -> str:
    lines = []
    for k, v in d.items():
        if not isinstance(v, dict | list):
            lines.append(f"{k} = {json.dumps(v)}")
    for p in d.get("profiles", []):
        lines.append("\n[[profiles]]")
        lines.append(f"iso = {json.dumps(p.get('iso'))}" if p.get("iso") is not None else "")
        lines.append(f"frames = {int(p.get('frames', 0))}")
        for ch, vals in p["noise"].items():
            lines.append(f"noise.{ch} = {{ shot = {vals['shot']:.9g}, read = {vals['read']:.9g} }}")
    if "ccm" in d:
        lines.append("\n[ccm]")
        lines.append(f"method = {json.dumps(d['ccm']['method'])}")
        lines.append(f"matrix = {json.dumps(np.asarray(d['ccm']['matrix']).tolist())}")
    return "\n".join(line for line in lines if line) + "\n"


def noise_model(profile: dict[str, Any], iso: float | None = None):
    """NoiseModel at ``iso`` from the profile entry of the nearest ISO (shot ∝ gain, read ∝ gain²)."""
    from rawfield.isp.noise import NoiseModel

    entries = [p for p in profile.get("profiles", []) if "noise" in p]
    if not entries:
        raise ConfigError("the profile has no noise entries", hint="run rawfield calibrate noise")
    if iso is None:
        entry = entries[0]
    else:
        entry = min(entries, key=lambda p: abs(np.log((p.get("iso") or iso) / iso)))
    n = entry["noise"]
    model = NoiseModel(shot=[n[c]["shot"] for c in "RGB"], read=[n[c]["read"] for c in "RGB"])
    if iso is not None and entry.get("iso"):
        model = model.scaled(iso / float(entry["iso"]))
    return model


def noise_entry(model, iso: float | None, frames: int = 0) -> dict[str, Any]:
    """The profile entry of a NoiseModel."""
    return {"iso": iso, "frames": frames,
            "noise": {c: {"shot": float(model.shot[i]), "read": float(model.read[i])} for i, c in enumerate("RGB")}}


def profile_ccm(path: str | Path) -> tuple[tuple[float, ...], ...]:
    """The calibrated 3x3 (``cheung2004``) colour matrix of a profile, for ``develop --profile``.

    Raises:
        ConfigError: the profile holds no 3x3 matrix (naming the command that writes one).
    """
    from rawfield.errors import ConfigError

    ccm = load_profile(path).get("ccm")
    if ccm is None or ccm.get("method") != "cheung2004":
        raise ConfigError("the profile has no 3x3 (cheung2004) ccm", path=path,
                          hint="rawfield calibrate color RAW --method cheung2004 -o PROFILE")
    return ccm["matrix"]


def add_ccm(path: str | Path, method: str, matrix, camera: str) -> Path:
    """Write (or extend) the profile at ``path`` with a fitted colour matrix; keeps its noise entries."""
    path = Path(path)
    prof = load_profile(path) if path.exists() else {"profiles": []}
    prof.setdefault("camera", camera)
    prof["ccm"] = {"method": method, "matrix": [[float(v) for v in row] for row in matrix]}
    return save_profile(path, prof)

