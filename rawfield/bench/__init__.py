"""The benchmark suite behind ``rawfield bench`` (and ``python -m benchmarks``): one run, one JSON,
one markdown report with PNG plots, every number measured in that run.

Sections (:data:`SECTIONS`): ``demosaic`` (Kodak24 CPSNR against ms/MP, ours and the anchors:
colour-demosaicing, OpenCV, LibRaw), ``develop`` (throughput against rawpy, ``--jobs`` scaling),
``radiance`` (PSNR against training seconds per field and sampler, render time, refocus against
lens samples), ``shutter`` (RawNeRF's shutter-speed table), ``fourier`` (Fourier features against
σ), ``calibration`` (noise error against frames, CCM ΔE2000 against method), ``merge`` (burst
align-and-merge PSNR against the single frame and the plain mean, ms/MP/frame), ``surface`` (the SDF
field with and without depth cues against the density field: mesh Chamfer and PSNR against steps). ``quick`` runs every
section at tiny sizes (minutes, in CI); full mode is the real measurement.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from rawfield.bench.report import Section, write_report


def _sections() -> dict[str, Callable[..., Section]]:
    from rawfield.bench.isp import calibration_section, demosaic_section, develop_section
    from rawfield.bench.merge import merge_section
    from rawfield.bench.radiance import fourier_section, radiance_section
    from rawfield.bench.shutter import shutter_section
    from rawfield.bench.surface import surface_section

    return {"demosaic": demosaic_section, "develop": develop_section, "radiance": radiance_section,
            "shutter": shutter_section, "fourier": fourier_section, "calibration": calibration_section,
            "merge": merge_section, "surface": surface_section}


SECTIONS = ("demosaic", "develop", "radiance", "shutter", "fourier", "calibration", "merge", "surface")


def run_suite(out: str | Path, *, quick: bool = True, sections: list[str] | None = None, scene: Path | None = None,
              merge: bool = False, shutter: dict | None = None,
              log: Callable[[str], None] | None = None) -> tuple[Path, Path]:
    """Run the chosen sections (default all) into ``out``; returns the JSON and markdown paths.
    ``merge`` keeps the other sections of an existing ``out/bench.json`` (same mode), replacing
    the ones run now; each section states the date of the run that measured it. ``shutter``:
    keyword arguments of the shutter section (``size``, ``steps``, ``views``, ``seeds``)."""
    import importlib.util

    from rawfield.errors import ConfigError, unknown_method

    if importlib.util.find_spec("matplotlib") is None:
        raise ConfigError("the benchmark report draws its plots with matplotlib, which is not installed",
                          hint="pip install 'rawfield[bench]'")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = _sections()
    chosen = sections or list(SECTIONS)
    for s in chosen:
        if s not in table:
            raise unknown_method("benchmark section", s, list(SECTIONS))
    done: list[Section] = []
    mode = "quick" if quick else "full"
    if merge and (out / "bench.json").is_file():
        import json

        old = json.loads((out / "bench.json").read_text())
        if old.get("mode") == mode:
            done = [Section.from_dict(d) for d in old["sections"] if d["name"] not in chosen]
    for s in chosen:
        if log:
            log(f"{s} ({'quick' if quick else 'full'})")
        t = time.perf_counter()
        kw = {"scene": scene} if s in ("radiance", "shutter") else {}
        if s == "shutter":
            kw.update(shutter or {}, log=log)
        if s == "surface":
            kw["log"] = log
        sec = table[s](out, quick, **kw)
        sec.seconds = time.perf_counter() - t
        sec.date = time.strftime("%Y-%m-%d %H:%M")
        from rawfield.bench.report import source_commit

        sec.commit = source_commit()
        done.append(sec)
        done.sort(key=lambda x: SECTIONS.index(x.name))
        write_report(out, done, mode=mode)  # a partial report survives an interruption
    return write_report(out, done, mode=mode)
