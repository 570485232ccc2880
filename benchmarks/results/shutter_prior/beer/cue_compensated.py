"""beer 1/240: the NLL with the cap 1e-2 but the depth cues' weight scaled back by cap/scale (the cap then
strengthens TV and distortion only), scored on the same validation split as select_cue_weights.

    python cue_compensated.py CAP [CAP ...]      # run alone; 0.156 is beer's data scale at 1/240
"""
import sys

from rawfield.bench.data import SHARED_DATA
from rawfield.bench.shutter import (
    SHUTTERS,
    _calibrate,
    _depth_cues,
    _scene,
    _training_data,
    validation_mse,
    validation_split,
)
from rawfield.radiance import RayBatchSource, build_training

sc = _scene(SHARED_DATA / "multiview" / "beer", 160, None)
sc["crop"] = max(2, min(sc["size"]) // 32)
sensor = _calibrate(sc, sc["crop"], 23.33)
d = _training_data(sc, sensor, dict(SHUTTERS)["1/240"], 0, 2000)
val = validation_split(len(sc["cams"]), max(1, len(sc["cams"]) // 8))
fit = [i for i in range(len(sc["cams"])) if i not in val]
cues = _depth_cues(sc["poses"], [sc["cams"][i] for i in fit])
cfg, cams, ims, noise = d["runs"]["ours (noise-aware NLL)"]
tr_rays = RayBatchSource.from_frames([cams[i] for i in fit], [ims[i] for i in fit])
va_rays = RayBatchSource.from_frames([cams[i] for i in val], [ims[i] for i in val])
for cap in [float(c) for c in sys.argv[1:]]:
    ratio = cap / 0.1562126874923706
    c2 = cfg.replace(nll_prior_noise=cap, depth_weight=cfg.depth_weight * ratio, seed=0)
    tr = build_training(c2, tr_rays, sc["aabb"], noise=noise, cues=cues)
    tr.train(progress=False)
    print(f"cap {cap} depth_weight {c2.depth_weight:.4g} (preset {cfg.depth_weight}): validation MSE "
          f"{validation_mse(tr.model, va_rays, cfg.loss):.6g} (data scale {tr.data_scale:.3g})", flush=True)
