"""The shutter bench's NLL cell at one column with nll_prior_noise overridden (a control for the cap)."""
import sys
import time
from pathlib import Path

import numpy as np

from rawfield.bench.shutter import SHUTTERS, _calibrate, _scene, _training_data
from rawfield.radiance import build_training, render_view

scene, col, cap = Path(sys.argv[1]), sys.argv[2], float(sys.argv[3])
sc = _scene(scene, 160, None)
sc["crop"] = max(2, min(sc["size"]) // 32)
sensor = _calibrate(sc, sc["crop"], 23.33)
d = _training_data(sc, sensor, dict(SHUTTERS)[col], 0, sc["cfg"].steps)
cfg, cams, ims, noise = d["runs"]["ours (noise-aware NLL)"]
t0 = time.perf_counter()
tr = build_training(cfg.replace(nll_prior_noise=cap), (cams, ims), sc["aabb"], noise=noise, cues=sc["cues"])
print("data scale", tr.data_scale, flush=True)
tr.train(progress=False, seconds=300, fit_steps=True)
scores = [s.score(render_view(tr.model, cam)["rgb"]) for cam, s in zip(sc["tcams"], d["scorers"], strict=True)]
print(f"{scene.name} {col} cap {cap}: steps {tr.step}, {time.perf_counter() - t0:.0f} s, "
      f"psnr/ssim/plain {np.mean(scores, 0).round(3).tolist()}", flush=True)
