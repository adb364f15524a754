"""Hand-eye calibration in simulation recovers the camera; calibration files fail clearly when bad."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from services.perception.calibration import (
    CalibrationError,
    Chessboard,
    HandEyeCalibrator,
    load_calibration,
    save_calibration,
)
from services.sim.calibration import calibrate_in_simulation


@pytest.mark.parametrize("seed", [3, 4])
def test_calibration_recovers_the_camera_pose_from_ten_views(seed: int) -> None:
    views = 10
    run = calibrate_in_simulation(views=views, seed=seed)
    cal = run.calibration
    assert run.views_used == views
    assert run.error["translation_mm"] < 2.0 and run.error["rotation_deg"] < 0.2, run.error
    fovy_f = 240.0 / math.tan(math.radians(22.5))  # the simulated camera's true focal length
    assert abs(cal.intrinsics.fx - fovy_f) / fovy_f < 0.005
    assert abs(cal.intrinsics.cx - 319.5) < 1.5 and abs(cal.intrinsics.cy - 239.5) < 1.5
    assert cal.reprojection_rms_px < 0.5
    # the board mounting found by the calibration matches the world's (2 cm in front of the fingers)
    assert cal.board_in_hand is not None and abs(cal.board_in_hand[2, 3] - 0.02) < 0.003


def test_calibration_file_round_trips(calibration_file: Path, tmp_path: Path) -> None:
    cal = load_calibration(calibration_file)
    assert cal.truth_error is not None and cal.truth_error["translation_mm"] < 2.0
    out = save_calibration(cal, tmp_path / "copy.yaml")
    again = load_calibration(out)
    assert np.allclose(again.camera_in_base, cal.camera_in_base) and np.allclose(
        again.intrinsics.matrix, cal.intrinsics.matrix
    )


@pytest.mark.parametrize(
    "text, message",
    [
        ("kind: something_else\nversion: 1\n", "not a camera calibration"),
        (":\n  - [unclosed", "not valid YAML"),
        ("kind: skillweave.camera_calibration\nversion: 9\n", "version 9"),
        ("kind: skillweave.camera_calibration\nversion: 1\nwidth: 640\n", "missing"),
        (
            "kind: skillweave.camera_calibration\nversion: 1\nwidth: 640\nheight: 480\nK: [[1,0,0],[0,1,0]]\n"
            "camera_in_base: [0,0,0,0,0,0,1]\n",
            "3x3",
        ),
        (
            "kind: skillweave.camera_calibration\nversion: 1\nwidth: 640\nheight: 480\n"
            "K: [[500,0,320],[0,500,240],[0,0,1]]\ncamera_in_base: [0,0,.nan,0,0,0,1]\n",
            "NaN",
        ),
        (
            "kind: skillweave.camera_calibration\nversion: 1\nwidth: 640\nheight: 480\n"
            "K: [[500,0,320],[0,500,240],[0,0,1]]\ncamera_in_base: [0,0,0,0,0,0,0]\n",
            "zero quaternion",
        ),
    ],
)
def test_bad_calibration_files_fail_with_a_clear_message(tmp_path: Path, text: str, message: str) -> None:
    p = tmp_path / "cal.yaml"
    p.write_text(text)
    with pytest.raises(CalibrationError, match=message):
        load_calibration(p)


def test_missing_calibration_file_says_how_to_make_one(tmp_path: Path) -> None:
    with pytest.raises(CalibrationError, match="skillweave calibrate"):
        load_calibration(tmp_path / "nope.yaml")


def test_hand_eye_needs_enough_consistent_views() -> None:
    board = Chessboard()
    pts = [np.zeros((54, 2))] * 3
    with pytest.raises(CalibrationError, match="at least 4"):
        HandEyeCalibrator(board).fit(pts, [np.eye(4)] * 3, (640, 480))
    with pytest.raises(ValueError, match="hand poses"):
        HandEyeCalibrator(board).fit(pts, [np.eye(4)] * 2, (640, 480))
    with pytest.raises(ValueError, match="unknown hand-eye method"):
        HandEyeCalibrator(board, method="magic")


def test_chessboard_not_found_in_an_empty_image() -> None:
    assert Chessboard().detect(np.full((480, 640, 3), 128, np.uint8)) is None
    with pytest.raises(ValueError, match="image"):
        Chessboard().detect(np.zeros((480, 640), np.uint8))
