"""Eye-to-hand calibration of the fixed camera: intrinsics and the camera pose in the robot base frame.

As in the thesis (4.1.1), a chessboard is fixed to the end-effector, the arm moves through a set
of poses, and at each the camera takes an image while the robot reports its end-effector pose
from the joint encoders (forward kinematics). From the images alone, ``cv2.calibrateCamera``
gives the intrinsics and each view's board pose in the camera; OpenCV's hand-eye solver
(``cv2.calibrateHandEye`` with base-to-gripper inputs, the eye-to-hand form) gives the camera
pose in the base frame. A final bundle adjustment refines intrinsics, camera pose and the board's
mounting on the hand together by minimising the corner reprojection error.

Why distortion is fixed to zero (measured, docs/perception.md): the simulated camera is an ideal
pinhole; fitting the full distortion model from 15 views invents k3 ≈ −0.37 and costs up to 4 mm
across the workspace (13 mm with image noise), fixing it gives ≤ 0.7 mm. A real lens would need
the distortion terms; :class:`HandEyeCalibrator` takes ``fit_distortion=True`` for that.

The calibration is saved as YAML (:func:`save_calibration`); the perception service loads it.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from services.perception.camera import CameraIntrinsics
from shared.geometry import invert_transform, matrix_to_pose, pose_to_matrix, rotation_angle

FloatArray = NDArray[np.float64]

CALIBRATION_KIND = "skillweave.camera_calibration"
CALIBRATION_VERSION = 1


class CalibrationError(RuntimeError):
    """Calibration could not be done (too few views, degenerate motion, unreadable file)."""


# ---------------------------------------------------------------------------------------
# Chessboard detection
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Chessboard:
    """A chessboard of ``cols × rows`` squares of ``square`` m; the first square (corner side) is dark.

    Inner corners are ``(cols-1) × (rows-1)``; board frame as in the robot world's
    ``CheckerboardSpec``: squares span x and y, first inner corner at
    ``(-(cols/2-1)·square, -(rows/2-1)·square, 0)``, corners row-major along x.
    """

    cols: int = 10
    rows: int = 7
    square: float = 0.025

    @property
    def pattern(self) -> tuple[int, int]:
        return (self.cols - 1, self.rows - 1)

    def object_points(self) -> FloatArray:
        xs = (np.arange(1, self.cols) - self.cols / 2) * self.square
        ys = (np.arange(1, self.rows) - self.rows / 2) * self.square
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)

    def detect(self, rgb: NDArray[np.uint8]) -> FloatArray | None:
        """Sub-pixel inner corners ``(N, 2)`` in the board's own order, or ``None`` if not found.

        OpenCV returns the grid in an order of its own choosing: rows may run either way (a
        mirror) and the grid may start from either end (a half turn). The mirror is undone by
        requiring a right-handed board frame whose +z faces the camera; the half turn by the
        colour of the square diagonally outside the first corner, which is dark on this board
        (and light outside the last), compared with its neighbour along the row.
        """
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"expected an (H, W, 3) image, got {rgb.shape}")
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        ok, corners = cv2.findChessboardCorners(gray, self.pattern, flags=flags)
        if not ok:
            return None
        corners = cv2.cornerSubPix(
            gray, corners, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
        )
        nx, ny = self.pattern
        g = corners.reshape(ny, nx, 2).astype(np.float64)
        a, b = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
        if a[0] * b[1] - a[1] * b[0] > 0:  # left-handed in the image: rows run the other way
            g = g[::-1].copy()
        a, b = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
        outside = g[0, 0] - 0.5 * (a + b)  # the corner square beyond the first corner
        beside = g[0, 0] + 0.5 * (a - b)  # its neighbour along the first row: the other colour

        def level(p: FloatArray) -> int:
            u = int(np.clip(round(p[0]), 0, gray.shape[1] - 1))
            v = int(np.clip(round(p[1]), 0, gray.shape[0] - 1))
            return int(gray[v, u])

        if level(outside) > level(beside):  # the light end: start from the other corner
            g = g[::-1, ::-1].copy()
        return g.reshape(-1, 2)


# ---------------------------------------------------------------------------------------
# The result
# ---------------------------------------------------------------------------------------


@dataclass
class CameraCalibration:
    """What the perception service needs to turn pixels into base-frame points."""

    intrinsics: CameraIntrinsics
    camera_in_base: FloatArray  # 4x4, OpenCV camera axes
    distortion: FloatArray = field(default_factory=lambda: np.zeros(5))
    board_in_hand: FloatArray | None = None  # 4x4, the board's mounting found by the calibration
    reprojection_rms_px: float = math.nan
    n_views: int = 0
    method: str = ""
    camera: str = ""
    created: str = ""
    truth_error: dict[str, float] | None = None  # against the simulator's true camera pose

    def error_to(self, true_camera_in_base: FloatArray) -> dict[str, float]:
        """Translation (mm) and rotation (deg) error against a true camera pose."""
        t = float(np.linalg.norm(self.camera_in_base[:3, 3] - true_camera_in_base[:3, 3])) * 1e3
        r = math.degrees(float(rotation_angle(self.camera_in_base[:3, :3], true_camera_in_base[:3, :3])))
        return {"translation_mm": t, "rotation_deg": r}

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "kind": CALIBRATION_KIND,
            "version": CALIBRATION_VERSION,
            "camera": self.camera,
            "created": self.created,
            "width": self.intrinsics.width,
            "height": self.intrinsics.height,
            "K": self.intrinsics.matrix.tolist(),
            "distortion": [float(x) for x in self.distortion],
            "camera_in_base": [float(x) for x in matrix_to_pose(self.camera_in_base)],
            "reprojection_rms_px": float(self.reprojection_rms_px),
            "n_views": int(self.n_views),
            "method": self.method,
        }
        if self.board_in_hand is not None:
            d["board_in_hand"] = [float(x) for x in matrix_to_pose(self.board_in_hand)]
        if self.truth_error is not None:
            d["truth_error"] = {k: float(v) for k, v in self.truth_error.items()}
        return d

    @classmethod
    def from_dict(cls, d: Any, source: str = "calibration") -> CameraCalibration:
        if not isinstance(d, dict):
            raise CalibrationError(f"{source}: expected a mapping, got {type(d).__name__}")
        if d.get("kind") != CALIBRATION_KIND:
            raise CalibrationError(
                f"{source}: not a camera calibration (kind {d.get('kind')!r}, expected {CALIBRATION_KIND!r})"
            )
        if d.get("version") != CALIBRATION_VERSION:
            raise CalibrationError(
                f"{source}: calibration version {d.get('version')!r} is not supported "
                f"(expected {CALIBRATION_VERSION})"
            )
        missing = [k for k in ("width", "height", "K", "camera_in_base") if k not in d]
        if missing:
            raise CalibrationError(f"{source}: missing {', '.join(missing)}")
        try:
            K = np.asarray(d["K"], dtype=np.float64)
            pose = np.asarray(d["camera_in_base"], dtype=np.float64)
            dist = np.asarray(d.get("distortion", [0.0] * 5), dtype=np.float64)
            width, height = int(d["width"]), int(d["height"])
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"{source}: malformed numbers: {exc}") from None
        if K.shape != (3, 3) or pose.shape != (7,):
            raise CalibrationError(
                f"{source}: K must be 3x3 and camera_in_base 7 numbers (got {K.shape} and {pose.shape})"
            )
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(pose)) and np.all(np.isfinite(dist))):
            raise CalibrationError(f"{source}: NaN or infinite values")
        if np.linalg.norm(pose[3:]) < 1e-6:
            raise CalibrationError(f"{source}: camera_in_base has a zero quaternion")
        try:
            intr = CameraIntrinsics.from_matrix(K, width, height)
        except ValueError as exc:
            raise CalibrationError(f"{source}: {exc}") from None
        bih = d.get("board_in_hand")
        return cls(
            intrinsics=intr,
            camera_in_base=pose_to_matrix(pose),
            distortion=dist,
            board_in_hand=pose_to_matrix(np.asarray(bih, dtype=np.float64)) if bih is not None else None,
            reprojection_rms_px=float(d.get("reprojection_rms_px", math.nan)),
            n_views=int(d.get("n_views", 0)),
            method=str(d.get("method", "")),
            camera=str(d.get("camera", "")),
            created=str(d.get("created", "")),
            truth_error=d.get("truth_error"),
        )


def save_calibration(cal: CameraCalibration, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(yaml.safe_dump(cal.to_dict(), sort_keys=False))
    tmp.replace(p)
    return p


def load_calibration(path: str | Path) -> CameraCalibration:
    p = Path(path)
    if not p.is_file():
        raise CalibrationError(f"no calibration file at {p} (run `skillweave calibrate`)")
    try:
        d = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{p}: not valid YAML: {exc}") from None
    return CameraCalibration.from_dict(d, str(p))


# ---------------------------------------------------------------------------------------
# The math
# ---------------------------------------------------------------------------------------


def _rvec(R: FloatArray) -> FloatArray:
    return np.asarray(Rotation.from_matrix(R).as_rotvec())


def _mat(rv: FloatArray, t: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
    T[:3, 3] = t
    return T


class HandEyeCalibrator:
    """Eye-to-hand calibration from chessboard corners and the hand poses they were seen at.

    ``fit(image_points, hand_poses, image_size)``: ``image_points`` a list of ``(N, 2)`` corner
    arrays (board order), ``hand_poses`` the matching 4x4 hand (end-effector) poses in the base
    frame. Afterwards ``calibration_`` holds the result.
    """

    def __init__(
        self,
        board: Chessboard | None = None,
        fit_distortion: bool = False,
        method: str = "park",
        refine: bool = True,
        min_views: int = 4,
    ) -> None:
        methods = {
            "tsai": cv2.CALIB_HAND_EYE_TSAI,
            "park": cv2.CALIB_HAND_EYE_PARK,
            "horaud": cv2.CALIB_HAND_EYE_HORAUD,
            "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
            "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
        }
        if method not in methods:
            raise ValueError(f"unknown hand-eye method {method!r}; choose from {', '.join(methods)}")
        self.board = board or Chessboard()
        self.fit_distortion = fit_distortion
        self.method = method
        self._method_flag = methods[method]
        self.refine = refine
        self.min_views = min_views
        self.calibration_: CameraCalibration | None = None
        self.per_view_rms_: FloatArray = np.zeros(0)
        self.dropped_views_ = 0

    def fit(
        self, image_points: list[FloatArray], hand_poses: list[FloatArray], image_size: tuple[int, int]
    ) -> HandEyeCalibrator:
        """Calibrate; views whose corners reproject far worse than the others are dropped.

        A view seen at a grazing angle gives corners off by a fraction of a pixel in a
        direction that biases the camera pose by millimetres; its reprojection error stands
        out (3x the median and over 0.25 px), so it is removed and the rest solved again,
        as long as ``min_views`` remain.
        """
        pts, hands = list(image_points), list(hand_poses)
        self._solve(pts, hands, image_size)
        dropped = 0
        while self.refine and len(pts) > self.min_views:
            per_view = self.per_view_rms_
            worst = int(np.argmax(per_view))
            if per_view[worst] <= max(0.25, 3.0 * float(np.median(per_view))):
                break
            del pts[worst], hands[worst]
            dropped += 1
            self._solve(pts, hands, image_size)
        assert self.calibration_ is not None
        if dropped:
            self.calibration_.method += f" ({dropped} outlier views dropped)"
        self.dropped_views_ = dropped
        return self

    def _solve(
        self, image_points: list[FloatArray], hand_poses: list[FloatArray], image_size: tuple[int, int]
    ) -> None:
        if len(image_points) != len(hand_poses):
            raise ValueError(f"{len(image_points)} corner sets but {len(hand_poses)} hand poses")
        if len(image_points) < self.min_views:
            raise CalibrationError(
                f"{len(image_points)} usable views; at least {self.min_views} are needed "
                "(10 or more for a good calibration)"
            )
        obj = self.board.object_points().astype(np.float32)
        imgs = [np.asarray(p, dtype=np.float32).reshape(-1, 1, 2) for p in image_points]
        for p in imgs:
            if len(p) != len(obj):
                raise ValueError(f"corner set of {len(p)} points, the board has {len(obj)}")
        width, height = image_size
        flags = (
            0
            if self.fit_distortion
            else (cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST)
        )
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            [obj] * len(imgs), imgs, (width, height), None, None, flags=flags
        )
        R_b2g, t_b2g = [], []  # base expressed in the hand ("gripper") frame: the eye-to-hand inputs
        for H in hand_poses:
            Hi = invert_transform(np.asarray(H, dtype=np.float64))
            R_b2g.append(Hi[:3, :3])
            t_b2g.append(Hi[:3, 3])
        R_t2c = [cv2.Rodrigues(r)[0] for r in rvecs]
        t_t2c = [np.asarray(t).reshape(3) for t in tvecs]
        R_c2b, t_c2b = cv2.calibrateHandEye(R_b2g, t_b2g, R_t2c, t_t2c, method=self._method_flag)
        cam_in_base = np.eye(4)
        cam_in_base[:3, :3], cam_in_base[:3, 3] = R_c2b, np.asarray(t_c2b).reshape(3)
        if not np.all(np.isfinite(cam_in_base)):
            raise CalibrationError(
                "the hand-eye solver failed (degenerate motion: vary the board's orientation)"
            )
        # board in hand, averaged over views: hand^-1 · camera · board_in_camera
        boards = [
            np.asarray(invert_transform(H) @ cam_in_base)
            @ _mat(np.asarray(r, dtype=np.float64).reshape(3), np.asarray(t, dtype=np.float64))
            for H, r, t in zip(hand_poses, rvecs, t_t2c, strict=True)
        ]
        board_in_hand = boards[0].copy()
        board_in_hand[:3, 3] = np.mean([b[:3, 3] for b in boards], axis=0)
        board_in_hand[:3, :3] = Rotation.from_matrix(np.array([b[:3, :3] for b in boards])).mean().as_matrix()
        method = f"calibrateCamera+calibrateHandEye({self.method})"
        self.per_view_rms_ = np.full(len(imgs), float(rms))
        if self.refine:
            K, cam_in_base, board_in_hand, rms = self._bundle_adjust(
                np.asarray(K, dtype=np.float64),
                np.asarray(dist, dtype=np.float64).reshape(-1),
                cam_in_base,
                board_in_hand,
                hand_poses,
                obj,
                imgs,
            )
            method += "+bundle_adjustment"
        self.calibration_ = CameraCalibration(
            intrinsics=CameraIntrinsics.from_matrix(K, width, height),
            camera_in_base=cam_in_base,
            distortion=dist.reshape(-1)[:5].astype(np.float64),
            board_in_hand=board_in_hand,
            reprojection_rms_px=float(rms),
            n_views=len(imgs),
            method=method,
            created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        )

    def _bundle_adjust(
        self,
        K: FloatArray,
        dist: FloatArray,
        cam_in_base: FloatArray,
        board_in_hand: FloatArray,
        hand_poses: list[FloatArray],
        obj: NDArray[np.float32],
        imgs: list[NDArray[np.float32]],
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """Joint least squares over intrinsics, camera-in-base and board-in-hand (reprojection error)."""
        base_in_cam0 = invert_transform(cam_in_base)
        x0 = np.r_[
            K[0, 0],
            K[1, 1],
            K[0, 2],
            K[1, 2],
            _rvec(base_in_cam0[:3, :3]),
            base_in_cam0[:3, 3],
            _rvec(board_in_hand[:3, :3]),
            board_in_hand[:3, 3],
        ]
        pts = np.asarray(obj, dtype=np.float64)
        obs = np.concatenate([p.reshape(-1, 2) for p in imgs]).astype(np.float64)
        hands = [np.asarray(H, dtype=np.float64) for H in hand_poses]

        def project(x: FloatArray) -> FloatArray:
            fx, fy, cx, cy = x[:4]
            base_in_cam = _mat(x[4:7], x[7:10])
            bih = _mat(x[10:13], x[13:16])
            out = []
            for H in hands:
                T = base_in_cam @ H @ bih
                pc = pts @ T[:3, :3].T + T[:3, 3]
                out.append(np.stack([fx * pc[:, 0] / pc[:, 2] + cx, fy * pc[:, 1] / pc[:, 2] + cy], axis=1))
            return np.concatenate(out)

        res = least_squares(lambda x: (project(x) - obs).ravel(), x0, method="lm", x_scale="jac")
        x = res.x
        K2 = np.array([[x[0], 0.0, x[2]], [0.0, x[1], x[3]], [0.0, 0.0, 1.0]])
        cam = invert_transform(_mat(x[4:7], x[7:10]))
        sq = np.sum((project(x) - obs) ** 2, axis=1)
        rms = float(np.sqrt(np.mean(sq)))
        self.per_view_rms_ = np.sqrt(sq.reshape(len(hands), -1).mean(axis=1))
        return K2, cam, _mat(x[10:13], x[13:16]), rms


# ---------------------------------------------------------------------------------------
# Calibration in simulation: the arm presents the board to the camera
# ---------------------------------------------------------------------------------------


def board_view_targets(
    n: int,
    camera_pos: FloatArray,
    rng: np.random.Generator,
    center: tuple[float, float, float] = (0.55, -0.15, 0.35),
    spread: tuple[float, float, float] = (0.14, 0.10, 0.10),
    max_tilt_deg: float = 30.0,
) -> list[tuple[FloatArray, FloatArray]]:
    """``n`` board poses (position, rotation) in front of the camera: face towards it, tilted.

    Returns the board frame's desired position and rotation (board +z towards the camera,
    tilted up to ``max_tilt_deg`` about random axes and turned about its normal), spread over a
    box around ``center`` so the hand-eye problem is well conditioned.
    """
    out = []
    for k in range(n):
        p = np.asarray(center) + rng.uniform(-1, 1, 3) * np.asarray(spread)
        to_cam = camera_pos - p
        z = to_cam / np.linalg.norm(to_cam)
        x = np.cross([0.0, 0.0, 1.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z], axis=1)
        tilt_axis = rng.normal(size=2)
        tilt_axis /= np.linalg.norm(tilt_axis)
        tilt = math.radians(max_tilt_deg) * (0.4 + 0.6 * ((k % 5) / 4.0)) * (1 if k % 2 else -1)
        R = R @ Rotation.from_rotvec(np.r_[tilt_axis * tilt, 0.0]).as_matrix()
        R = R @ Rotation.from_rotvec([0.0, 0.0, rng.uniform(-0.4, 0.4)]).as_matrix()
        out.append((p, R))
    return out
