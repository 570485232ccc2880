"""Regenerate ``ipol_mlri.json``: the IPOL reference implementation's MLRI and WMLRI outputs on the
analytic test chart of ``tests/isp/test_demosaic_beyond.py`` (interior samples).

The reference is the Python code published with Jin, Guo, Facciolo & Morel 2021, "A mathematical
analysis and implementation of residual interpolation demosaicking algorithms" (IPOL 11,
https://www.ipol.im/pub/art/2021/358/); it is not part of this repository. Unpack it anywhere and run
``IPOL_RI=/path/to/residual_demosaicking python tests/isp/data/make_ipol_mlri.py``. The chart stays
inside [48, 208] on the 0..255 scale, so the reference's clipping to [0, 255] never acts.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

sys.path.insert(0, os.environ["IPOL_RI"])
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from demosaic_RI import demosaic_RI  # noqa: E402  (the IPOL reference)
from mosaic_bayer import mosaic_bayer  # noqa: E402
from test_demosaic_beyond import CHART_SIZE, GRID, chart  # noqa: E402

out = {"source": __doc__.split("\n\n")[1].replace("\n", " "), "size": CHART_SIZE, "grid": GRID}
img = chart() * 255.0  # (H, W, 3)
for alg in ("MLRI", "WMLRI"):
    mos, _ = mosaic_bayer(img, "rggb")
    ref = demosaic_RI(mos, "rggb", 1.0, alg) / 255.0
    out[alg] = ref[GRID[0] : -GRID[0] : GRID[1], GRID[0] : -GRID[0] : GRID[1]].round(12).tolist()
(Path(__file__).parent / "ipol_mlri.json").write_text(json.dumps(out))
