"""``rawfield merge`` end to end: simulated handheld bursts and brackets as DNGs, the merged DNG read
back by rawpy and developed, typed errors for bad bursts, inputs untouched, outputs atomic."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest
import rawpy
import torch
from typer.testing import CliRunner

from rawfield.cli import app
from rawfield.imageio import write_image
from rawfield.isp.merge import SPATIAL

runner = CliRunner()


@pytest.fixture
def scene_png(tmp_path):
    g = torch.Generator().manual_seed(0)
    x = torch.nn.functional.interpolate(torch.rand(1, 3, 30, 40, generator=g), size=(180, 240), mode="bicubic",
                                        align_corners=False)[0].clamp(0, 1)
    return write_image(tmp_path / "scene.png", (x.permute(1, 2, 0).numpy() * 200 + 20).astype(np.uint8))


def _digest(folder) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_merge_a_shaken_burst_into_a_dng_rawpy_and_develop_read(scene_png, tmp_path):
    res = runner.invoke(app, ["simulate", str(scene_png), "-o", str(tmp_path / "burst"), "--frames", "6",
                              "--iso", "1600", "--shutter", "1/1600", "--shake", "1.5", "--cfa", "GRBG", "--json"])
    assert res.exit_code == 0, res.output
    sim = json.loads(res.stdout)
    assert len(sim["motion"]) == 6 and sim["motion"][0] == {"dy": 0.0, "dx": 0.0, "angle_deg": 0.0}
    before = _digest(tmp_path / "burst")
    out = tmp_path / "merged.dng"
    res = runner.invoke(app, ["merge", str(tmp_path / "burst"), "-o", str(out), "--reference", "0"])
    assert res.exit_code == 0, res.output
    assert _digest(tmp_path / "burst") == before  # the inputs are never touched
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["reference_index"] == 0 and len(side["frames"]) == 6 and "DNG NoiseProfile" in side["noise_source"]
    assert side["warp"] == "demosaic" and side["spatial"] == SPATIAL  # the CLI's default is the library's
    res = runner.invoke(app, ["merge", str(tmp_path / "burst"), "-o", str(tmp_path / "planes.dng"), "--warp", "planes",
                              "--spatial", "0"])
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "planes.json").read_text())["warp"] == "planes"
    assert json.loads((tmp_path / "planes.json").read_text())["spatial"] == 0.0
    res = runner.invoke(app, ["merge", str(tmp_path / "burst"), "-o", str(tmp_path / "neg.dng"), "--spatial", "-1"])
    assert res.exit_code != 0 and "spatial" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "neg.dng").exists()
    res = runner.invoke(app, ["merge", str(tmp_path / "burst"), "-o", str(tmp_path / "bad.dng"), "--warp", "sinc"])
    assert res.exit_code != 0 and "warp" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "bad.dng").exists()  # nothing half-written
    with rawpy.imread(str(out)) as r:
        assert r.raw_image_visible.shape == (180, 240) and r.black_level_per_channel == [1024] * 4
        assert r.white_level == 16383 and r.raw_pattern.tolist() == [[1, 0], [2, 3]]  # GRBG
    from rawfield.capture import read_raw

    raw = read_raw(out)
    shot = raw.metadata.noise_profile[1][0]
    assert shot == pytest.approx(sim["profiles"][0]["noise"]["G"]["shot"] / 6, rel=1e-3)  # noise / N
    res = runner.invoke(app, ["develop", str(out), "-o", str(tmp_path / "dev")])
    assert res.exit_code == 0 and (tmp_path / "dev" / "merged.png").is_file()
    res = runner.invoke(app, ["merge", str(tmp_path / "burst"), "-o", str(tmp_path / "merged.exr")])
    assert res.exit_code == 0, res.output
    from rawfield.imageio import read_image

    lin, _ = read_image(tmp_path / "merged.exr")
    assert lin.shape == (180, 240, 3) and lin.dtype == np.float32


def test_bracket_merge_writes_a_baseline_exposure(scene_png, tmp_path):
    burst = tmp_path / "bracket"
    for i, shutter in enumerate(("1/100", "1/400", "1/1600")):
        res = runner.invoke(app, ["simulate", str(scene_png), "-o", str(burst), "--frames", "1", "--seed", str(i),
                                  "--shutter", shutter, "--iso", "400"])
        assert res.exit_code == 0, res.output
        (burst / "scene_000.dng").rename(burst / f"b{i}.dng")
    out = tmp_path / "hdr.dng"
    res = runner.invoke(app, ["merge", str(burst), "-o", str(out), "--hdr"])
    assert res.exit_code == 0, res.output
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["mode"] == "bracket" and side["baseline_exposure_added"] >= 0
    from rawfield.capture import read_raw

    raw = read_raw(out)
    assert raw.metadata.baseline_exposure == pytest.approx(side["baseline_exposure_added"], abs=1e-6)
    assert raw.white_level_max() == 65535


def test_bad_bursts_get_typed_errors_naming_the_file(scene_png, tmp_path):
    one = tmp_path / "one"
    runner.invoke(app, ["simulate", str(scene_png), "-o", str(one), "--frames", "1"])
    res = runner.invoke(app, ["merge", str(one), "-o", str(tmp_path / "m.dng")])
    assert res.exit_code == 1 and "at least 2" in res.output and "Traceback" not in res.output
    still = tmp_path / "still"
    runner.invoke(app, ["simulate", str(scene_png), "-o", str(still), "--frames", "3"])
    res = runner.invoke(app, ["merge", str(still), "-o", str(tmp_path / "h.dng"), "--hdr"])
    assert res.exit_code == 1 and "different exposures" in res.output
    from rawfield.capture import write_dng

    write_dng(still / "odd.dng", np.full((64, 96), 2000, np.uint16))  # another size in the folder
    res = runner.invoke(app, ["merge", str(still), "-o", str(tmp_path / "m2.dng")])
    assert res.exit_code == 1 and "odd.dng" in res.output
    assert not (tmp_path / "m.dng").exists() and not (tmp_path / "m2.dng").exists()  # nothing half-written


# -- the user's path: simulate DNGs (and their clean captures) → merge → rawpy, against recorded truth ---------
def _png(path, linear: torch.Tensor):
    from rawfield.isp.encode import encode

    srgb = encode(linear.clamp(0, 1), "srgb").permute(1, 2, 0).numpy()
    return write_image(path, np.round(srgb * 255).astype(np.uint8))


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """A natural-looking texture and the built-in chart (patches, ramp and a zone plate up to the
    mosaic's Nyquist: fine detail that aliases in each Bayer plane), 256×384."""
    from rawfield.sim.charts import reference_chart

    root = tmp_path_factory.mktemp("scenes")
    g = torch.Generator().manual_seed(3)
    up = lambda x: torch.nn.functional.interpolate(x, size=(256, 384), mode="bicubic", align_corners=False)[0]  # noqa: E731
    lum, chroma = up(torch.rand(1, 1, 42, 64, generator=g)), up(torch.rand(1, 3, 5, 8, generator=g))
    natural = lum.clamp(0, 1) * (0.5 + 0.5 * chroma.clamp(0, 1)) * 0.7 + 0.03
    chart = _png(root / "chart.png", reference_chart(256, 384))
    return {"texture": _png(root / "texture.png", natural), "chart": chart}


@pytest.mark.parametrize("shake", [2.0, 5.0])
def test_alignment_follows_the_motion_simulate_recorded(scenes, tmp_path, shake):
    """Median error ≤ 0.2 full-resolution px per frame against the recorded translation and roll, and no
    outlier tiles (≤ 5% off by more than 1 px) on the DNGs a user merges (ISO 800)."""
    from rawfield.bench.merge import read_mosaic
    from rawfield.isp.merge import _align_all, to_planes
    from rawfield.sim.sources import motion_displacement
    from rawfield.workflows.simulate import simulate

    sim = simulate(scenes["texture"], tmp_path / "b", frames=6, iso=800, seed=5, shake=shake)
    frames = torch.from_numpy(np.stack([read_mosaic(f) for f in sim["files"]])).float()
    shot = torch.full((4,), sim["profiles"][0]["noise"]["G"]["shot"])
    read = torch.full((4,), sim["profiles"][0]["noise"]["G"]["read"])
    disps, _ = _align_all(to_planes(frames), 0, 16, subpixel="lk", noise=(shot, read))
    h, w = frames.shape[-2:]
    for z in range(1, 6):
        d = disps[z].numpy() * 2  # plane px → mosaic px
        ty, tx = d.shape[:2]
        ys, xs = np.meshgrid((np.arange(ty) + 0.5) * 32 - 0.5, (np.arange(tx) + 0.5) * 32 - 0.5, indexing="ij")
        err = np.linalg.norm(d - motion_displacement(sim["motion"][z], ys, xs, h, w), axis=-1)
        assert np.median(err) <= 0.2 and (err > 1).mean() <= 0.05, (z, sim["motion"][z], np.median(err))


def test_alignment_holds_on_a_photograph_whose_binned_grey_aliases(shared, tmp_path):
    """kodim06 (rigging and water near the mosaic's Nyquist) at ISO 3200, shake 2: every frame's median error
    ≤ 0.2 px (measured worst 0.157; 0.264 without Lucas–Kanade's blur, ``align.LK_BLUR``)."""
    from rawfield.bench.merge import read_mosaic
    from rawfield.isp.merge import _align_all, to_planes
    from rawfield.sim.sources import motion_displacement
    from rawfield.workflows.simulate import simulate

    sim = simulate(shared("demosaic", "kodak24", "kodim06.png"), tmp_path / "b", frames=8, iso=3200, seed=5, shake=2)
    frames = torch.from_numpy(np.stack([read_mosaic(f) for f in sim["files"]])).float()
    noise = sim["profiles"][0]["noise"]["G"]
    disps, _ = _align_all(to_planes(frames), 0, 16, subpixel="lk",
                          noise=(torch.full((4,), noise["shot"]), torch.full((4,), noise["read"])))
    h, w = frames.shape[-2:]
    worst = 0.0
    for z in range(1, 8):
        d = disps[z].numpy() * 2
        ys, xs = np.meshgrid((np.arange(d.shape[0]) + 0.5) * 32 - 0.5, (np.arange(d.shape[1]) + 0.5) * 32 - 0.5,
                             indexing="ij")
        worst = max(worst, float(np.median(np.linalg.norm(d - motion_displacement(sim["motion"][z], ys, xs, h, w),
                                                          axis=-1))))
    assert worst <= 0.2, worst


@pytest.mark.parametrize("scene, iso, shutter", [("texture", 100, "auto"), ("texture", 3200, "auto"),
                                                 ("chart", 800, "auto"), ("chart", 3200, "auto"),
                                                 ("texture", 3200, "1/100")])  # the last: 5 stops over, clipped
def test_a_shaken_burst_never_ends_below_its_reference(scenes, tmp_path, scene, iso, shutter):
    from rawfield.bench.merge import cli_row

    row = cli_row(scenes[scene], tmp_path, iso=iso, shake=2.0, shutter=shutter)
    assert row["merge"] >= row["single"] + (3.0 if iso == 3200 and shutter == "auto" else 0.0), row
    assert row["mean"] < row["single"]  # the plain mean ghosts: the burst really moves


def test_a_tripod_burst_reaches_its_plain_mean(scenes, tmp_path):
    from rawfield.bench.merge import cli_row

    for iso in (100, 3200):
        row = cli_row(scenes["texture"], tmp_path / str(iso), iso=iso, shake=0.0, reference=0)
        assert row["merge"] >= row["mean"] - 0.5, row
        temporal = cli_row(scenes["texture"], tmp_path / f"{iso}t", iso=iso, shake=0.0, reference=0, spatial=0.0)
        # the spatial step never costs here (measured +1.9 / +4.4 dB over the temporal merge at ISO 100 / 3200)
        assert row["merge"] >= temporal["merge"], (row, temporal)


def test_simulate_clean_writes_the_noise_free_capture_of_each_frame(scenes, tmp_path):
    from rawfield.bench.merge import read_mosaic
    from rawfield.workflows.simulate import simulate

    sim = simulate(scenes["texture"], tmp_path / "b", frames=3, iso=1600, seed=1, shake=1.0, clean=True)
    assert len(sim["clean"]) == 3 and sim["shutter"] == pytest.approx(1 / 1600)  # auto: 1/100 × 100/ISO
    noisy, clean = read_mosaic(sim["files"][0]), read_mosaic(sim["clean"][0])
    again = read_mosaic(simulate(scenes["texture"], tmp_path / "c", frames=3, iso=1600, seed=9, shake=1.0,
                                 clean=True)["clean"][0])
    np.testing.assert_allclose(clean, again, atol=1e-12)  # the reference view has no noise: the seed does not matter
    resid = noisy - clean
    assert abs(resid.mean()) < 2e-3 and resid.std() > 0.01  # the frame is the clean capture plus zero-mean noise
    assert np.abs(read_mosaic(sim["clean"][1]) - clean).max() > 0.05  # and the others are moved


def test_super_resolution_resolves_bars_the_mosaic_aliases_and_writes_a_linear_raw_dng(tmp_path):
    """Bars of period 3 full-size px (1.5 px in the 2× downsampled burst: beyond its Nyquist, aliased
    differently in each shaken frame) come back at their true frequency from ``merge --super-resolution 2``,
    while Menon of the reference + bicubic 2× shows an alias; the LinearRaw DNG reads back through rawpy
    and ``rawfield develop``."""
    from rawfield.bench.merge import read_mosaic
    from rawfield.imageio import read_image
    from rawfield.isp.demosaic import menon2007
    from rawfield.isp.merge.superres import upscale_bicubic

    h, w = 256, 384
    g = torch.Generator().manual_seed(3)
    lum = torch.nn.functional.interpolate(torch.rand(1, 1, 32, 48, generator=g), size=(h, w), mode="bicubic",
                                          align_corners=False)[0]
    lin = (lum.clamp(0, 1) * 0.6 + 0.1).repeat(3, 1, 1)  # texture around the bars: the motion is measurable
    lin[:, 96:160] = 0.35 + 0.25 * torch.sin(2 * math.pi * torch.arange(w).float() / 3.0)
    src = _png(tmp_path / "bars.png", lin)
    res = runner.invoke(app, ["simulate", str(src), "-o", str(tmp_path / "b"), "--frames", "8", "--iso", "100",
                              "--seed", "5", "--shake", "2", "--downsample", "2", "--json"])
    assert res.exit_code == 0, res.output
    sim = json.loads(res.stdout)
    assert read_mosaic(sim["files"][0]).shape == (128, 192)
    for out in ("sr.exr", "sr.dng"):
        res = runner.invoke(app, ["merge", str(tmp_path / "b"), "-o", str(tmp_path / out), "--super-resolution", "2",
                                  "--reference", "0"])
        assert res.exit_code == 0, res.output
    sr, truth = read_image(tmp_path / "sr.exr")[0], read_image(sim["truth"][0])[0]
    assert sr.shape == truth.shape == (256, 384, 3)
    ref = torch.from_numpy(read_mosaic(sim["files"][0])).float()
    bic = upscale_bicubic(menon2007(ref[None], "RGGB"), 2).permute(1, 2, 0).numpy()

    def spectrum(img):
        band = img[104:152, 32:-32].mean(-1)
        return np.abs(np.fft.rfft(band - band.mean(1, keepdims=True), axis=1)).mean(0)

    k = int(np.argmax(spectrum(truth)))
    assert abs(k / (w - 64) - 1 / 3) < 0.01  # the bars' frequency
    assert int(np.argmax(spectrum(sr))) == k and int(np.argmax(spectrum(bic))) != k
    assert spectrum(sr)[k] > 3 * spectrum(bic)[k]
    with rawpy.imread(str(tmp_path / "sr.dng")) as r:
        assert r.sizes.raw_height == 256 and r.sizes.raw_width == 384
    from rawfield.capture import read_raw

    raw = read_raw(tmp_path / "sr.dng")
    assert raw.is_linear and raw.metadata.iso == 100 and raw.white_level_max() == 16383  # overshoot clipped
    res = runner.invoke(app, ["develop", str(tmp_path / "sr.dng"), "-o", str(tmp_path / "dev")])
    assert res.exit_code == 0 and (tmp_path / "dev" / "sr.png").is_file()
    res = runner.invoke(app, ["merge", str(tmp_path / "b"), "-o", str(tmp_path / "x.dng"), "--super-resolution", "0"])
    assert res.exit_code != 0 and "super-resolution" in res.output and not (tmp_path / "x.dng").exists()
