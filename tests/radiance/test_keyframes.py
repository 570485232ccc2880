"""Keyframed camera paths (rawfield.radiance.keyframes): through every keyframe, smooth, checked files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rawfield.errors import InvalidInputError
from rawfield.radiance.keyframes import CameraPath, Keyframe, frame_times, interpolate, load_path


def _key(t: float, yaw_deg: float, pos, **look) -> Keyframe:
    r = Rotation.from_euler("yx", [yaw_deg, 0.3 * yaw_deg], degrees=True).as_matrix()
    return Keyframe(np.concatenate([r, np.asarray(pos, float)[:, None]], 1), 64, 48, 50.0, 50.0, 32.0, 24.0,
                    time=t, **look)


@pytest.fixture
def path() -> CameraPath:
    keys = [_key(0.0, 0, [0, 0, 0], ev=0.0, focus=2.0, aperture=0.0, white_balance=5000.0),
            _key(1.0, 30, [1, 0, 0.5], ev=1.0, focus=4.0, aperture=0.02, white_balance=3000.0),
            _key(2.5, -20, [2, 0.5, 0], ev=-1.0, focus=1.0, aperture=0.01, white_balance=6500.0),
            _key(3.0, 10, [3, 0, 0], ev=0.5, focus=3.0, aperture=0.0, white_balance=5500.0)]
    return CameraPath(keys, fps=40.0)


def test_the_path_passes_through_every_keyframe(path):
    got = interpolate(path, np.array([k.time for k in path.keyframes]))
    for k, f in zip(path.keyframes, got, strict=True):
        np.testing.assert_allclose(f.camera.c2w, k.c2w, atol=1e-9)
        assert f.ev == pytest.approx(k.ev) and f.focus == pytest.approx(k.focus)
        assert f.aperture == pytest.approx(k.aperture) and f.white_balance == pytest.approx(k.white_balance)
        assert (f.camera.fx, f.camera.cx) == pytest.approx((k.fx, k.cx))
    times = frame_times(path)
    assert len(times) == 120 and times[0] == 0.0 and times[-1] == pytest.approx(3.0)  # fps × seconds
    assert len(frame_times(path, fps=10, seconds=2)) == 20


def _angular_velocity(frames) -> np.ndarray:
    rs = Rotation.from_matrix(np.stack([f.camera.c2w[:, :3] for f in frames]))
    return (rs[:-1].inv() * rs[1:]).as_rotvec()  # per-frame rotation vectors


def test_rotation_is_smooth_where_piecewise_slerp_kinks(path):
    """Bounded angular acceleration: the spline's per-frame change of angular velocity stays a small fraction
    of the velocity, where slerping keyframe to keyframe jumps at each keyframe."""
    from scipy.spatial.transform import Slerp

    t = frame_times(path)
    frames = interpolate(path, t)
    w = _angular_velocity(frames)
    acc = np.linalg.norm(np.diff(w, axis=0), axis=1)
    speed = np.linalg.norm(w, axis=1).max()
    assert acc.max() < 0.1 * speed
    keys = Rotation.from_matrix(np.stack([k.c2w[:, :3] for k in path.keyframes]))
    slerp = Slerp([k.time for k in path.keyframes], keys)(t)
    ws = (slerp[:-1].inv() * slerp[1:]).as_rotvec()
    assert np.linalg.norm(np.diff(ws, axis=0), axis=1).max() > 3 * acc.max()
    pos = np.stack([f.camera.c2w[:, 3] for f in frames])
    step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert np.abs(np.diff(step)).max() < 0.1 * step.max()  # positions: no kinks either


def test_scalars_stay_between_their_keyframes_and_focus_moves_in_disparity(path):
    frames = interpolate(path, frame_times(path))
    ev = np.array([f.ev for f in frames])
    assert ev.min() >= -1.0 - 1e-9 and ev.max() <= 1.0 + 1e-9  # monotone cubics: no overshoot
    focus = np.array([f.focus for f in frames])
    assert focus.min() >= 1.0 - 1e-9 and focus.max() <= 4.0 + 1e-9
    two = CameraPath(path.keyframes[:2])
    mid = interpolate(two, np.array([0.5]))[0]
    assert mid.focus == pytest.approx(1 / (0.5 / 2.0 + 0.5 / 4.0))  # halfway in disparity (2.67), not 3
    assert mid.white_balance == pytest.approx(1e6 / (0.5e6 / 5000 + 0.5e6 / 3000))  # halfway in mired


def test_path_files_round_trip_and_bad_ones_name_the_problem(path, tmp_path):
    f = path.save(tmp_path / "p.json")
    back = load_path(f)
    assert len(back.keyframes) == 4 and back.fps == 40.0
    np.testing.assert_allclose(back.keyframes[2].c2w, path.keyframes[2].c2w)
    doc = json.loads(f.read_text())
    cases = {"times must increase": lambda d: d["keyframes"][1].update(time=5.0),
             "rigid": lambda d: d["keyframes"][0].update(c2w=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]),
             "null on some": lambda d: d["keyframes"][0].update(focus=None),
             "keyframe 3": lambda d: d["keyframes"][3].pop("fx"),
             "no keyframes": lambda d: d.update(keyframes=[])}
    for why, edit in cases.items():
        d = json.loads(json.dumps(doc))
        edit(d)
        (tmp_path / "bad.json").write_text(json.dumps(d))
        with pytest.raises(InvalidInputError, match=why) as e:
            load_path(tmp_path / "bad.json")
        assert "bad.json" in str(e.value.path)
    with pytest.raises(InvalidInputError, match="not found"):
        load_path(tmp_path / "missing.json")


def test_the_viewers_camera_is_the_runs_opencv_camera(tmp_path):
    """viser's camera state (wxyz, position, vertical fov) → the render camera: the same c2w and square-pixel
    intrinsics a keyframe records; and ``rawfield view`` on a folder without a trained run is a typed error."""
    pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")
    from typer.testing import CliRunner

    from rawfield.cli import app
    from rawfield.workflows.viewer import browser_camera

    k = _key(0.0, 25, [0.3, -0.2, 1.0])
    x, y, z, w = Rotation.from_matrix(k.c2w[:, :3]).as_quat()
    fov = 2 * np.arctan(0.5 * k.height / k.fy)
    cam = browser_camera(k.c2w[:, 3], (w, x, y, z), fov, k.width, k.height)
    np.testing.assert_allclose(cam.c2w, k.c2w, atol=1e-9)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == pytest.approx((k.fx, k.fy, k.width / 2, k.height / 2))
    res = CliRunner().invoke(app, ["view", str(tmp_path), "--port", "0"])
    assert res.exit_code == 1 and "not a run folder" in res.output and "rawfield train" in res.output
