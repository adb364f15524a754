"""The part of the table the camera cannot see, from the depth image alone (``occlusion.py``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from services.perception.camera import CameraIntrinsics
from services.perception.occlusion import hidden_table
from services.perception.segmentation import Workspace

INTR = CameraIntrinsics(320, 240, 290.0, 290.0, 159.5, 119.5)


def camera_looking_down_the_table() -> np.ndarray:
    """A camera 0.7 m above the table at y = -1.05, looking along +y and 30 degrees down."""
    a = np.radians(30.0)
    # OpenCV axes in the base frame: x right (= base x), y down, z forward
    z = np.array([0.0, np.cos(a), -np.sin(a)])
    x = np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, [0.55, -1.05, 0.7]
    return T


def table_depth(T: np.ndarray) -> np.ndarray:
    """Planar depth of the bare table plane z = 0 seen by camera ``T``."""
    u, v = np.meshgrid(np.arange(INTR.width), np.arange(INTR.height))
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u, float)], -1)
    rz = rays @ T[2, :3]
    return np.where(rz < 0, -T[2, 3] / rz, 0.0).astype(np.float32)


WS = Workspace(x=(0.3, 0.8), y=(-0.4, 0.4))


def test_a_bare_table_with_sensor_dropout_has_nothing_hidden() -> None:
    T = camera_looking_down_the_table()
    depth = table_depth(T)
    rng = np.random.default_rng(0)
    depth[rng.random(depth.shape) < 0.01] = 0.0  # 1 % dropout
    h = hidden_table(depth, INTR, T, np.eye(4), WS, stride=2)
    assert h.regions == () and h.fraction == 0.0
    assert 0.3 < h.area_in_view <= 0.5 * 0.8 + 1e-9


def test_pixels_without_return_hide_the_table_behind_them_and_are_the_robot() -> None:
    T = camera_looking_down_the_table()
    depth = table_depth(T)
    depth[60:120, 100:200] = 0.0  # self-filtered arm pixels
    h = hidden_table(depth, INTR, T, np.eye(4), WS, stride=2)
    assert len(h.regions) == 1 and h.regions[0].by == ("robot",)
    r = h.regions[0]
    # where those pixels' rays meet the table: ground truth from the same geometry
    v, u = np.mgrid[60:120, 100:200]
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u, float)], -1)
    d = rays @ T[:3, :3].T
    t = -T[2, 3] / d[..., 2]
    pts = T[:3, 3] + t[..., None] * d
    inside = (pts[..., 0] >= WS.x[0]) & (pts[..., 0] <= WS.x[1]) & (pts[..., 1] <= WS.y[1])
    lo, hi = pts[inside][:, :2].min(axis=0), pts[inside][:, :2].max(axis=0)
    assert np.all(np.abs(np.array(r.lo) - lo) < 0.02) and np.all(np.abs(np.array(r.hi) - hi) < 0.02)
    assert 0.05 < h.fraction < 0.6


def test_the_demo_tin_behind_the_cracker_box_lies_in_a_hidden_region(calibration_file: Path) -> None:
    """Turn 3 of the demo (layout box_cans, seed 2): the tin at (0.50, 0.31) is not seen at all —
    not hidden by the arm but straight behind the 21 cm cracker box — and the scene says that
    the table there is hidden, behind an object."""
    from services.perception.calibration import load_calibration
    from services.perception.system import PerceptionSystem
    from services.sim.camera import SimulatedCamera
    from services.sim.layouts import lay_out

    cam = SimulatedCamera()
    try:
        system = PerceptionSystem(cam, load_calibration(calibration_file))
        truth = lay_out(cam.world, None, "box_cans", np.random.default_rng(2))
        cap = system.capture()
    finally:
        cam.disconnect()
    tin = truth["potted_meat_can"]
    assert abs(tin[0] - 0.50) < 0.01 and abs(tin[1] - 0.31) < 0.01
    assert not any(np.hypot(*(d.pose[:2] - tin[:2])) < 0.05 for d in cap.detections)
    hidden = cap.scene.hidden
    assert hidden is not None and 0.02 < hidden.fraction < 0.4
    holding = [r for r in hidden.regions if r.lo[0] <= tin[0] <= r.hi[0] and r.lo[1] <= tin[1] <= r.hi[1]]
    assert holding and "object" in holding[0].by and holding[0].area > 0.006
    # the box and the coffee can, both seen, are still posed
    assert {d.object_class for d in cap.detections} == {"cracker_box", "master_chef_can"}
