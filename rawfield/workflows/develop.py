"""The develop workflow: settings from preset + TOML + options + profile (:func:`develop_config`), and
batch development of raw files: inputs → ``OUTDIR/<stem>.<ext>`` + ``<stem>.json`` sidecars, in
threads or on a Dask cluster.

Safe by construction: outputs are written atomically (temporary file, then rename), an existing
output is skipped unless ``overwrite=True``, inputs are only read, and a bad file is reported
without stopping the batch.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rawfield._fs import atomic_path
from rawfield.capture.burst import RAW_EXTENSIONS, collect_inputs  # noqa: F401 (re-exported)
from rawfield.errors import InvalidInputError, RawfieldError
from rawfield.imageio import FORMATS, write_image
from rawfield.isp.config import PipelineConfig, get_preset
from rawfield.isp.process import develop, resolve


def develop_config(preset: str = "default", *, config: str | Path | None = None, profile: str | Path | None = None,
                   **settings: Any) -> PipelineConfig:
    """The settings of a develop: ``preset``, then the TOML file ``config``, then the ``settings``
    that are not None (``view`` brings its ``display``), then from the camera ``profile`` its
    calibrated colour matrix and its noise (for ``denoise``). Unknown names and values raise
    :class:`~rawfield.errors.ConfigError`."""
    cfg = PipelineConfig.from_toml(config, preset) if config else get_preset(preset)
    overrides = {k: v for k, v in settings.items() if v is not None}
    if overrides.get("view") is None:
        overrides.pop("display", None)
    if profile is not None:
        from rawfield.calibration.profile import load_profile, profile_ccm

        prof = load_profile(profile)
        if "ccm" in prof or not any("noise" in p for p in prof.get("profiles", [])):
            overrides["ccm"] = profile_ccm(profile)
        if any("noise" in p for p in prof.get("profiles", [])):
            overrides["noise_profile"] = str(profile)
    return cfg.replace(**overrides)


def config_for_format(config: PipelineConfig, fmt: str) -> PipelineConfig:
    """Adapt the output depth/encoding to the file format: EXR is scene-linear float, TIFF 16-bit,
    PNG keeps 8 or 16 bits, JPEG is 8-bit."""
    if fmt not in FORMATS:
        raise InvalidInputError(f"unknown format {fmt!r}", hint=f"use one of: {', '.join(FORMATS)}")
    if fmt == "exr":
        return config.replace(encoding="linear", bits=32, clip_highlights=False, view=None, tonemap="none")
    if fmt == "tiff":
        return config.replace(bits=16)
    if fmt == "jpg" or config.bits == 32:
        return config.replace(bits=8)
    return config


def _chromaticities(space: str) -> list[float] | None:
    from rawfield.isp.colorimetry import PRIMARIES
    from rawfield.isp.colour import WORKING_SPACES

    name = WORKING_SPACES.get(space)
    if name is None:
        return None
    return [float(v) for xy in PRIMARIES[name] for v in xy]


@dataclass
class FileResult:
    """Outcome of one input: ``status`` is ``done``, ``skipped`` or ``failed``."""

    path: Path
    status: str
    output: Path | None = None
    seconds: float = 0.0
    error: str | None = None


def develop_file(path: Path, outdir: Path, config: PipelineConfig, fmt: str = "png", *,
                 overwrite: bool = False, quality: int = 95, half: bool = False, jit: bool | None = None) -> FileResult:
    """Develop one raw file to ``outdir/<stem>.<ext>`` plus a JSON sidecar (see module doc). ``jit``: as
    :func:`rawfield.isp.process.develop` (None: numpy for a lone small frame, numba otherwise)."""
    from rawfield import __version__
    from rawfield.capture import read_raw
    cfg = config_for_format(config, fmt)
    out = outdir / f"{path.stem}{FORMATS[fmt]}"
    sidecar = out.with_suffix(".json")
    if out.exists() and not overwrite:
        return FileResult(path, "skipped", out)
    t0 = time.perf_counter()
    try:
        raw = read_raw(path)
        params = resolve(raw, cfg)
        noise = None
        if cfg.denoise != "none":
            from rawfield.calibration.noise import frame_noise

            noise = frame_noise(raw, cfg.noise_profile)
        pixels = develop(raw, cfg, params=params, noise=noise, jit=jit)
        md = raw.metadata
        attrs: dict[str, Any] = {
            "Make": md.make, "Model": md.model, "ExposureTime": md.exposure_time,
            "FNumber": md.f_number, "Exif:PhotographicSensitivity": int(md.iso) if md.iso else None,
            "Exif:FocalLength": md.focal_length, "Software": f"rawfield {__version__}",
            "rawfield:wb_gains": [float(v) for v in params.wb_gains],
            "rawfield:colorspace": (f"{cfg.space} linear" if cfg.encoding == "linear" and cfg.view is None
                                    else f"{cfg.space} {cfg.view or cfg.encoding}"),
        }
        if fmt == "exr":
            attrs["chromaticities"] = _chromaticities(cfg.space)
        else:
            srgb = cfg.encoding == "srgb" and cfg.space == "srgb"
            attrs["oiio:ColorSpace"] = "srgb_rec709_display" if srgb else None
        write_image(out, pixels, attributes=attrs, quality=quality, half=half)
        record = {
            "rawfield_version": __version__, "input": str(path), "output": out.name, "format": fmt,
            "half": half if fmt == "exr" else None,
            "settings": cfg.to_dict(), "resolved": {"wb_gains": params.wb_gains.tolist(),
                                                    "camera_to_working": params.matrix.tolist(), "ev": params.ev,
                                                    "colour_managed": params.colour_managed, "notes": params.notes},
            "metadata": md.to_dict(),
        }
        with atomic_path(sidecar, ".json") as tmp:
            Path(tmp).write_text(json.dumps(record, indent=2, default=str))
    except RawfieldError as exc:
        return FileResult(path, "failed", None, time.perf_counter() - t0, str(exc))
    return FileResult(path, "done", out, time.perf_counter() - t0)


def develop_batch(files: list[Path], outdir: Path, config: PipelineConfig, fmt: str = "png", *,
                  overwrite: bool = False, quality: int = 95, half: bool = False, jobs: int = 1,
                  scheduler: str | None = None,
                  progress: Callable[[FileResult], None] | None = None) -> list[FileResult]:
    """Develop ``files``; never raises for a bad file. Results come back in input order.

    ``jobs`` > 1 runs files in threads (rawpy decoding, torch and the numba kernels release the GIL;
    each job then computes single-threaded, so ``jobs`` = cores keeps them all busy).
    ``scheduler`` (``tcp://host:port``) sends the same work to an existing Dask distributed cluster.
    ``progress`` is called once per finished file (in completion order).
    """
    from rawfield._fs import sweep_temporaries

    sweep_temporaries(outdir)  # what a killed earlier run left half-written
    config_for_format(config, fmt)  # validate once, before any work
    outdir.mkdir(parents=True, exist_ok=True)
    # one file: the kernel picks numpy or numba by its size; more: numba, its start-up paid once
    kw = dict(overwrite=overwrite, quality=quality, half=half, jit=None if len(files) == 1 else True)
    if scheduler:
        return _develop_dask(files, outdir, config, fmt, scheduler, progress, kw)
    if jobs <= 1:
        results = []
        for f in files:
            results.append(develop_file(f, outdir, config, fmt, **kw))
            if progress is not None:
                progress(results[-1])
        return results
    from concurrent.futures import ThreadPoolExecutor, as_completed

    with single_threaded_kernels():
        with ThreadPoolExecutor(jobs, initializer=_one_numba_thread) as ex:
            futures = {ex.submit(develop_file, f, outdir, config, fmt, **kw): i for i, f in enumerate(files)}
            results: list[FileResult | None] = [None] * len(files)
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                if progress is not None:
                    progress(fut.result())
    return [r for r in results if r is not None]


def _one_numba_thread() -> None:
    import numba

    numba.set_num_threads(1)  # thread-local in numba: set in each worker


class single_threaded_kernels:
    """Context: torch computes single-threaded while files run in parallel threads (the fused
    path does not load torch: then there is nothing to set)."""

    def __enter__(self) -> None:
        import sys

        self._torch = None
        if "torch" in sys.modules:
            torch = sys.modules["torch"]
            self._torch = torch.get_num_threads()
            torch.set_num_threads(1)

    def __exit__(self, *exc) -> None:
        if self._torch is not None:
            import torch

            torch.set_num_threads(self._torch)


def _develop_dask(files, outdir, config, fmt, scheduler, progress, kw) -> list[FileResult]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise InvalidInputError("--scheduler needs Dask distributed",
                                hint="pip install 'rawfield[cluster]'") from None
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InvalidInputError(f"cannot reach the Dask scheduler {scheduler}: {exc}",
                                hint="check the address (tcp://HOST:PORT) and that the cluster is up") from None
    with client:
        futures = client.map(develop_file, files, outdir=outdir, config=config, fmt=fmt, pure=False, **kw)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[FileResult | None] = [None] * len(files)
        for fut in as_completed(futures):
            results[index[fut.key]] = fut.result()
            if progress is not None:
                progress(fut.result())
    return [r for r in results if r is not None]
