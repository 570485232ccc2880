"""Scene layouts (rawfield.capture.datasets): a miniature scene of each layout written with the
project's own writers (DNG, exiftool-style JSON, a COLMAP model through pycolmap, LLFF, transforms)
and read back; broken scenes give a SceneError naming the file; the real beer capture imports."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from rawfield.capture.datasets import detect_layout, load_dataset, read_exiftool_json
from rawfield.capture.dng import write_dng
from rawfield.capture.poses import Poses, to_colmap, to_llff, to_transforms
from rawfield.errors import SceneError

W, H = 48, 32
SHUTTERS = ["1/30", 0.25, "0.5", '2"']  # exiftool writes numbers or strings; long shutters included


def _poses(names: list[str]) -> Poses:
    g = np.random.default_rng(0)
    c2w = []
    for i in range(len(names)):
        a = 0.2 * i
        r = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        c2w.append(np.concatenate([r, g.normal(0, 1, (3, 1))], 1))
    n = len(names)
    return Poses(names, np.stack(c2w), np.tile([W, H], (n, 1)), np.tile([40.0, 41.0, W / 2 + 0.3, H / 2 - 0.2], (n, 1)),
                 np.zeros((n, 4)), g.normal(0, 1, (20, 3)))


def _dng(path, i: int, model: str = "Mini", cfa: str = "GBRG"):
    g = np.random.default_rng(i)
    data = (g.integers(600, 4000, (H, W))).astype(np.uint16)
    return write_dng(path, data, cfa=cfa, black_level=np.array([[510, 512], [514, 516]]), white_level=16383,
                     exposure_time=0.01, iso=100, model=model, noise_profile=[(1e-4, 1e-6)])


def _exiftool(path, shutter, iso=400):
    path.write_text(json.dumps([{"SourceFile": path.with_suffix(".dng").name, "ShutterSpeed": shutter, "ISO": iso,
                                 "FNumber": 1.8, "BlackLevel": "510 512 514 516", "WhiteLevel": 16383}]))


def _rawnerf_scene(root, test: bool = False):
    """A multinerf raw scene; ``test``: a test scene as multinerf lays it out — raw/train, raw/test
    (a burst from the held-out pose, with no COLMAP images of its own), the first COLMAP image a
    copy of the held-out view, hdrplus_test/merged.dng."""
    names = [f"IMG_{i:04d}" for i in range(4)]
    raw = root / "raw"
    train = raw / "train" if test else raw
    train.mkdir(parents=True)
    for i, n in enumerate(names[1:] if test else names):
        _dng(train / f"{n}.dng", i)
        _exiftool(train / f"{n}.json", SHUTTERS[i])
    poses = _poses(names)
    to_colmap(poses, root / "sparse" / "0", [f"{n}.JPG" for n in names])
    to_llff(poses, root / "poses_bounds.npy", near=0.5, far=9.0)
    if test:
        (raw / "test").mkdir()
        for k in range(2):
            _dng(raw / "test" / f"burst_{k}.dng", 5 + k)
            _exiftool(raw / "test" / f"burst_{k}.json", "1/240")
        (root / "hdrplus_test").mkdir()
        _dng(root / "hdrplus_test" / "merged.dng", 9)
    return names, poses


def test_exiftool_json_values_as_numbers_or_strings(tmp_path):
    for value, seconds in (("1/30", 1 / 30), (0.25, 0.25), ("0.5", 0.5), ('2"', 2.0), ("1/8000", 1 / 8000)):
        _exiftool(tmp_path / "a.json", value, iso="400")
        e = read_exiftool_json(tmp_path / "a.json")
        assert e["shutter"] == pytest.approx(seconds) and e["iso"] == 400 and e["f_number"] == 1.8
        assert e["black_level"] == [510, 512, 514, 516] and e["white_level"] == 16383
    (tmp_path / "b.json").write_text("[{}, {}]")
    with pytest.raises(SceneError, match="one-element"):
        read_exiftool_json(tmp_path / "b.json")


def test_rawnerf_scene_round_trip(tmp_path):
    names, truth = _rawnerf_scene(tmp_path)
    assert detect_layout(tmp_path) == "rawnerf"
    ds = load_dataset(tmp_path)
    assert ds.layout == "rawnerf" and ds.names() == names and ds.kind == "raw" and ds.ground_truth is None
    np.testing.assert_allclose(ds.poses.c2w, truth.c2w, atol=1e-9)
    np.testing.assert_allclose(ds.poses.intrinsics, truth.intrinsics)
    assert (ds.poses.near, ds.poses.far) == (0.5, 9.0)
    burst = ds.burst()
    exposure = np.array([1 / 30, 0.25, 0.5, 2.0])  # from the JSON, not the DNG's 0.01 s
    np.testing.assert_allclose(burst.gains, exposure / exposure.max())
    raw = burst[0]  # the DNG itself: its Bayer order and per-channel black, not RGGB and one black
    assert raw.cfa == "GBRG" and sorted(np.unique(raw.black.numpy()).tolist()) == [510, 512, 514, 516]


def test_rawnerf_test_scene_splits_and_ground_truth(tmp_path):
    names, truth = _rawnerf_scene(tmp_path, test=True)
    ds = load_dataset(tmp_path)
    assert ds.names("train") == names[1:] and ds.names("test") == ["burst_0", "burst_1"]
    assert ds.ground_truth == tmp_path / "hdrplus_test" / "merged.dng"
    for n in ds.names("test"):  # the held-out burst shares the first COLMAP image's pose
        np.testing.assert_allclose(ds.poses.c2w[ds.poses.index(n)], truth.c2w[0], atol=1e-9)
    np.testing.assert_allclose(ds.poses.c2w[ds.poses.index(names[2])], truth.c2w[2], atol=1e-9)
    train, test = ds.burst("train"), ds.burst("test")
    assert len(train) == 3 and test.names == ["burst_0", "burst_1"]
    # training shutters 1/30, 1/4, 1/2 s: gains are relative to the longest training exposure
    assert test.gains[0] == pytest.approx((1 / 240) / 0.5)


@pytest.mark.parametrize("breakage", ["missing json", "pose without raw", "raw without pose", "mixed cameras"])
def test_broken_rawnerf_scenes_name_the_file(tmp_path, breakage):
    names, _ = _rawnerf_scene(tmp_path)
    raw = tmp_path / "raw"
    culprit = {"missing json": names[1], "pose without raw": "sparse", "raw without pose": "IMG_9999",
               "mixed cameras": names[2]}[breakage]
    if breakage == "missing json":
        (raw / f"{names[1]}.json").unlink()
    elif breakage == "pose without raw":
        (raw / f"{names[3]}.dng").unlink()
        (raw / f"{names[3]}.json").unlink()
    elif breakage == "raw without pose":
        _dng(raw / "IMG_9999.dng", 7)
        _exiftool(raw / "IMG_9999.json", "1/10")
    else:
        _dng(raw / f"{names[2]}.dng", 2, model="Other")
    with pytest.raises(SceneError) as err:
        load_dataset(tmp_path)
    assert culprit in str(err.value.path) + err.value.message, (breakage, err.value)


def test_transforms_scene_with_dng_frames(tmp_path):
    names = [f"v{i}" for i in range(3)]
    truth = _poses(names)
    for i, n in enumerate(names):
        _dng(tmp_path / f"{n}.dng", i, cfa="RGGB")
    to_transforms(truth, tmp_path / "transforms.json", [f"{n}.dng" for n in names])
    assert detect_layout(tmp_path) == "transforms"
    ds = load_dataset(tmp_path)
    assert ds.kind == "raw" and ds.names() == names
    np.testing.assert_allclose(ds.poses.c2w, truth.c2w, atol=1e-12)
    np.testing.assert_allclose(ds.poses.intrinsics, truth.intrinsics)
    (tmp_path / "v1.dng").unlink()
    with pytest.raises(SceneError, match="has a pose but no file"):
        load_dataset(tmp_path)


def test_blender_test_split_is_held_out(tmp_path):
    from rawfield.imageio import write_image

    truth = _poses(["r_0", "r_1", "r_2"])
    for n in ("r_0", "r_1", "r_2"):
        write_image(tmp_path / f"{n}.png", np.full((H, W, 3), 128, np.uint8))
    to_transforms(truth.subset(["r_0", "r_1"]), tmp_path / "transforms_train.json", ["r_0.png", "r_1.png"])
    to_transforms(truth.subset(["r_0", "r_2"]), tmp_path / "transforms_test.json", ["r_0.png", "r_2.png"])
    ds = load_dataset(tmp_path)
    assert ds.names("train") == ["r_0", "r_1"] and ds.names("test") == ["test_r_0", "r_2"]
    frames = ds.burst()
    img = frames[0].normalised()
    assert tuple(img.shape) == (3, H, W) and frames.gains.tolist() == [1.0, 1.0]
    assert float(img.mean()) == pytest.approx(((128 / 255 + 0.055) / 1.055) ** 2.4, rel=1e-3)  # sRGB → linear


def _colmap_image_scene(root, n: int, ext: str) -> tuple[list[str], Poses]:
    """``root/images/NNN.ext`` (flat grey) and their COLMAP model in ``root/sparse/0``."""
    from rawfield.imageio import write_image

    names = [f"{i:03d}" for i in range(n)]
    truth = _poses(names)
    (root / "images").mkdir()
    for name in names:
        write_image(root / "images" / f"{name}.{ext}", np.full((H, W, 3), 90, np.uint8))
    to_colmap(truth, root / "sparse" / "0", [f"{name}.{ext}" for name in names])
    return names, truth


def test_colmap_and_llff_scenes_of_images(tmp_path):
    names, truth = _colmap_image_scene(tmp_path, 4, "jpg")
    assert detect_layout(tmp_path) == "colmap"
    ds = load_dataset(tmp_path)
    np.testing.assert_allclose(ds.poses.c2w, truth.c2w, atol=1e-9)
    assert ds.kind == "image" and ds.names() == names
    shutil.rmtree(tmp_path / "sparse")
    to_llff(truth, tmp_path / "poses_bounds.npy", near=1.0, far=5.0)
    assert detect_layout(tmp_path) == "llff"
    ds = load_dataset(tmp_path)  # LLFF's [down, right, back] axes back to OpenCV
    np.testing.assert_allclose(ds.poses.c2w, truth.c2w, atol=1e-12)
    np.testing.assert_allclose(ds.poses.intrinsics[:, 0], truth.intrinsics[:, 0])
    (tmp_path / "images" / "003.jpg").unlink()
    with pytest.raises(SceneError, match="4 poses for 3 images"):
        load_dataset(tmp_path)


def test_a_folder_without_a_layout_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(SceneError, match="no raw files and no scene layout"):
        load_dataset(tmp_path)


def test_beer_reads_as_colmap_and_as_llff(shared):
    beer = shared("multiview", "beer")
    assert detect_layout(beer) == "colmap"  # COLMAP is the source; LLFF's file is derived from it
    col, llff = load_dataset(beer), load_dataset(beer, "llff")
    assert col.kind == llff.kind == "image" and len(col.frames) == len(llff.frames) == 71
    assert col.names() == llff.names() and llff.poses.near > 0 and llff.poses.far > llff.poses.near


def test_scene_box_without_points_surrounds_what_the_cameras_see():
    """An object-centred capture without sparse points (a simulated burst's transforms.json): the
    box holds the point the cameras look at, not just the cameras; with near/far (LLFF) it holds
    every frustum between them."""
    from rawfield.sim.scenes import arc_cameras

    cams = arc_cameras(8, 64, 48)
    poses = Poses([str(i) for i in range(8)], np.stack([c.c2w for c in cams]), np.tile([64, 48], (8, 1)),
                  np.tile([cams[0].fx, cams[0].fy, 32, 24], (8, 1)), np.zeros((8, 4)))
    lo, hi = poses.bounds()
    assert np.all(lo < -1.0) and np.all(hi[[0, 2]] > 1.0)  # the tabletop (radius 1.3 about the origin) is inside
    poses.near, poses.far = 1.0, 4.0
    lo, hi = poses.bounds()
    for c in poses.c2w:  # the far centre of every frustum
        p = c[:, 3] + 4.0 * c[:, 2]
        assert np.all(p >= lo) and np.all(p <= hi)


def test_bench_scene_views_of_a_colmap_scene(tmp_path):
    from rawfield.bench.data import scene_views

    _colmap_image_scene(tmp_path, 6, "png")
    cams, imgs, tcams, timgs, aabb, name, _ = scene_views(32, 4, 2, tmp_path)
    assert len(cams) == 4 and len(tcams) == 2 and tuple(imgs[0].shape) == (3, 21, 32)
    assert cams[0].width == 32 and cams[0].fx == pytest.approx(40.0 * 32 / W)
    centres = np.stack([c.c2w[:, 3] for c in cams + tcams])  # normalised: the points within radius ~1
    assert np.linalg.norm(centres, axis=1).max() < 10 and aabb.shape == (2, 3)
