"""Perception's pipeline driven through the CameraSource seam by a plain numpy frame source.

``NumpyFrameSource`` is a stand-in for a camera (no simulator, no renderer): it ray-casts a
table plane and an axis-aligned box in numpy and returns the planar depth and a colour image.
What perception finds in those frames is scored against the box it was given.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from services.perception.calibration import CameraCalibration
from services.perception.camera import CameraIntrinsics
from services.perception.source import CameraSource, Frame
from services.perception.system import PerceptionSystem

#: the work cell's side camera (as the simulated one stands): position, looking at a table point
CAMERA_POS = np.array([0.55, -1.05, 0.70])
LOOK_AT = np.array([0.55, 0.0, 0.05])
TABLE_X, TABLE_Y = (-0.35, 1.05), (-0.8, 0.8)


def camera_in_base() -> NDArray[np.float64]:
    """4x4 pose of the camera, OpenCV axes (z forward, y down)."""
    z = LOOK_AT - CAMERA_POS
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = CAMERA_POS
    return T


class NumpyFrameSource:
    """A CameraSource stand-in: frames ray-cast in numpy (a table, optionally one box on it)."""

    def __init__(self, box: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None) -> None:
        self._intrinsics = CameraIntrinsics.from_fovy(320, 240, 45.0)
        self.box = box  # (lo, hi) corners in the base frame
        self.reads = 0
        self._connected = False

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    def read(self) -> Frame:
        if not self._connected:
            raise RuntimeError("NumpyFrameSource is not connected")
        t0 = time.perf_counter()
        K = self._intrinsics
        u, v = np.meshgrid(np.arange(K.width, dtype=float), np.arange(K.height, dtype=float))
        rays_cam = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], axis=-1)
        T = camera_in_base()
        rays = rays_cam @ T[:3, :3].T  # base-frame directions with unit camera-z: t is planar depth
        o = T[:3, 3]
        depth = np.full(u.shape, np.inf)
        rgb = np.zeros((*u.shape, 3), dtype=np.uint8)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_table = -o[2] / rays[..., 2]
            hit = o + t_table[..., None] * rays
            on_table = (t_table > 0) & (hit[..., 0] >= TABLE_X[0]) & (hit[..., 0] <= TABLE_X[1])
            on_table &= (hit[..., 1] >= TABLE_Y[0]) & (hit[..., 1] <= TABLE_Y[1])
            depth[on_table] = t_table[on_table]
            rgb[on_table] = (158, 128, 97)
            if self.box is not None:
                lo, hi = self.box
                t1, t2 = (lo - o) / rays, (hi - o) / rays
                t_near = np.minimum(t1, t2).max(axis=-1)
                t_far = np.maximum(t1, t2).min(axis=-1)
                in_box = (t_far >= t_near) & (t_near > 0) & (t_near < depth)
                depth[in_box] = t_near[in_box]
                rgb[in_box] = (200, 40, 30)
        depth[~np.isfinite(depth)] = 0.0
        self.reads += 1
        return Frame(rgb, depth.astype(np.float32), K, time.time(), (time.perf_counter() - t0) * 1e3)


def system_for(source: NumpyFrameSource) -> PerceptionSystem:
    cal = CameraCalibration(intrinsics=source.intrinsics, camera_in_base=camera_in_base())
    return PerceptionSystem(source, cal, [])


def test_the_numpy_stand_in_is_a_camera_source() -> None:
    source = NumpyFrameSource()
    assert isinstance(source, CameraSource)
    source.connect()
    frame = source.read()
    # the table fills the lower image: its depth there is the plane's (camera 0.70 m above it)
    assert frame.depth.shape == (240, 320) and frame.rgb.shape == (240, 320, 3)
    assert 0.7 < float(frame.depth[-1, 160]) < 1.2 and float(frame.depth[0, 160]) == 0.0


def test_a_bare_table_read_through_the_seam_holds_no_object() -> None:
    source = NumpyFrameSource()
    source.connect()
    system = system_for(source)
    cap = system.capture()
    assert source.reads == 1
    frame = source.read()  # the source is deterministic: the image is the frame that was read
    np.testing.assert_array_equal(cap.image.rgb, frame.rgb)
    assert cap.detections == [] and cap.scene.objects == []
    assert cap.image.depth.shape == (240, 320) and abs(cap.scene.stamp - time.time()) < 60.0


def test_a_box_read_through_the_seam_is_found_where_it_stands() -> None:
    centre, size = np.array([0.55, 0.05]), np.array([0.10, 0.16, 0.12])
    lo = np.r_[centre - size[:2] / 2, 0.0]
    hi = np.r_[centre + size[:2] / 2, size[2]]
    source = NumpyFrameSource(box=(lo, hi))
    source.connect()
    cap = system_for(source).capture()
    assert len(cap.detections) == 1, cap.detections
    (det,) = cap.detections
    # no model in the library is a red 10 x 16 x 12 cm box: reported unknown, never a wrong name
    assert det.object_class == "unknown", det.object_class
    # an unknown thing is posed at what the camera sees of it (here the face towards the camera
    # and the top): on the table, inside the box's footprint, as tall as the box
    assert abs(float(det.pose[0]) - centre[0]) < 0.01, det.pose
    assert lo[1] - 0.005 <= float(det.pose[1]) <= hi[1], det.pose
    assert abs(float(det.pose[2])) < 0.005, det.pose
    assert abs(float(det.size[2]) - size[2]) < 0.01, det.size
    assert cap.scene.objects[0].name == det.name
