"""Shared fixtures: the real data in ../shared/data (skipped with a reason when absent) and
synthetic DNGs written by the project itself."""

from __future__ import annotations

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
