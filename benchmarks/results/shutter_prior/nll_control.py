"""The shutter bench's NLL cell at one column with nll_prior_noise overridden (a control for the cap), or with
a fourth argument another trained row's cell (the cap then unused), with settings overridden by the rest
(``SETTING=VALUE``), scored as the bench scores it.

    python nll_control.py SCENE COLUMN CAP [METHOD [SETTING=VALUE ...]]
"""
import sys
import time
from pathlib import Path

import numpy as np

from rawfield.bench.shutter import SHUTTERS, _calibrate, _scene, _training_data
from rawfield.isp.encode import decode
from rawfield.radiance import build_training, render_view

scene, col, cap = Path(sys.argv[1]), sys.argv[2], float(sys.argv[3])
method = sys.argv[4] if len(sys.argv) > 4 else "ours (noise-aware NLL)"
sc = _scene(scene, 160, None)
sc["crop"] = max(2, min(sc["size"]) // 32)
sensor = _calibrate(sc, sc["crop"], 23.33)
d = _training_data(sc, sensor, dict(SHUTTERS)[col], 0, sc["cfg"].steps)
cfg, cams, ims, noise = d["runs"][method]
if cfg.loss == "nll":
    cfg = cfg.replace(nll_prior_noise=cap)
settings = {k: float(v) for k, v in (a.split("=") for a in sys.argv[5:])}
cfg = cfg.replace(**settings)
t0 = time.perf_counter()
tr = build_training(cfg, (cams, ims), sc["aabb"], noise=noise, cues=sc["cues"])
print("data scale", tr.data_scale, flush=True)
tr.train(progress=False, seconds=300, fit_steps=True)
scores = []
for cam, s in zip(sc["tcams"], d["scorers"], strict=True):
    pred = render_view(tr.model, cam)["rgb"]
    if method == "LDR NeRF":  # as the bench: 8-bit sRGB prediction → linear → raw at the reference exposure
        pred = sc["space"].srgb_to_raw(decode(pred.clamp(0, 1), "srgb") / d["ldr_gain"])
    scores.append(s.score(pred))
print(f"{scene.name} {col} {method} cap {cap if cfg.loss == 'nll' else '—'} {settings or ''}: steps {tr.step}, "
      f"{time.perf_counter() - t0:.0f} s, psnr/ssim/plain {np.mean(scores, 0).round(3).tolist()}", flush=True)
