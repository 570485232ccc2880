"""Poses: structure from motion on real photos and on a simulated raw burst with known cameras,
the importers (COLMAP, transforms.json, LLFF), normalisation, and the failure cases."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rawfield.capture.burst import Burst
from rawfield.capture.poses import Poses, estimate_poses, from_colmap, from_llff, from_transforms, load_poses, run_sfm
from rawfield.errors import PoseEstimationError


def _rotation_errors_deg(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Rotation error of each camera after the similarity that best aligns the camera centres
    (Umeyama 1991)."""
    x, y = est[:, :, 3], gt[:, :, 3]
    xc, yc = x - x.mean(0), y - y.mean(0)
    u, _, vt = np.linalg.svd(yc.T @ xc)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ d @ vt
    errs = []
    for e, g in zip(est, gt, strict=True):
        rel = (r @ e[:, :3]).T @ g[:, :3]
        errs.append(math.degrees(math.acos(np.clip((np.trace(rel) - 1) / 2, -1, 1))))
    return np.array(errs)


@pytest.mark.slow
def test_sacre_coeur_registers_with_subpixel_error(shared, tmp_path):
    folder = shared("multiview", "sacre_coeur")
    rec = run_sfm(folder, tmp_path, single_camera=False)  # photos from different cameras
    poses = from_colmap(tmp_path / "sparse" / "0")
    assert rec.num_reg_images() >= 8 and len(poses) == rec.num_reg_images()
    assert poses.stats["mean_reprojection_error_px"] < 1.0
    assert poses.points is not None and len(poses.points) > 500


@pytest.fixture(scope="module")
def simulated_burst(tmp_path_factory):
    from rawfield.sim.scenes import write_tabletop_burst

    folder = tmp_path_factory.mktemp("burst")
    _, cams, _ = write_tabletop_burst(folder, frames=10, width=320, height=240, iso=400)
    return folder, cams


def test_poses_from_simulated_raw_burst(simulated_burst, tmp_path):
    folder, cams = simulated_burst
    burst = Burst.from_folder(folder)
    poses = estimate_poses(burst, tmp_path)
    assert len(poses) == len(burst)  # every frame registered
    assert (tmp_path / "sparse" / "0" / "cameras.bin").is_file()
    assert len(list((tmp_path / "images").glob("*.png"))) == 10
    gt = np.stack([cams[burst.names.index(n)].c2w for n in poses.names])
    assert _rotation_errors_deg(poses.c2w, gt).max() < 2.0
    # one shared camera; its focal length is only loosely fixed by a narrow 54° arc (it trades off
    # against depth), so within 15% of the truth (previews at full size: same pixels)
    assert np.ptp(poses.intrinsics[:, 0]) < 1e-6
    assert poses.intrinsics[0, 0] == pytest.approx(cams[0].fx, rel=0.15)
    # normalisation: points within ~unit radius, cameras outside, near < far
    n = poses.normalised()
    r = np.linalg.norm(n.points - np.median(n.points, 0), axis=1)
    assert np.percentile(r, 95) == pytest.approx(1.0, rel=1e-6)
    assert 0 < n.near < n.far
    assert _rotation_errors_deg(n.c2w, gt).max() < 2.0  # a similarity changes no rotation error
    n.save(tmp_path / "poses.json")
    back = load_poses(tmp_path / "poses.json")
    np.testing.assert_allclose(back.c2w, n.c2w)
    assert back.names == n.names


def test_textureless_burst_fails_clearly(tmp_path):
    from rawfield.capture.dng import write_dng

    for i in range(4):
        write_dng(tmp_path / f"flat_{i}.dng", np.full((120, 160), 4000, np.uint16), black_level=512,
                  white_level=16383, exposure_time=0.01, iso=100)
    with pytest.raises(PoseEstimationError, match=r"registered 0 of 4 frames; not registered: flat_0"):
        estimate_poses(Burst.from_folder(tmp_path), tmp_path / "work")


def test_too_few_frames(tmp_path):
    from rawfield.capture.dng import write_dng

    for i in range(2):
        write_dng(tmp_path / f"f{i}.dng", np.full((32, 32), 600, np.uint16), black_level=512, white_level=16383)
    with pytest.raises(PoseEstimationError, match="2 frame.*at least 3"):
        estimate_poses(Burst.from_folder(tmp_path), tmp_path / "work")


def test_lego_transforms_importer(shared):
    poses = from_transforms(shared("multiview", "lego", "transforms_train.json"))
    meta = json.loads(shared("multiview", "lego", "transforms_train.json").read_text())
    assert len(poses) == len(meta["frames"]) == 100
    fov = 2 * math.atan(0.5 * poses.sizes[0][0] / poses.intrinsics[0, 0])
    assert fov == pytest.approx(meta["camera_angle_x"], rel=1e-9)
    assert tuple(poses.sizes[0]) == (800, 800)
    # OpenCV forward axis = −(Blender's camera z): cameras look at the origin
    c = poses.c2w[0]
    assert float(c[:, 2] @ (-c[:, 3] / np.linalg.norm(c[:, 3]))) > 0.9


def test_transforms_with_missing_images_warns_and_skips(tmp_path):
    from rawfield.imageio import write_image

    write_image(tmp_path / "a.png", np.zeros((6, 8, 3), np.uint8))
    frames = [{"file_path": "a", "transform_matrix": np.eye(4).tolist()},
              {"file_path": "missing", "transform_matrix": np.eye(4).tolist()}]
    (tmp_path / "transforms.json").write_text(json.dumps({"fl_x": 10.0, "frames": frames, "k1": 0.1}))
    with pytest.warns(UserWarning, match="1 frame.*skipped.*missing"):
        poses = from_transforms(tmp_path)
    assert poses.names == ["a"] and tuple(poses.sizes[0]) == (8, 6)
    np.testing.assert_allclose(poses.intrinsics[0], [10, 10, 4, 3])
    assert poses.distortion[0, 0] == 0.1
    np.testing.assert_allclose(poses.c2w[0][:, :3], np.diag([1.0, -1.0, -1.0]))  # OpenGL → OpenCV


def test_llff_importer_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    from scipy.spatial.transform import Rotation

    c2w = np.concatenate([Rotation.random(5, random_state=1).as_matrix(), rng.normal(size=(5, 3, 1))], -1)
    # LLFF stores [down, right, back] columns plus (h, w, f)
    right, down, fwd, t = c2w[..., 0], c2w[..., 1], c2w[..., 2], c2w[..., 3]
    hwf = np.tile([[480.0], [640.0], [500.0]], (5, 1, 1))
    m = np.concatenate([np.stack([down, right, -fwd, t], -1), hwf], -1)
    pb = np.concatenate([m.reshape(5, 15), np.tile([1.0, 10.0], (5, 1))], 1)
    np.save(tmp_path / "poses_bounds.npy", pb)
    poses = from_llff(tmp_path / "poses_bounds.npy")
    np.testing.assert_allclose(poses.c2w, c2w, atol=1e-12)
    np.testing.assert_allclose(poses.intrinsics[0], [500, 500, 320, 240])
    assert poses.near == pytest.approx(0.9) and poses.far == pytest.approx(11.0)
    assert isinstance(load_poses(tmp_path), Poses)


def test_camera_rescales_intrinsics():
    p = Poses(["a"], np.eye(4)[None, :3], np.array([[640, 480]]), np.array([[500.0, 500.0, 320.0, 240.0]]),
              np.zeros((1, 4)))
    c = p.camera(0, 320, 240)
    assert (c["fx"], c["cx"], c["cy"]) == (250.0, 160.0, 120.0)


def test_bracketed_burst_previews_match_and_register(tmp_path):
    """A burst alternating two exposures (one stop apart): relative exposures come from the raws'
    shutter/ISO, previews are exposure-normalised (same brightness), and every frame registers."""
    from rawfield.capture.poses import make_previews
    from rawfield.imageio import read_image
    from rawfield.sim.scenes import write_tabletop_burst

    write_tabletop_burst(tmp_path / "raws", frames=8, iso=400, bracket=True)
    burst = Burst.from_folder(tmp_path / "raws")
    np.testing.assert_allclose(burst.gains, [1.0, 0.5] * 4, rtol=1e-3)
    previews = make_previews(burst, tmp_path / "prev")
    means = [read_image(p)[0].mean() for p in previews]
    assert max(means) / min(means) < 1.1  # without the normalisation every other frame is a stop darker
    assert len(estimate_poses(burst, tmp_path / "work")) == 8


def test_llff_and_colmap_readings_of_the_beer_capture_agree(shared):
    """The real phone capture in LLFF layout with its COLMAP model (../shared/data/multiview/beer):
    after a similarity alignment of the camera centres, rotations agree within 0.5° and centres
    within 1% of the capture's radius. (Their focal lengths differ by up to 4.3% on some frames: the
    two files of the capture disagree there, which the pose test does not depend on.)"""
    from rawfield.capture.poses import from_colmap, from_llff

    beer = shared("multiview", "beer")
    llff, colmap = from_llff(beer / "poses_bounds.npy"), from_colmap(beer / "sparse" / "0")
    assert sorted(llff.names) == sorted(colmap.names) and len(colmap) == 71
    idx = [llff.names.index(n) for n in colmap.names]
    r_l, t_l = llff.c2w[idx, :, :3], llff.c2w[idx, :, 3]
    r_c, t_c = colmap.c2w[:, :, :3], colmap.c2w[:, :, 3]
    mu_c, mu_l = t_c.mean(0), t_l.mean(0)
    u, sv, vt = np.linalg.svd((t_l - mu_l).T @ (t_c - mu_c) / len(t_c))  # Umeyama 1991
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ d @ vt
    scale = np.trace(np.diag(sv) @ d) / (t_c - mu_c).var(0).sum()
    centres = scale * (t_c - mu_c) @ rot.T + mu_l
    radius = np.linalg.norm(t_l - mu_l, axis=1).max()
    assert np.linalg.norm(centres - t_l, axis=1).max() <= 0.01 * radius
    cos = [(np.trace(a.T @ (rot @ b)) - 1) / 2 for a, b in zip(r_l, r_c, strict=True)]
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() <= 0.5
    np.testing.assert_allclose(llff.intrinsics[idx], colmap.intrinsics, rtol=0.05)
