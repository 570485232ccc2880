"""Everything that fabricates data: the sensor capture model (:mod:`.sensor`: :class:`Sensor`,
:func:`plan` → only the effects a scene needs, :func:`simulate_capture`, :func:`write_capture`),
charts (:mod:`.charts`), analytic scenes with exact renders (:mod:`.scenes`) and the image / scene
sources of ``rawfield simulate`` (:mod:`.sources`).

``sim`` uses ``isp``, ``capture`` and the cameras of ``radiance``; the library packages never import it.
"""

from rawfield.sim.sensor import (
    DEFAULT_XYZ_TO_CAMERA,
    EFFECTS,
    Capture,
    CaptureSettings,
    Scene,
    Sensor,
    noise_at_iso,
    plan,
    simulate_capture,
    write_capture,
)

__all__ = ["DEFAULT_XYZ_TO_CAMERA", "EFFECTS", "Capture", "CaptureSettings", "Scene", "Sensor", "noise_at_iso", "plan",
           "simulate_capture", "write_capture"]
