"""Camera model: intrinsics, metric depth against ray casting, back-projection, noise, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.perception.camera import CameraIntrinsics, DepthNoise, backproject
from services.sim.camera import MujocoRGBDCamera
from services.sim.tabletop import build_tabletop, yaw_pose


def test_intrinsics_follow_the_mujoco_pinhole() -> None:
    K = CameraIntrinsics.from_fovy(640, 480, 45.0)
    assert K.fx == pytest.approx(240.0 / math.tan(math.radians(22.5)))
    assert (K.cx, K.cy) == (319.5, 239.5)
    u, v = K.project(np.array([[0.1, -0.05, 1.0]]))
    assert u[0] == pytest.approx(319.5 + 0.1 * K.fx) and v[0] == pytest.approx(239.5 - 0.05 * K.fy)


def test_rendered_depth_backprojects_onto_the_ray_cast_surface() -> None:
    import mujoco

    model, data = build_tabletop([("cracker_box", yaw_pose(0.55, 0.0, 0.0, 0.3))])
    cam = MujocoRGBDCamera(model, "side_camera")
    try:
        depth = cam.render_depth(data)
        pts, flat = backproject(depth, cam.intrinsics)
        T = cam.true_pose(data)
        world = pts @ T[:3, :3].T + T[:3, 3]
        rng = np.random.default_rng(0)
        errs = []
        geomid = np.array([-1], dtype=np.int32)
        for i in rng.choice(len(pts), 200, replace=False):
            direction = world[i] - T[:3, 3]
            dist = np.linalg.norm(direction)
            hit = mujoco.mj_ray(model, data, T[:3, 3], direction / dist, None, 1, -1, geomid)
            if hit >= 0:
                errs.append(abs(hit - dist))
    finally:
        cam.close()
    assert len(errs) > 150
    assert np.percentile(errs, 95) < 1e-3  # back-projected pixels lie on the surface the ray hits (<1 mm)


def test_backprojection_inverts_projection() -> None:
    K = CameraIntrinsics.from_fovy(64, 48, 60.0)
    depth = np.full((48, 64), 0.8, dtype=np.float32)
    depth[0, 0] = 0.0  # no return
    depth[1, 1] = np.nan
    pts, flat = backproject(depth, K)
    assert len(pts) == 64 * 48 - 2 and 0 not in flat
    u, v = K.project(pts)
    assert np.allclose(u, flat % 64) and np.allclose(v, flat // 64)


def test_depth_noise_grows_with_distance_and_drops_pixels() -> None:
    rng = np.random.default_rng(0)
    noise = DepthNoise(sigma_at_1m=0.002, dropout=0.05)
    near = noise.apply(np.full((200, 200), 0.5, np.float32), rng)
    far = noise.apply(np.full((200, 200), 1.5, np.float32), rng)
    assert abs((near == 0).mean() - 0.05) < 0.01
    sn, sf = near[near > 0].std(), far[far > 0].std()
    assert sn == pytest.approx(0.002 * 0.25, rel=0.1) and sf == pytest.approx(0.002 * 2.25, rel=0.1)


def test_bad_camera_input_fails_clearly() -> None:
    with pytest.raises(ValueError, match="fovy"):
        CameraIntrinsics.from_fovy(640, 480, 0.0)
    with pytest.raises(ValueError, match="intrinsics"):
        CameraIntrinsics(640, 480, float("nan"), 500.0, 320.0, 240.0)
    with pytest.raises(ValueError, match="depth image of shape"):
        backproject(np.zeros((10, 10)), CameraIntrinsics.from_fovy(640, 480, 45.0))
    with pytest.raises(ValueError, match="dropout"):
        DepthNoise(dropout=1.5)
    model, _ = build_tabletop([])
    with pytest.raises(KeyError, match="side_camera"):
        MujocoRGBDCamera(model, "no_such_camera")
    with pytest.raises(ValueError, match="offscreen buffer"):
        MujocoRGBDCamera(model, "side_camera", width=4000, height=3000)
