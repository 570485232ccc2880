"""``rawfield bench --quick``: every section runs at tiny sizes and the report, JSON and plots
exist and hold numbers measured in the run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from rawfield.cli import app

SPY: dict = {}
"""What the shutter section's NLL trainings were given, filled by the ``report`` fixture."""


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """The quick suite, with a spy on what the shutter section's NLL is given as noise."""
    import rawfield.calibration.noise as noise_mod
    import rawfield.radiance as radiance
    import rawfield.radiance.setup as setup

    out = tmp_path_factory.mktemp("bench")
    fits, given = [], []
    real_fit, real_trainer = noise_mod.fit_frames, radiance.Trainer

    def spy_fit(*a, **k):
        fits.append(real_fit(*a, **k))
        return fits[-1]

    class SpyTrainer(real_trainer):
        def __init__(self, cfg, *a, noise=None, **k):
            if cfg.loss == "nll":
                given.append(noise)
            super().__init__(cfg, *a, noise=noise, **k)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(noise_mod, "fit_frames", spy_fit)
        mp.setattr(setup, "Trainer", SpyTrainer)
        res = CliRunner().invoke(app, ["bench", "--quick", "-o", str(out)])
    assert res.exit_code == 0, res.output
    SPY.update(fits=fits, given=given)
    return out


@pytest.mark.slow
def test_report_has_every_section_with_numbers(report):
    doc = json.loads((report / "bench.json").read_text())
    assert doc["mode"] == "quick" and doc["machine"]["torch"]
    names = [s["name"] for s in doc["sections"]]
    assert names == ["demosaic", "develop", "radiance", "shutter", "fourier", "calibration", "merge", "surface"]
    md = (report / "bench.md").read_text()
    for s in doc["sections"]:
        assert s["title"] in md
        assert s["tables"], s["name"]
        values = [v for t in s["tables"] for row in t["rows"] for v in row if isinstance(v, int | float)]
        assert values and all(math.isfinite(v) for v in values), s["name"]
        for p in s["plots"]:
            png = report / p
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
            assert f"({p})" in md


@pytest.mark.slow
def test_measured_relations_hold(report):
    doc = {s["name"]: s for s in json.loads((report / "bench.json").read_text())["sections"]}
    cpsnr = doc["demosaic"]["data"]["cpsnr_db"]
    # Menon beats bilinear in quality; every method is timed (speed relations are the benchmarks' to check: a
    # quick run times one small frame once, beside another test worker)
    assert cpsnr["rawfield menon2007"] > cpsnr["rawfield bilinear"] + 3
    ms = doc["demosaic"]["data"]["ms_per_mp"]
    assert set(ms) == set(cpsnr) and all(math.isfinite(v) and v > 0 for v in ms.values())
    rows = doc["shutter"]["data"]["rows"]
    noisy = rows["noisy input"]
    # the sensor is calibrated to the paper's 1/7 s input PSNR (on its own noise draw, hence the tolerance)
    assert noisy[1] == pytest.approx(23.33, abs=0.5)
    assert all(a > b for a, b in zip(noisy[1:], noisy[2:], strict=False))  # less light, more noise
    # at the darkest setting both raw methods beat their input under the same scoring
    assert rows["RawNeRF"][-1] > noisy[-1] + 1 and rows["ours (noise-aware NLL)"][-1] > noisy[-1] + 1
    scene = doc["shutter"]["data"]["scenes"][0]  # plain PSNR (no affine fit) beside the protocol's, every cell
    assert set(scene["plain_psnr"]) == set(rows) and all(
        math.isfinite(v) and 5 < v < 60 for col in scene["plain_psnr"]["RawNeRF"] for v in col)
    assert doc["fourier"]["data"]["rows"][0][0] == "none"
    shot_err = doc["calibration"]["data"]["noise"]["shot_err_pct"]
    assert max(shot_err) < 10


@pytest.mark.slow
def test_shutter_nll_gets_noise_estimated_from_its_frames_not_the_simulator(report):
    """Every NLL training received a noise model whose shot term is the estimator's (one fit per
    cell, run on the training frames), and none received the simulator's own 1 / electrons."""
    spy = SPY
    doc = {s["name"]: s for s in json.loads((report / "bench.json").read_text())["sections"]}
    sensor = doc["shutter"]["data"]["scenes"][0]["sensor"]
    truths = (sensor["shot"], sensor["binned_shot"])  # per sensor pixel, and per binned pixel (the frames')
    assert spy["given"] and len(spy["given"]) <= len(spy["fits"])
    fitted = [tuple(max(v, 0.0) for v in f.shot.values()) for f in spy["fits"]]
    for model in spy["given"]:
        assert tuple(model.shot) in fitted
        assert not any(np.allclose(model.shot, t, rtol=1e-6) for t in truths)


@pytest.mark.parametrize("section", ["calibration", "merge"])
def test_one_quick_section_writes_a_report_that_names_its_commit(tmp_path, section):
    """The default tier's bench runs: the cheap sections through the CLI (seconds each; the whole quick suite
    is the slow tier's), each report naming the commit it ran from."""
    res = CliRunner().invoke(app, ["bench", section, "--quick", "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "bench.json").read_text())
    assert [s["name"] for s in doc["sections"]] == [section]
    assert doc["machine"]["commit"] and doc["machine"]["commit"] in (tmp_path / "bench.md").read_text()
    values = [v for t in doc["sections"][0]["tables"] for row in t["rows"] for v in row if isinstance(v, float)]
    assert values and all(math.isfinite(v) for v in values)


def test_unknown_section_is_a_clear_error(tmp_path):
    res = CliRunner().invoke(app, ["bench", "nope", "-o", str(tmp_path)])
    assert res.exit_code == 1 and "shutter" in res.output


@pytest.mark.slow
def test_shutter_experiment_on_any_scene_with_its_parameters(shared, tmp_path, monkeypatch):
    import rawfield.radiance as radiance
    import rawfield.radiance.setup as setup

    lego = shared("multiview", "lego")
    weights, real_trainer = [], radiance.Trainer

    class SpyTrainer(real_trainer):
        def __init__(self, cfg, *a, **k):
            weights.append((cfg.loss, cfg.depth_weight))
            super().__init__(cfg, *a, **k)

    monkeypatch.setattr(setup, "Trainer", SpyTrainer)
    res = CliRunner().invoke(app, ["bench", "shutter", "--scene", str(lego), "--size", "16", "--steps", "20",
                                   "--seeds", "2", "--views", "6,1", "--depth-weight", "0.37", "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    # one cue weight for every trained row, as given
    assert {loss for loss, _ in weights} == {"l2", "rawnerf", "nll"} and {w for _, w in weights} == {0.37}
    sec = json.loads((tmp_path / "bench.json").read_text())["sections"][0]
    assert sec["name"] == "shutter" and sec["data"]["scene"] == "lego" and sec["data"]["size"] == 16
    assert sec["data"]["steps"] == 20 and "6 training views" in sec["tables"][0]["caption"]
    assert all(len(seeds) == 2 for seeds in sec["data"]["scenes"][0]["rows"]["RawNeRF"])  # 2 seeds per cell
    assert sec["data"]["scenes"][0]["depth_weight"] == 0.37
    res = CliRunner().invoke(app, ["bench", "shutter", "--views", "6", "-o", str(tmp_path)])
    assert res.exit_code == 1 and "TRAIN,TEST" in res.output


@pytest.mark.slow
def test_shutter_chooses_each_rows_cue_weight_on_its_training_frames(shared, tmp_path, monkeypatch):
    """``--depth-weight 0.05,0.5``: every row trains each candidate on 7 of its 8 training frames (cues
    from those cameras), the smallest validation error on the 8th picks its weight, and its seeds then
    train on all 8 with it; the report records the choice."""
    import rawfield.bench.shutter as shutter
    import rawfield.radiance as radiance
    import rawfield.radiance.setup as setup

    beer = shared("multiview", "beer")
    runs, real_trainer = [], radiance.Trainer

    class SpyTrainer(real_trainer):
        def __init__(self, cfg, rays, *a, cues=None, **k):
            runs.append((cfg.loss, cfg.depth_weight, len(rays), 0 if cues is None else len(cues)))
            super().__init__(cfg, rays, *a, cues=cues, **k)

    monkeypatch.setattr(setup, "Trainer", SpyTrainer)
    # LDR NeRF's validation favours the small weight, the raw rows' the large one
    scored = []

    def fake_mse(model, rays, loss):
        scored.append(len(rays))
        return model.cfg.depth_weight * (1 if loss == "l2" else -1)

    monkeypatch.setattr(shutter, "validation_mse", fake_mse)
    res = CliRunner().invoke(app, ["bench", "shutter", "--scene", str(beer), "--size", "24", "--steps", "5",
                                   "--seeds", "1", "--views", "8,1", "--columns", "1/240", "--depth-weight",
                                   "0.05,0.5", "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    select, final = runs[:6], runs[6:]
    assert [(loss, w) for loss, w, _, _ in select] == [(m, w) for m in ("l2", "rawnerf", "nll") for w in (0.05, 0.5)]
    assert [(loss, w) for loss, w, _, _ in final] == [("l2", 0.05), ("rawnerf", 0.5), ("nll", 0.5)]
    assert all(n * 8 == final[0][2] * 7 for _, _, n, _ in select)  # one frame of eight held back
    assert scored == [final[0][2] // 8] * 6  # and scored on that frame alone
    assert all(0 < c < final[0][3] for _, _, _, c in select)  # cues from the other seven cameras only
    scene = json.loads((tmp_path / "bench.json").read_text())["sections"][0]["data"]["scenes"][0]
    sel = scene["cue_selection"][0]
    assert sel["column"] == "1/240" and sel["LDR NeRF"]["weight"] == 0.05 and sel["RawNeRF"]["weight"] == 0.5
    assert scene["trainings"] == 9 and scene["depth_weight"] == "chosen per row and column"
    for bad in ("0.1,x", "inf", "-1"):
        res = CliRunner().invoke(app, ["bench", "shutter", "--depth-weight", bad, "-o", str(tmp_path)])
        assert res.exit_code == 1 and "0.03,0.1,0.3" in res.output


def test_shutter_chooses_the_nll_prior_on_its_training_frames(shared, tmp_path, monkeypatch):
    """``--nll-prior 0,1e-2,1e3``: the NLL row alone trains each candidate on 7 of its 8 training frames, the
    smallest validation error picks its prior noise, and its seeds then train on all 8 with it (the other rows
    keep the preset's, off); a cap above the frames' own noise (1e3) trains as off and is not trained again, and
    where every candidate does, nothing trains to choose; the report records the choice; a bad value is a clear
    error."""
    import rawfield.bench.shutter as shutter
    import rawfield.radiance as radiance
    import rawfield.radiance.setup as setup

    lego = shared("multiview", "lego")
    runs, real_trainer = [], radiance.Trainer

    class SpyTrainer(real_trainer):
        def __init__(self, cfg, rays, *a, **k):
            runs.append((cfg.loss, cfg.nll_prior_noise, len(rays)))
            super().__init__(cfg, rays, *a, **k)

    monkeypatch.setattr(setup, "Trainer", SpyTrainer)
    monkeypatch.setattr(shutter, "validation_mse", lambda model, rays, loss: 1.0 - model.cfg.nll_prior_noise)
    res = CliRunner().invoke(app, ["bench", "shutter", "--scene", str(lego), "--size", "16", "--steps", "5",
                                   "--seeds", "1", "--views", "8,1", "--columns", "1/240", "--nll-prior",
                                   "0,1e-2,1e3", "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    select, final = runs[:2], runs[2:]
    assert [(loss, p) for loss, p, _ in select] == [("nll", 0.0), ("nll", 1e-2)]  # 1e3 not trained
    assert [(loss, p) for loss, p, _ in final] == [("l2", 0.0), ("rawnerf", 0.0), ("nll", 1e-2)]
    assert all(n * 8 == final[-1][2] * 7 for _, _, n in select)  # one frame of eight held back
    sec = json.loads((tmp_path / "bench.json").read_text())["sections"][0]
    scene = sec["data"]["scenes"][0]
    chosen = scene["prior_selection"][0]
    assert chosen["column"] == "1/240" and chosen["weight"] == 1e-2 and chosen["trainings"] == 2
    errs = chosen["validation_mse"]
    assert errs["1000.0"] == errs["0.0"] == 1.0 and errs["0.01"] == 0.99  # 1e3 takes off's error
    assert scene["nll_prior_noise"] == "chosen per column" and scene["trainings"] == 5
    assert any("prior noise chosen per column" in t["caption"] for t in sec["tables"])
    runs.clear()  # caps of 1e2 and 1e3 both lie above these frames' noise: nothing to choose between
    res = CliRunner().invoke(app, ["bench", "shutter", "--scene", str(lego), "--size", "16", "--steps", "5",
                                   "--seeds", "1", "--views", "8,1", "--columns", "1/240", "--nll-prior", "1e2,1e3",
                                   "-o", str(tmp_path)])
    assert res.exit_code == 0 and [loss for loss, _, _ in runs] == ["l2", "rawnerf", "nll"], res.output
    chosen = json.loads((tmp_path / "bench.json").read_text())["sections"][0]["data"]["scenes"][0]["prior_selection"]
    assert chosen[0]["weight"] == 1e2 and chosen[0]["trainings"] == 0
    assert all(math.isnan(e) for e in chosen[0]["validation_mse"].values())
    table = json.loads((tmp_path / "bench.json").read_text())["sections"][0]["tables"][-1]
    assert "none trained" in table["rows"][0][1] and "nan" not in table["rows"][0][1]
    res = CliRunner().invoke(app, ["bench", "shutter", "--nll-prior", "x", "-o", str(tmp_path)])
    assert res.exit_code == 1 and "0,1e-2" in res.output


def test_shutter_chooses_rawnerf_eps_on_its_training_frames(shared, tmp_path, monkeypatch):
    """``--rawnerf-eps 1e-3,1e-2 --rawnerf-tv 0.05,500``: the RawNeRF row alone trains each ε on 7 of its 8
    training frames, the smallest validation error picks it, then each TV weight with that ε, and its seed then
    trains on all 8 with both (the loss reads ε); with ``--nll-prior`` too, each row makes its own choice; the
    report has one table per choice; a bad value is a clear error."""
    import rawfield.bench.shutter as shutter
    import rawfield.radiance as radiance
    import rawfield.radiance.setup as setup

    lego = shared("multiview", "lego")
    runs, real_trainer = [], radiance.Trainer

    class SpyTrainer(real_trainer):
        def __init__(self, cfg, rays, *a, **k):
            runs.append((cfg.loss, cfg.rawnerf_eps, cfg.nll_prior_noise, cfg.tv_weight, len(rays)))
            super().__init__(cfg, rays, *a, **k)

    monkeypatch.setattr(setup, "Trainer", SpyTrainer)
    monkeypatch.setattr(shutter, "validation_mse",  # ε 1e-2, prior 1e-2 and TV 500 win
                        lambda model, rays, loss: abs(model.cfg.rawnerf_eps - 1e-2) + abs(model.cfg.nll_prior_noise
                                                                                          - 1e-2)
                        + abs(model.cfg.tv_weight - 500) * 1e-6)
    res = CliRunner().invoke(app, ["bench", "shutter", "--scene", str(lego), "--size", "16", "--steps", "5",
                                   "--seeds", "1", "--views", "8,1", "--columns", "1/240", "--rawnerf-eps",
                                   "1e-3,1e-2", "--rawnerf-tv", "0.05,500", "--nll-prior", "0,1e-2", "-o",
                                   str(tmp_path)])
    assert res.exit_code == 0, res.output
    select, final = runs[:6], runs[6:]
    tv = runs[-1][3]  # the preset's
    assert [r[:4] for r in select] == [("nll", 1e-3, 0.0, tv), ("nll", 1e-3, 1e-2, tv), ("rawnerf", 1e-3, 0.0, tv),
                                       ("rawnerf", 1e-2, 0.0, tv), ("rawnerf", 1e-2, 0.0, 0.05),
                                       ("rawnerf", 1e-2, 0.0, 500)]
    assert [r[:4] for r in final] == [("l2", 1e-3, 0.0, tv), ("rawnerf", 1e-2, 0.0, 500), ("nll", 1e-3, 1e-2, tv)]
    assert all(r[4] * 8 == final[-1][4] * 7 for r in select)  # one frame of eight held back
    sec = json.loads((tmp_path / "bench.json").read_text())["sections"][0]
    scene = sec["data"]["scenes"][0]
    by = {c["setting"]: c for c in scene["prior_selection"]}
    assert by["rawnerf_eps"]["method"] == "RawNeRF" and by["rawnerf_eps"]["weight"] == 1e-2
    assert by["tv_weight"]["method"] == "RawNeRF" and by["tv_weight"]["weight"] == 500
    assert by["nll_prior_noise"]["weight"] == 1e-2 and scene["trainings"] == 9
    assert scene["rawnerf_eps"] == scene["rawnerf_tv_weight"] == scene["nll_prior_noise"] == "chosen per column"
    assert sum("chosen per column on its training frames" in t["caption"] for t in sec["tables"]) == 3
    res = CliRunner().invoke(app, ["bench", "shutter", "--rawnerf-eps", "-1", "-o", str(tmp_path)])
    assert res.exit_code == 1 and "1e-3,1e-2" in res.output


def test_shutter_chooses_on_the_display_weighted_error_when_asked(shared, tmp_path, monkeypatch):
    """``--select-on display``: each candidate's validation render is scored by the display-weighted error
    (every render of the choice first, one weight for all), not the linear MSE; the noise estimated from the
    training frames goes with a dark column; the choice and the report say so; a bad value is a clear error."""
    import torch

    import rawfield.bench.shutter as shutter

    lego = shared("multiview", "lego")
    calls = []

    def no_linear(*a, **k):
        raise AssertionError("the linear MSE scored a display choice")

    def spy(preds, rays, loss, select_on, noise, to_srgb):
        cam = shutter.RawSpace().to_srgb  # the scene's space: the same matrix up to its peak's scale
        calls.append((sorted(preds), loss, select_on, noise is not None,
                      torch.allclose(to_srgb / to_srgb[0, 0], cam / cam[0, 0], rtol=1e-5)))
        return real(preds, rays, loss, select_on, noise, to_srgb)

    real = shutter.validation_error
    monkeypatch.setattr(shutter, "validation_mse", no_linear)
    monkeypatch.setattr(shutter, "validation_error", spy)
    res = CliRunner().invoke(app, ["bench", "shutter", "--scene", str(lego), "--size", "16", "--steps", "5",
                                   "--seeds", "1", "--views", "8,1", "--columns", "1/240", "--rawnerf-eps",
                                   "1e-3,1e-2", "--select-on", "display", "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert calls == [([1e-3, 1e-2], "rawnerf", "display", True, True)]  # the scoring's colour matrix
    sec = json.loads((tmp_path / "bench.json").read_text())["sections"][0]
    scene = sec["data"]["scenes"][0]
    chosen = scene["prior_selection"][0]
    assert scene["select_on"] == chosen["select_on"] == "display" and chosen["trainings"] == 2
    assert all(math.isfinite(e) for e in chosen["validation_mse"].values())
    assert chosen["weight"] == float(min(chosen["validation_mse"], key=chosen["validation_mse"].get))
    assert any("display-weighted error" in t["caption"] for t in sec["tables"])
    res = CliRunner().invoke(app, ["bench", "shutter", "--select-on", "srgb", "-o", str(tmp_path)])
    assert res.exit_code == 1 and "linear or display" in res.output


def test_shutter_says_when_cue_weight_candidates_have_nothing_to_choose(shared, tmp_path, monkeypatch):
    """Candidates with no training (``--skip-training``) or on a scene without cues (lego) are not
    silently dropped: the log says the preset's weight stands, nothing trains, and the report has no
    seconds a cell (NaN in the data, "no training" in the caption) rather than a measured-looking 0."""
    import rawfield.radiance.setup as setup

    lego = shared("multiview", "lego")

    def no_training(*a, **k):
        raise AssertionError("nothing may train with --skip-training")

    monkeypatch.setattr(setup, "Trainer", no_training)
    res = CliRunner().invoke(app, ["bench", "shutter", "--scene", str(lego), "--size", "16", "--seeds", "1",
                                   "--views", "6,1", "--columns", "∞,1/240", "--skip-training",
                                   "--depth-weight", "0.03,0.3", "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "candidates (0.03, 0.3) not used: no training" in " ".join(res.output.split())
    sec = json.loads((tmp_path / "bench.json").read_text())["sections"][0]
    scene = sec["data"]["scenes"][0]
    assert math.isnan(scene["seconds_per_cell"]) and scene["trainings"] == 0 and scene["cue_selection"] == []
    assert "(no training)" in sec["tables"][0]["caption"] and "s a cell" not in sec["tables"][0]["caption"]


def test_shutter_on_a_scene_folder_trains_what_rawfield_train_trains(tmp_path, monkeypatch):
    """On a posed scene folder the bench holds out what ``rawfield train`` holds out (LLFF's 1 in 8) and
    trains each row with the preset, scene space and NDC frame ``rawfield train`` chooses (a forward-facing
    LLFF rig: ``forward``, NDC); ``--seconds`` alone sets each row's steps from its budget, recorded per cell."""
    import rawfield.radiance as radiance
    import rawfield.radiance.setup as setup
    from tests.cli.test_eval import _llff_scene

    scene = _llff_scene(tmp_path / "scene", frames=17)
    res = CliRunner().invoke(app, ["train", str(scene), "-o", str(tmp_path / "run"), "--steps", "2", "--device", "cpu"])
    assert res.exit_code == 0, res.output
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    seen, real_trainer = [], radiance.Trainer

    class SpyTrainer(real_trainer):
        def __init__(self, cfg, *a, **k):
            seen.append(cfg)
            super().__init__(cfg, *a, **k)

    monkeypatch.setattr(setup, "Trainer", SpyTrainer)
    res = CliRunner().invoke(app, ["bench", "shutter", "--scene", str(scene), "--size", "16", "--seconds", "4",
                                   "--seeds", "1", "--columns", "∞", "--full", "-o", str(tmp_path / "b")])
    assert res.exit_code == 0, res.output
    r = json.loads((tmp_path / "b" / "bench.json").read_text())["sections"][0]["data"]["scenes"][0]
    held = len(info["test_frames"])
    assert held == 3 and r["test_views"] == held and r["train_views"] == 17 - held
    assert r["preset"]["preset"] == info["preset"] == "forward" and r["preset"]["capture"] == info["capture"]
    assert [c.space for c in seen] == ["ndc"] * 3 and {c.loss for c in seen} == {"l2", "rawnerf", "nll"}
    assert all(np.allclose(c.ndc_frame, info["config"]["ndc_frame"]) for c in seen)
    steps = [v[0][0] for v in r["steps_reached"].values()]
    # steps from the 4 s budget, not the run's --steps 2 (1.5 s reached only 2 steps on a slow machine under coverage)
    assert all(s > 2 for s in steps) and r["seconds_budget"] == 4
