"""How much light a shutter column's training frames hold: the mean of N captures taken at each held-out pose
itself (perfectly aligned, no prior, no merge robustness), N = 1, 4, the training views' count and 4× it, developed
and scored exactly as the bench's noisy-input row (same scene, sensor calibration, crop and protocol).

    python aligned_mean.py SCENE COLUMN [COLUMN ...] > SCENE_NAME.log

One JSON line per column at the end (``{"scene", "column", "train_views", "electrons_at_white", "rows": {N:
[psnr, ssim, plain]}}``). Light work (no training); run it alone all the same, it shares the bench's cores.
"""
import json
import sys
from pathlib import Path

import numpy as np
import torch

from rawfield.bench.shutter import SHUTTERS, T_REF, Scorer, _calibrate, _develop, _scene

scene = Path(sys.argv[1])
sc = _scene(scene, 160, None)
sc["crop"] = max(2, min(sc["size"]) // 32)
sensor = _calibrate(sc, sc["crop"], 23.33)
n = len(sc["cams"])
print(f"{scene.name}: {n} training views, {len(sc['tcams'])} held out, {sensor.electrons:.1f} e- at white at 1/7 s")
for col in sys.argv[2:]:
    scale = dict(SHUTTERS)[col] / T_REF
    g = torch.Generator().manual_seed(7)
    counts = (1, 4, n, 4 * n)
    res: dict[int, list] = {k: [] for k in counts}
    for m, clean in zip(sc["test_mosaics2"], sc["test_clean"], strict=True):
        s = Scorer(sc["space"], clean, sc["crop"])
        caps = torch.stack([sensor.capture(m * scale, g) for _ in range(4 * n)])
        for k in counts:
            res[k].append(s.score(_develop(caps[:k].mean(0)) / scale))
    rows = {k: np.mean(v, 0).round(2).tolist() for k, v in res.items()}
    for k, v in rows.items():
        print(f"{col}: mean of {k} aligned captures: psnr / ssim / plain psnr {v}", flush=True)
    print(json.dumps({"scene": scene.name, "column": col, "train_views": n, "electrons_at_white": sensor.electrons,
                      "rows": rows}), flush=True)
