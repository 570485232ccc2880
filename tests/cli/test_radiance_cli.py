"""End to end from a folder of raws: ``rawfield demo`` as a real subprocess on a tiny simulated
burst, then poses / train --resume / render / refocus / reexpose on its run folder, and the
errors for bad folders."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rawfield.cli import app
from rawfield.imageio import read_image

runner = CliRunner()
BIN = Path(sys.executable).with_name("rawfield")


def _demo(tmp_path_factory, steps: int):
    if not BIN.exists():
        pytest.skip("console script not installed in this environment")
    out = tmp_path_factory.mktemp("demo")
    res = subprocess.run([str(BIN), "demo", "-o", str(out), "--frames", "8", "--width", "320", "--height", "240",
                          "--steps", str(steps), "--seconds", "120"], capture_output=True,
                         text=True, env={**os.environ, "COLUMNS": "200"}, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "nanobind" not in res.stderr, res.stderr[-3000:]  # a clean exit: no leak report
    return out, res.stdout


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo at a tiny step budget: every file it promises, and a run folder the other commands take."""
    return _demo(tmp_path_factory, 40)


@pytest.fixture(scope="module")
def demo_trained(tmp_path_factory):
    """The demo trained far enough (1500 steps) for its render to beat the noisy input."""
    return _demo(tmp_path_factory, 1500)


def test_demo_writes_every_file_it_promises(demo):
    out, stdout = demo
    assert len(list((out / "raws").glob("*.dng"))) == 8
    novel, refocus = out / "run" / "renders" / "novel_view", out / "run" / "renders" / "refocused"
    for f in (novel / "view.exr", novel / "view_ev+0.png", novel / "view_ev+2.png", novel / "view_ev-2.png",
              refocus / "view.exr", refocus / "view_ev+0.png", out / "contact_sheet.png",
              out / "run" / "run.json", out / "run" / "poses" / "poses.json", out / "run" / "checkpoints" / "last.pt",
              out / "raws" / "transforms.json", out / "run" / "logs" / "train.jsonl", out / "demo.json"):
        assert f.is_file(), f
    exr, spec = read_image(novel / "view.exr")
    assert exr.shape == (120, 160, 4) and exr.dtype == np.float32  # RGB + depth (binned 2x2 training size)
    assert np.isfinite(exr).all() and float(exr[..., :3].max()) > 0.05
    sheet = read_image(out / "contact_sheet.png")[0]
    assert sheet.shape == (2 * 120, 3 * 160, 3)  # noisy input | render | truth / +2 EV | -2 EV | refocused
    plus2 = read_image(novel / "view_ev+2.png")[0].astype(float)
    minus2 = read_image(novel / "view_ev-2.png")[0].astype(float)
    assert plus2.mean() > read_image(novel / "view_ev+0.png")[0].mean() > minus2.mean()
    info = json.loads((out / "run" / "run.json").read_text())
    assert info["layout"] == "transforms" and info["binning"] == 2  # the simulator's true cameras
    assert "results in" in stdout and "noise-free capture" in stdout


@pytest.mark.slow
def test_demo_render_beats_its_noisy_input_against_the_known_ground_truth(demo_trained):
    """The scene is ours, so the novel view has a ground truth: the render must score above a noisy
    input frame developed the same way (CI size: 8 frames at 160x120, 1500 steps)."""
    out, _ = demo_trained
    doc = json.loads((out / "demo.json").read_text())
    assert doc["render_size"] == [160, 120]
    assert doc["psnr"]["render"] > doc["psnr"]["input"] + 2.0, doc["psnr"]


def test_resume_render_refocus_reexpose(demo):
    out, _ = demo
    run = out / "run"
    steps = json.loads((run / "run.json").read_text())
    import torch

    done = torch.load(run / "checkpoints" / "last.pt", weights_only=False)["step"]
    res = runner.invoke(app, ["train", str(out / "raws"), "-o", str(run)])
    assert res.exit_code == 1 and "already holds a trained model" in res.output and "--resume" in res.output
    res = runner.invoke(app, ["train", str(out / "raws"), "-o", str(run), "--resume", "--steps", str(done + 5)])
    assert res.exit_code == 0, res.output
    assert torch.load(run / "checkpoints" / "last.pt", weights_only=False)["step"] == done + 5
    lines = (run / "logs" / "train.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["step"] == done + 5 and steps["frames"]

    res = runner.invoke(app, ["render", str(run), "--path", "spiral", "--frames", "2", "--scale", "0.5",
                              "--format", "exr", "--format", "png", "--ev", "1"])
    assert res.exit_code == 0, res.output
    spiral = run / "renders" / "spiral"
    assert sorted(p.name for p in spiral.iterdir()) == ["000.exr", "000_ev+1.png", "001.exr", "001_ev+1.png",
                                                       "render.json"]
    assert read_image(spiral / "000.exr")[0].shape == (60, 80, 4)

    res = runner.invoke(app, ["refocus", str(run), "--focus", "3.0", "--aperture-radius", "0.05",
                              "--lens-samples", "2"])
    assert res.exit_code == 0, res.output
    assert (run / "renders" / "frame0_focus3_ap0.05" / "view.exr").is_file()
    res = runner.invoke(app, ["refocus", str(run)])
    assert res.exit_code == 1 and "needs an aperture" in res.output

    res = runner.invoke(app, ["reexpose", str(run), "--ev", "1", "--ev", "-1", "--frame", "2"])
    assert res.exit_code == 0, res.output
    d = run / "renders" / "frame2_reexpose"
    assert {"view.exr", "view_ev+1.png", "view_ev-1.png"} <= {p.name for p in d.iterdir()}


def test_a_keyframed_path_renders_to_mp4_with_its_look_and_resumes(demo, monkeypatch):
    """A hand-written path file (three training views as keyframes, EV 0 → +1 → 0): fps × seconds frames, the
    middle brighter by about a stop, an MP4; a render killed after two frames keeps them and the re-run
    renders only the rest; --wb and --view reach the PNGs; named paths are written out as path files."""
    from rawfield.radiance.keyframes import CameraPath, Keyframe
    from rawfield.workflows.radiance import load_model

    out, _ = demo
    run = out / "run"
    _, cams, _ = load_model(run, "cpu")
    keys = [Keyframe.from_camera(cams[i].scaled(0.25), time=t, ev=ev)
            for i, t, ev in ((0, 0.0, 0.0), (3, 0.5, 1.0), (6, 1.0, 0.0))]
    pfile = CameraPath(keys, fps=8.0).save(run / "paths" / "walk.json")
    import rawfield.radiance.views as views

    real, calls = views.render_view, {"n": 0}

    def dies_on_the_third(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("killed")
        return real(*a, **k)

    monkeypatch.setattr(views, "render_view", dies_on_the_third)
    args = ["render", str(run), "--path", str(pfile), "--fps", "5", "--seconds", "1", "--format", "png",
            "--format", "mp4"]
    res = runner.invoke(app, args)
    assert res.exit_code != 0
    walk = run / "renders" / "walk"
    assert sorted(p.name for p in walk.glob("*.png")) == ["0000_ev+0.png", "0001_ev+0.png"]  # whole frames only
    monkeypatch.setattr(views, "render_view", real)
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    meta = json.loads((walk / "render.json").read_text())
    assert meta["complete"] and meta["views"] == 5 and meta["kept_from_earlier_run"] == 2
    assert (walk / "video_ev+0.mp4").stat().st_size > 0
    lum = [read_image(walk / f"{k:04d}_ev+0.png")[0][..., :3].astype(float).mean() for k in range(5)]
    assert lum[2] > 1.3 * lum[0] and lum[2] > 1.3 * lum[4]  # EV +1 at the middle keyframe
    res = runner.invoke(app, ["reexpose", str(run), "--ev", "0", "--wb", "3000"])
    assert res.exit_code == 0, res.output
    warm = read_image(run / "renders" / "frame0_reexpose" / "view_ev+0.png")[0][..., :3].astype(float)
    res = runner.invoke(app, ["reexpose", str(run), "--ev", "0", "--wb", "9000"])
    cool = read_image(run / "renders" / "frame0_reexpose" / "view_ev+0.png")[0][..., :3].astype(float)
    # assuming warmer light (3000 K) renders the scene bluer, as a raw editor's temperature slider does
    assert (warm[..., 2].mean() / warm[..., 0].mean()) > 1.2 * (cool[..., 2].mean() / cool[..., 0].mean())
    res = runner.invoke(app, ["render", str(run), "--path", "frame:1", "--scale", "0.25", "--format", "png",
                              "--view", "ACES 2.0 - SDR 100 nits (Rec.709)"])
    assert res.exit_code == 0, res.output
    assert json.loads((run / "paths" / "frame1.json").read_text())["keyframes"][0]["width"] == cams[1].width
    res = runner.invoke(app, ["render", str(run), "--path", str(run / "paths" / "nope.json")])
    assert res.exit_code == 1 and "not found" in res.output and "Traceback" not in res.output


def _browser(width: int = 900, height: int = 600):
    """Headless Chromium through its driver (Debian's chromium + chromium-driver), or a skip naming them."""
    import shutil

    webdriver = pytest.importorskip("selenium.webdriver", reason="the viewer test drives a browser with selenium")
    pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")
    driver = shutil.which("chromedriver")
    if driver is None or (shutil.which("chromium") or shutil.which("chromium-browser")) is None:
        pytest.skip("headless Chromium is not installed (apt-get install chromium chromium-driver)")
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", f"--window-size={width},{height}",
              "--use-angle=swiftshader", "--enable-unsafe-swiftshader"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(driver), options=opts)


def _shot(browser) -> np.ndarray:
    import io

    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(browser.get_screenshot_as_png())).convert("RGB")).astype(np.float64)


@pytest.mark.slow
def test_the_viewer_in_a_real_browser_shows_what_render_writes(demo):
    """``rawfield view``'s page in headless Chromium: the rendered view (GUI panels masked) equals ``rawfield
    render`` of the same camera within a few dB; +1 on the EV slider (keyboard) brightens it by about a stop;
    a keyframe added from the page appears in RUN/paths/viewer.json."""
    import socket
    import time

    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    from rawfield.isp.encode import decode
    from rawfield.workflows.viewer import Viewer

    out, _ = demo
    run = out / "run"
    browser = _browser()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    v = Viewer(run, port=port, device="cpu")
    try:
        v.tonemap.value = "none"  # display-linear = scene-linear × 2^EV below white: a stop is a factor of 2
        browser.get(f"http://127.0.0.1:{port}")

        def settled(timeout: float = 30.0) -> None:
            t0 = time.time()
            while time.time() - t0 < timeout:
                st = next(iter(v._clients.values()), None)
                if st is not None and st.done == (st.version, 1.0):
                    time.sleep(1.0)  # the image reaches the page
                    return
                time.sleep(0.1)
            raise AssertionError(f"no full-size render within {timeout} s: {v.status.content}")

        settled()
        region = (slice(170, 430), slice(80, 540))  # left of the control panel, under the notices, above the axes
        before = _shot(browser)
        next(b for b in browser.find_elements(By.TAG_NAME, "button") if b.text.strip() == "Add keyframe").click()
        path = run / "paths" / "viewer.json"
        t0 = time.time()
        while not path.is_file() and time.time() - t0 < 10:
            time.sleep(0.1)
        keys = json.loads(path.read_text())["keyframes"]
        assert len(keys) == 1 and keys[0]["ev"] == 0.0
        res = runner.invoke(app, ["render", str(run), "--path", str(path), "--format", "png", "--tonemap", "none"])
        assert res.exit_code == 0, res.output
        import torch

        ref = read_image(run / "renders" / "viewer" / "view_ev+0.png")[0][..., :3].astype(np.float64)
        h, w = before.shape[:2]
        up = torch.nn.functional.interpolate(torch.from_numpy(ref).permute(2, 0, 1)[None], size=(h, w),
                                             mode="bilinear", align_corners=False)[0].permute(1, 2, 0).numpy()
        err = ((before[region] - up[region]) / 255.0) ** 2
        assert 10 * np.log10(1 / err.mean()) > 25, 10 * np.log10(1 / err.mean())  # what render writes
        slider = browser.find_elements(By.CSS_SELECTOR, '[role="slider"]')[0]  # the first: EV
        slider.click()
        slider.send_keys(Keys.HOME)
        for _ in range(60):  # from -5 up to +1 in steps of 0.1
            slider.send_keys(Keys.ARROW_RIGHT)
        t0 = time.time()
        while abs(v.ev.value - 1.0) > 1e-6 and time.time() - t0 < 10:
            time.sleep(0.1)
        assert v.ev.value == pytest.approx(1.0)
        settled()
        after = _shot(browser)
        lin = lambda x: decode(torch.from_numpy(x[region] / 255.0).permute(2, 0, 1), "srgb").numpy()  # noqa: E731
        a, b = lin(after), lin(before)
        unclipped = (a < 0.95).all(0) & (b > 0.02).all(0)
        ratio = float(np.median(a[:, unclipped] / b[:, unclipped]))
        assert 1.6 < ratio < 2.5, ratio  # about a stop
    finally:
        browser.quit()
        v.stop()


def test_bad_folders_give_clear_errors(tmp_path):
    from rawfield.capture.dng import write_dng

    empty = tmp_path / "empty"
    empty.mkdir()
    res = runner.invoke(app, ["poses", str(empty), "-o", str(tmp_path / "r")])
    assert res.exit_code == 1 and "no raw files" in res.output and "Traceback" not in res.output
    mixed = tmp_path / "mixed"
    for i, model in enumerate(("A", "A", "B")):
        write_dng(mixed / f"f{i}.dng", np.full((32, 32), 900, np.uint16), black_level=512, white_level=16383,
                  model=model)
    res = runner.invoke(app, ["poses", str(mixed), "-o", str(tmp_path / "r")])
    assert res.exit_code == 1 and "f2.dng" in res.output and "camera" in res.output
    two = tmp_path / "two"
    for i in range(2):
        write_dng(two / f"f{i}.dng", np.full((32, 32), 900, np.uint16), black_level=512, white_level=16383)
    res = runner.invoke(app, ["poses", str(two), "-o", str(tmp_path / "r")])
    assert res.exit_code == 1 and "at least 3" in res.output
    res = runner.invoke(app, ["render", str(tmp_path / "nowhere")])
    assert res.exit_code == 1 and "not a run folder" in res.output
