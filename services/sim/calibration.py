"""Hand-eye calibration of the simulated camera: the arm shows a hand-held chessboard to it.

The sim-specific half of :mod:`services.perception.calibration` (which holds the chessboard
detection and the hand-eye solver, and knows no simulator): the board is a visual-only plate on
the gripper of a :class:`~services.sim.world.World`, the arm is put kinematically (as its joint
encoders would report) where the board faces the camera — joint configurations from the robot's
one IK, :func:`services.robot.kinematics.solve_ik` — and the images are rendered from the fixed
camera. The simulator's true camera pose is used only to report the error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from services.perception.calibration import (
    CalibrationError,
    CameraCalibration,
    Chessboard,
    HandEyeCalibrator,
    board_view_targets,
)
from services.robot.kinematics import solve_ik
from services.sim.camera import MujocoRGBDCamera
from services.sim.driver import MuJoCoDriver
from services.sim.world import CAMERA_NAME, CheckerboardSpec, World
from shared.geometry import invert_transform, matrix_to_pose, pose_to_matrix

FloatArray = NDArray[np.float64]

#: IK for a board view: tight (0.1 mm, 0.06°) and within the joint limits, in small steps
BOARD_IK: dict[str, Any] = dict(
    iterations=200, pos_tol=1e-4, rot_tol=1e-3, damping=1e-4, max_step=0.2, respect_limits=True
)


@dataclass
class SimCalibrationRun:
    calibration: CameraCalibration
    true_camera_in_base: FloatArray
    views_tried: int
    views_used: int
    error: dict[str, float]


def calibrate_in_simulation(
    views: int = 15,
    seed: int = 0,
    width: int = 640,
    height: int = 480,
    pixel_noise: float = 0.0,
    board: Chessboard | None = None,
    fit_distortion: bool = False,
    method: str = "park",
    max_tries: int | None = None,
) -> SimCalibrationRun:
    """Run the whole hand-eye calibration in the robot's simulated world.

    The arm (kinematically positioned, as its joint encoders would report) presents the
    hand-mounted board at ``views`` poses; images are rendered from the fixed camera; corners
    are detected; the calibration is computed from images and forward kinematics only. The
    simulator's true camera pose is used only to report the error.
    """
    board = board or Chessboard()
    spec = CheckerboardSpec(cols=board.cols, rows=board.rows, square=board.square)
    world = World(objects=(), checkerboard=spec)
    m, d = world.model, world.data
    if width > m.vis.global_.offwidth or height > m.vis.global_.offheight:
        raise ValueError(f"{width}x{height} exceeds the world's offscreen buffer")
    cam = MujocoRGBDCamera(m, CAMERA_NAME, width, height)
    true_cam = cam.true_pose(d)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "checkerboard")
    ee_site = world.ee_site
    rng = np.random.default_rng(seed)
    # board frame relative to the end-effector site (the hand frame whose pose FK reports)
    mujoco.mj_forward(m, d)

    def frame(s: int) -> FloatArray:
        T = np.eye(4)
        T[:3, :3] = d.site_xmat[s].reshape(3, 3)
        T[:3, 3] = d.site_xpos[s]
        return T

    board_offset = invert_transform(frame(ee_site)) @ frame(site)
    hand_from_board = invert_transform(board_offset)
    driver = MuJoCoDriver(world)
    targets = board_view_targets(max_tries or views * 3, true_cam[:3, 3], rng)
    image_points: list[FloatArray] = []
    hands: list[FloatArray] = []
    state: dict[str, Any] = {"q": world.q(), "tried": 0}
    fallback_q = np.array([0.0, 0.3, 0.0, -1.4, 0.0, 1.2, 0.0])
    pending = iter(targets)

    def capture_next() -> bool:
        """Move the board to the next reachable target and detect it; False when none is left."""
        for pos, R in pending:
            state["tried"] += 1
            target = np.eye(4)
            target[:3, :3], target[:3, 3] = R, pos
            hand = matrix_to_pose(target @ hand_from_board)  # the hand pose that puts the board there
            for q0 in (state["q"], fallback_q):
                ik = solve_ik(driver, hand, q0, **BOARD_IK)
                q_sol, ep, er = ik.q, ik.position_error, ik.rotation_error
                if ep <= 2e-3 and er <= math.radians(1.0):
                    break
            else:
                continue
            world.reset_arm(q_sol)
            state["q"] = q_sol
            rgb = cam.render_rgb(d)
            if pixel_noise > 0:
                noisy = rgb.astype(np.float64) + rng.normal(0.0, pixel_noise, rgb.shape)
                rgb = np.clip(noisy, 0, 255).astype(np.uint8)
            corners = board.detect(rgb)
            if corners is None:
                continue
            image_points.append(corners)
            hands.append(pose_to_matrix(world.ee_pose()))
            return True
        return False

    calibrator = HandEyeCalibrator(board, fit_distortion=fit_distortion, method=method)
    try:
        while len(image_points) < views and capture_next():
            pass
        if len(image_points) < views:
            raise CalibrationError(
                f"the board was found in only {len(image_points)} of {state['tried']} poses ({views} wanted)"
            )
        calibrator.fit(image_points, hands, (width, height))
        # views dropped as outliers are replaced by new ones, so `views` views are really used
        while calibrator.calibration_ is not None and calibrator.calibration_.n_views < views:
            if not capture_next():
                break
            calibrator.fit(image_points, hands, (width, height))
    finally:
        cam.close()
    cal = calibrator.calibration_
    tried = int(state["tried"])
    assert cal is not None
    cal.camera = CAMERA_NAME
    err = cal.error_to(true_cam)
    cal.truth_error = err
    return SimCalibrationRun(cal, true_cam, tried, cal.n_views, err)
