"""The default look of ``rawfield develop`` on the shared raws stays where it is (issue 49's regression check):
the median 8-bit luma of each default develop within ±5% of the look before the change, as
``benchmarks/look_bench.py`` recorded it (``baseline_median_luma`` of
``benchmarks/results/look_bench/look_bench.json``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rawfield.cli import app

ROOT = Path(__file__).resolve().parents[2]
RECORDED = json.loads((ROOT / "benchmarks" / "results" / "look_bench" / "look_bench.json").read_text())
BEFORE = (RECORDED.get("baseline_median_luma") or {"values": RECORDED["shared_raw_median_luma"]})["values"]
"""The medians of the look before issue 49's change (the first recorded run), which the default must keep."""
RAWS = sorted(BEFORE)


@pytest.mark.parametrize("rel", RAWS)
def test_the_default_look_keeps_the_shared_raws_median_luma(rel, shared, tmp_path):
    from rawfield.imageio import read_image

    f = shared("raw", *rel.split("/"))
    res = CliRunner().invoke(app, ["develop", str(f), "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    img = read_image(tmp_path / f"{f.stem}.png")[0][..., :3].astype(np.float64) / 255.0
    median = float(np.median(img @ np.array([0.2126, 0.7152, 0.0722])))
    assert median == pytest.approx(BEFORE[rel], rel=0.05)
