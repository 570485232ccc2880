"""The simulate workflow (``rawfield simulate``): an image or a multi-view scene → a DNG burst with
the sensor's noise (the default :class:`~rawfield.sim.sensor.Sensor`, or a calibrated profile's)."""

from __future__ import annotations

from pathlib import Path


def simulate(source: str | Path, output: str | Path, *, frames: int = 8, shutter: float | str = "auto",
             iso: float = 100.0, seed: int = 0, cfa: str = "RGGB", profile: str | Path | None = None,
             max_size: int | None = None, background: float = 1.0, shake: float = 0.0,
             moving: bool = False, clean: bool = False, downsample: int = 1) -> dict:
    """Write DNGs of ``source`` into ``output``: ``frames`` noisy frames of an image, or one frame per
    view of a scene folder (the first ``frames`` views; 0 = all). The scene's linear 1.0 reaches
    the white level at 1/100 s and ISO 100; ``shutter="auto"`` keeps that exposure at any ISO (1/100 ×
    100/ISO s, as a camera's meter would: a higher ISO means less light and more noise, not a brighter
    frame). Returns a record: camera, noise at the ISO, the
    effects that ran (:func:`rawfield.sim.sensor.plan`), shutter and files. ``shake`` (px) moves
    the frames of an image like a handheld burst (recorded as ``motion``); ``moving`` adds a square
    that moves on its own (a ghosting test for ``rawfield merge``); ``clean`` also writes each frame's
    noise-free capture into ``output/clean/`` (the truth to score a merge against); ``downsample`` k moves
    each frame at full size, then area-downsamples it k× before the mosaic, and writes the full-size linear
    camera-RGB truth to ``output/truth/`` (:func:`rawfield.sim.sources.simulate_burst`; a super-resolution
    test burst)."""
    from rawfield.calibration.profile import load_profile, noise_entry, noise_model
    from rawfield.errors import InvalidInputError
    from rawfield.sim.sensor import CaptureSettings, Scene, Sensor, noise_at_iso, plan
    from rawfield.sim.sources import handheld_motion, load_scene, simulate_burst

    if int(downsample) != downsample or downsample < 1:
        raise InvalidInputError(f"--downsample {downsample}", hint="use 1 (off) or a whole factor such as 2")
    views = load_scene(source, frames=None if frames == 0 else frames, background=background, max_size=max_size)
    if profile is None:
        sensor = Sensor(cfa=cfa)
    else:  # a measured profile: its noise at ISO 100, scaled like the profile's own entries (read ∝ gain²)
        sensor = Sensor(cfa=cfa, noise=noise_model(load_profile(profile), 100.0), read_post_gain=0.0)
    if shutter == "auto":
        shutter = CaptureSettings().reference_shutter * sensor.base_iso / iso
    settings = CaptureSettings(shutter=shutter, iso=iso, seed=seed)  # shutter: seconds or "1/60"
    motion = handheld_motion(max(frames, 1), shake, seed) if shake > 0 and len(views) == 1 else None
    step = max(2.0 * shake, 3.0) if moving else 0.0
    paths = simulate_burst(views, output, sensor, settings, frames=max(frames, 1), motion=motion, moving_step=step,
                           clean=clean, downsample=downsample)
    return {"camera": f"{sensor.make} {sensor.model}",
            "profiles": [noise_entry(noise_at_iso(sensor, settings), iso, len(paths))],
            "plan": plan(Scene(views[0].radiance), sensor, settings), "shutter": settings.shutter,
            "files": [str(p) for p in paths],
            "clean": [str(p.parent / "clean" / p.name) for p in paths] if clean else None,
            "truth": [str(p.parent / "truth" / f"{p.stem}.exr") for p in paths] if downsample > 1 else None,
            "motion": motion, "moving_square_px_per_frame": step or None}
