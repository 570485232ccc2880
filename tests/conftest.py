"""Shared fixtures: the real data in ../shared/data (skipped with a reason when absent) and
synthetic DNGs written by the project itself."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from rawfield.bench.data import SHARED_DATA as SHARED  # the one definition of ../shared/data

warnings.filterwarnings("ignore", message=".*Matplotlib.*")

ROOT = Path(__file__).resolve().parents[1]


def shared_path(*parts: str) -> Path:
    """Path under ../shared/data, or skip the test with a clear reason."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"needs the shared test data at {p} (not present on this machine)")
    return p


@pytest.fixture
def shared():
    return shared_path


@pytest.fixture(scope="session")
def chart():
    from rawfield.sim.charts import reference_chart

    return reference_chart(120, 180)


@pytest.fixture
def synthetic_dng(tmp_path, chart):
    """A noise-free synthetic DNG of the chart and the chart itself."""
    from rawfield.sim.charts import write_synthetic_dng

    def make(cfa: str = "RGGB", **kw):
        kw.setdefault("read_noise", 0.0)
        kw.setdefault("shot_noise", 0.0)
        return write_synthetic_dng(tmp_path / f"chart_{cfa}.dng", chart, cfa=cfa, **kw)

    return make


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture
def colmap_points_scene(tmp_path):
    """A factory of COLMAP scenes with sparse points: ``make(frames, points (M, 3))`` writes ``frames`` uniform
    grey 48×32 PNGs from cameras 0.2 apart along x (looking down +z) and their model with the points through
    pycolmap; returns the scene folder."""
    from rawfield.capture.poses import Poses, to_colmap
    from rawfield.imageio import write_image

    def make(frames: int, points: np.ndarray) -> Path:
        root = tmp_path / "scene"
        (root / "images").mkdir(parents=True)
        names = [f"{i:03d}" for i in range(frames)]
        for n in names:
            write_image(root / "images" / f"{n}.png", np.full((32, 48, 3), 128, np.uint8))
        c2w = np.stack([np.concatenate([np.eye(3), [[0.2 * i], [0.0], [0.0]]], 1) for i in range(frames)])
        to_colmap(Poses(names, c2w, np.tile([48, 32], (frames, 1)), np.tile([40.0, 40.0, 24.0, 16.0], (frames, 1)),
                        np.zeros((frames, 4)), points), root / "sparse" / "0", [f"{n}.png" for n in names])
        return root

    return make


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False,
                     help="also run the slow tier (long trainings, full Kodak loops, whole bench runs)")


def pytest_configure(config):
    """Under pytest-xdist (``-n 2``) each worker runs torch on one thread: two workers on two cores."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        import torch

        torch.set_num_threads(1)


HEAVY_FIRST = ("tests/bench/test_bench_quick.py", "tests/radiance/test_surfaces.py",
               "tests/radiance/test_surface_cues.py")
"""The slow tier's longest files (module fixtures of minutes): collected first, so that under ``-n 2 --dist loadfile
--no-loadscope-reorder`` the workers start on them and the rest fills in."""


def pytest_collection_modifyitems(config, items):
    """kornia's pattern: ``@pytest.mark.slow`` tests are skipped unless ``--runslow`` is given; the
    heaviest files are put first (:data:`HEAVY_FIRST`)."""
    rank = {f: i for i, f in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda it: rank.get(it.nodeid.split("::")[0], len(rank)))  # stable: the rest keep their order
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="slow tier: run with --runslow (make test-all)")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
