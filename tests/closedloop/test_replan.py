"""Re-parameterisation without the bus: re-prediction from the current phase, blend, safety.

Numbers measured: the new path ends in the moved frame within mm, the blend is continuous in
position and velocity at the switch, and every limit holds after it."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot.replan import BlendError, blend_reference, phase_along
from services.robot.safety import SafetyLimits
from services.robot.timing import prepare_execution
from services.robot.trajectory import Trajectory, TrajectorySampler
from services.skills.errors import SkillError
from services.skills.replan import frames_for_replan, needs_replan, predict_from_phase
from services.skills.synthetic import make_skill_demos
from services.skills.tpkmp import TPKMP
from shared.geometry import matrix_to_pose

SHIFT = np.array([0.04, -0.03, 0.0])  # 5 cm: the can pushed across the table


@pytest.fixture(scope="module")
def placed() -> tuple[TPKMP, np.ndarray]:
    """A grasp-and-place skill (upright objects) and a novel scene's frames."""
    demos, _ = make_skill_demos("grasp_and_place", 4, seed=1, tilt_deg=0.0)
    skill = TPKMP().fit(demos)
    frames = np.stack(
        [
            matrix_to_pose(np.block([[np.eye(3), np.c_[[0.52, 0.22, 0.05]]], [np.zeros((1, 3)), 1.0]])),
            matrix_to_pose(np.block([[np.eye(3), np.c_[[0.58, -0.22, 0.05]]], [np.zeros((1, 3)), 1.0]])),
        ]
    )
    return skill, frames


def _release(gripper: np.ndarray) -> int:
    """Index where the gripper opens again after the grasp."""
    closed = np.flatnonzero(gripper < 0.5)
    return int(closed[-1]) + 1


def test_held_frames_are_excluded_and_thresholds(placed) -> None:
    skill, frames = placed
    moved = frames.copy()
    moved[0, :3] += [0.0, 0.0, 0.15]  # the grasped box, lifted by the robot
    moved[1, :3] += SHIFT
    assert [c.index for c in needs_replan(frames, moved)] == [0, 1]
    assert [c.index for c in needs_replan(frames, moved, held={0})] == [1]
    kept = frames_for_replan(frames, moved, held={0})
    np.testing.assert_array_equal(kept[0], frames[0])
    np.testing.assert_array_equal(kept[1], moved[1])
    small = frames.copy()
    small[1, 0] += 0.003  # within perception's noise: the plan stands
    assert needs_replan(frames, small) == []
    with pytest.raises(SkillError, match="out of range"):
        frames_for_replan(frames, moved, held={2})
    with pytest.raises(SkillError, match=r"\[0, 1\]"):
        predict_from_phase(skill, 1.5, frames, moved)


def test_new_prediction_places_in_the_moved_frame(placed) -> None:
    skill, frames = placed
    old = skill.predict(frames)
    moved = frames.copy()
    moved[0, :3] += [0.0, 0.0, 0.15]
    moved[1, :3] += SHIFT
    rp = predict_from_phase(skill, 0.5, frames, moved, held={0})
    new = rp.prediction
    k = _release(old.gripper)
    # the place (where the gripper opens) moved with the can, within 2 mm
    err = np.linalg.norm(new.poses[k, :3] - old.poses[k, :3] - SHIFT)
    assert err < 0.002, err
    # the grasp (the held box's part, before the carry) did not move
    g = int(np.flatnonzero(old.gripper < 0.5)[0])
    assert np.linalg.norm(new.poses[g, :3] - old.poses[g, :3]) < 0.002
    s, poses, grip = rp.tail
    assert s[0] == pytest.approx(0.5) and np.all(np.diff(s) > 0) and s[-1] == 1.0
    assert poses.shape == (len(s), 7) and grip.shape == s.shape


def _executable(pred) -> Trajectory:
    return Trajectory.from_arrays(*prepare_execution(pred.t, pred.poses, pred.gripper))


def test_phase_along_follows_a_warped_path(placed) -> None:
    skill, frames = placed
    pred = skill.predict(frames)
    # a uniform 2.5x stretch, resampled every 10 ms: the phase is t / T exactly
    ts = np.linspace(0.0, 2.5 * pred.t[-1], 2001)
    stretched = TrajectorySampler(Trajectory.from_arrays(pred.t * 2.5, pred.poses, pred.gripper))
    poses = np.array([np.r_[stretched.target(t).position, _quat(stretched.target(t).rotation)] for t in ts])
    ph = phase_along(poses, pred.s, pred.poses)
    moving = np.linalg.norm(np.gradient(poses[:, :3], axis=0), axis=1) > 1e-5
    assert np.max(np.abs(ph - ts / ts[-1])[moving]) < 0.03
    assert np.all(np.diff(ph) >= 0) and ph[0] == 0.0 and ph[-1] == pytest.approx(1.0)


def _quat(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat()


def test_blend_is_continuous_within_limits_and_ends_in_the_new_frame(placed) -> None:
    skill, frames = placed
    old = skill.predict(frames)
    traj = _executable(old)
    phase = phase_along(traj.poses, old.s, old.poses)
    moved = frames.copy()
    moved[1, :3] += SHIFT
    # switch during the carry: closed gripper, a third of the way from the grasp to the release
    closed = np.flatnonzero(traj.gripper < 0.5)
    i_sw = int(closed[0] + (closed[-1] - closed[0]) // 3)
    t_sw = float(traj.t[i_sw])
    rp = predict_from_phase(skill, float(phase[i_sw]), frames, moved, held={0})
    blend = blend_reference(traj, phase, t_sw, old.s, old.poses, rp.prediction.poses)
    new = blend.trajectory
    np.testing.assert_array_equal(new.poses[: i_sw + 1], traj.poses[: i_sw + 1])
    np.testing.assert_array_equal(new.gripper, traj.gripper)
    a, b = TrajectorySampler(traj, dt=0.001), TrajectorySampler(new, dt=0.001)
    for t in (t_sw - 0.1, t_sw, t_sw + 0.01):
        ta, tb = a.target(t), b.target(t)
        assert np.linalg.norm(ta.position - tb.position) < 2e-4, t  # m
        assert np.linalg.norm(ta.velocity[:3] - tb.velocity[:3]) < 0.005, t  # m/s
    lim = SafetyLimits()
    assert blend.peak["speed"] <= lim.max_speed and blend.peak["acceleration"] <= lim.max_acceleration
    assert blend.peak["angular_speed"] <= lim.max_angular_speed
    assert blend.peak["angular_acceleration"] <= lim.max_angular_acceleration
    # the release happens over the moved can: the new prediction's place within 3 mm
    k_exec, k_pred = _release(traj.gripper), _release(old.gripper)
    err = np.linalg.norm(new.poses[k_exec, :3] - rp.prediction.poses[k_pred, :3])
    assert err < 0.003, err
    assert np.linalg.norm(new.poses[k_exec, :3] - traj.poses[k_exec, :3] - SHIFT) < 0.003


def test_no_blend_when_the_motion_ends_too_soon(placed) -> None:
    skill, frames = placed
    old = skill.predict(frames)
    traj = _executable(old)
    phase = phase_along(traj.poses, old.s, old.poses)
    far = frames.copy()
    far[1, :3] += [0.3, 0.0, 0.0]
    rp = predict_from_phase(skill, 0.99, frames, far)
    with pytest.raises(BlendError, match="finishes"):
        blend_reference(traj, phase, traj.duration - 0.2, old.s, old.poses, rp.prediction.poses)
