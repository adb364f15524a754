"""The RGB-D camera: pinhole intrinsics, MuJoCo offscreen rendering, sensor noise, back-projection.

Why these formulas (measured, see the field notes): MuJoCo's ``Renderer`` with depth rendering
enabled returns metric *planar* depth (distance along the optical axis), so back-projection is
the plain pinhole inverse. The principal point of a MuJoCo camera is the centre of the pixel grid,
``((W - 1) / 2, (H - 1) / 2)`` (``W / 2`` costs 0.7 px), and ``fx = fy = (H / 2) / tan(fovy / 2)``.
A MuJoCo camera looks down its ``-z`` with ``y`` up; the OpenCV convention (``z`` forward, ``y``
down) is ``cam_xmat @ diag(1, -1, -1)``. Everything here uses the OpenCV convention.
"""

from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: MuJoCo camera axes -> OpenCV camera axes.
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an image of ``width`` x ``height`` pixels (no distortion)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        vals = (self.fx, self.fy, self.cx, self.cy)
        if not all(math.isfinite(v) for v in vals) or self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"invalid intrinsics fx={self.fx} fy={self.fy} cx={self.cx} cy={self.cy}")

    @classmethod
    def from_fovy(cls, width: int, height: int, fovy_deg: float) -> CameraIntrinsics:
        """Intrinsics of a MuJoCo camera with vertical field of view ``fovy_deg``."""
        if not 0.0 < fovy_deg < 180.0:
            raise ValueError(f"fovy must be in (0, 180) degrees, got {fovy_deg}")
        f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    @classmethod
    def from_matrix(cls, K: Any, width: int, height: int) -> CameraIntrinsics:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"intrinsic matrix must be 3x3, got shape {K.shape}")
        return cls(width, height, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))

    @property
    def matrix(self) -> FloatArray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points_cam: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Pixel coordinates ``(u, v)`` of camera-frame points (z forward)."""
        z = points_cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * points_cam[:, 0] / z + self.cx
            v = self.fy * points_cam[:, 1] / z + self.cy
        return u, v


def backproject(
    depth: NDArray[Any], intrinsics: CameraIntrinsics, stride: int = 1
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Camera-frame points of every valid depth pixel, and their flat pixel indices.

    ``depth`` is planar metric depth (metres); 0, negative or non-finite means no return.
    ``stride`` > 1 subsamples rows and columns (faster, coarser).
    """
    d = np.asarray(depth)
    if d.ndim != 2 or d.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"depth image of shape {d.shape} where {(intrinsics.height, intrinsics.width)} is expected"
        )
    if stride < 1:
        raise ValueError("stride must be >= 1")
    rows = np.arange(0, d.shape[0], stride)
    cols = np.arange(0, d.shape[1], stride)
    sub = d[np.ix_(rows, cols)].astype(np.float64)
    valid = np.isfinite(sub) & (sub > 0.0)
    r, c = np.nonzero(valid)
    z = sub[r, c]
    v = rows[r].astype(np.float64)
    u = cols[c].astype(np.float64)
    pts = np.stack(
        [(u - intrinsics.cx) * z / intrinsics.fx, (v - intrinsics.cy) * z / intrinsics.fy, z], axis=1
    )
    flat = rows[r].astype(np.int64) * d.shape[1] + cols[c].astype(np.int64)
    return pts, flat


@dataclass(frozen=True)
class DepthNoise:
    """A real RGB-D sensor's depth errors: axial noise ``sigma = a * z**2`` and random dropout.

    Defaults follow a structured-light sensor: 2 mm at 1 m, 1 % of pixels without return.
    """

    sigma_at_1m: float = 0.002
    dropout: float = 0.01

    def __post_init__(self) -> None:
        if not (self.sigma_at_1m >= 0 and math.isfinite(self.sigma_at_1m)):
            raise ValueError("sigma_at_1m must be a finite non-negative number")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError("dropout must be in [0, 1)")

    def apply(self, depth: NDArray[np.float32], rng: np.random.Generator) -> NDArray[np.float32]:
        out = depth.astype(np.float64)
        valid = out > 0
        out[valid] += rng.normal(0.0, 1.0, size=int(valid.sum())) * self.sigma_at_1m * out[valid] ** 2
        out[rng.random(out.shape) < self.dropout] = 0.0
        return out.astype(np.float32)


def camera_pose_cv(model: Any, data: Any, camera: str) -> FloatArray:
    """4x4 pose of a MuJoCo camera in the world frame, OpenCV axes (z forward, y down)."""
    import mujoco

    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cid < 0:
        raise KeyError(f"no camera named {camera!r} in the model")
    T = np.eye(4)
    T[:3, :3] = np.asarray(data.cam_xmat[cid]).reshape(3, 3) @ MJ_TO_CV
    T[:3, 3] = data.cam_xpos[cid]
    return T


class MujocoRGBDCamera:
    """A fixed camera of a MuJoCo model rendered offscreen: RGB (uint8) and metric depth (float32).

    The renderer is created lazily (EGL context) and reused. Depth is rendered in its own pass:
    depth read back after an RGB pass is blended at outlines (field notes). Pixels that see
    nothing (beyond the far plane) get depth 0, like a real sensor's missing return.

    ``fast``: no shadows and no multisampling. With software OpenGL (no GPU here) an RGB render
    of the robot world costs ~0.8 s with shadows and 4x multisampling, ~75 ms without; neither
    changes the geometry or the colours perception uses. Calibration keeps multisampling (it
    helps sub-pixel corners).
    """

    def __init__(
        self,
        model: Any,
        camera: str,
        width: int = 640,
        height: int = 480,
        noise: DepthNoise | None = None,
        seed: int = 0,
        fast: bool = False,
    ) -> None:
        import mujoco

        os.environ.setdefault("MUJOCO_GL", "egl")
        self.model = model
        self.camera = camera
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.camera_id < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
            raise KeyError(f"no camera named {camera!r}; cameras in the model: {names}")
        if width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(
                f"{width}x{height} exceeds the model's offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight} "
                "(raise visual/global offwidth/offheight)"
            )
        self.width = width
        self.height = height
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        fovy = float(model.cam_fovy[self.camera_id])
        self.intrinsics = CameraIntrinsics.from_fovy(width, height, fovy)
        self.fast = fast
        self._renderer: Any = None
        self._owner = 0
        # Sites are markers, not matter: a camera never sees them.
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0
        self._far = float(model.vis.map.zfar * model.stat.extent)

    def _get_renderer(self) -> Any:
        import mujoco

        if self._renderer is not None and self._owner != threading.get_ident():
            raise RuntimeError(
                "this camera's OpenGL context belongs to another thread: render from the "
                "thread that first rendered, or close() the camera there first"
            )
        if self._renderer is None:
            self._owner = threading.get_ident()
            samples = int(self.model.vis.quality.offsamples)
            if self.fast:
                self.model.vis.quality.offsamples = 0
            try:
                self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
            finally:
                self.model.vis.quality.offsamples = samples
        return self._renderer

    def _update(self, data: Any) -> None:
        import mujoco

        r = self._renderer
        r.update_scene(data, camera=self.camera_id, scene_option=self._option)
        if self.fast:
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False

    def render_rgb(self, data: Any) -> NDArray[np.uint8]:
        r = self._get_renderer()
        r.disable_depth_rendering()
        r.disable_segmentation_rendering()
        self._update(data)
        return np.asarray(r.render(), dtype=np.uint8).copy()

    def render_depth(self, data: Any) -> NDArray[np.float32]:
        r = self._get_renderer()
        r.disable_segmentation_rendering()
        r.enable_depth_rendering()
        self._update(data)
        depth = np.asarray(r.render(), dtype=np.float32).copy()
        r.disable_depth_rendering()
        depth[~np.isfinite(depth) | (depth >= 0.999 * self._far)] = 0.0
        if self.noise is not None:
            depth = self.noise.apply(depth, self.rng)
        return depth

    def render_segmentation(self, data: Any) -> NDArray[np.int32]:
        """Geom id per pixel (-1 = nothing); ground truth for evaluation, never for detection."""
        r = self._get_renderer()
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        self._update(data)
        seg = np.asarray(r.render())
        r.disable_segmentation_rendering()
        ids = seg[..., 0].astype(np.int32)
        ids[seg[..., 1] != 5] = -1  # mjOBJ_GEOM = 5
        return ids

    def capture(self, data: Any) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """RGB and depth of the current simulation state."""
        return self.render_rgb(data), self.render_depth(data)

    def true_pose(self, data: Any) -> FloatArray:
        """The camera's pose in the world (OpenCV axes) from the simulator: ground truth."""
        return camera_pose_cv(self.model, data, self.camera)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
