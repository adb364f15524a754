"""Predicted trajectories made executable (``services/robot/timing.py``): held still while the
gripper switches, warped locally to the robot's targets on the spline it follows, and safe to
run behind the approach the robot puts in front of them."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from services.robot.arm import Robot
from services.robot.timing import (
    GRIPPER_DWELL,
    RETIME_ANGULAR,
    RETIME_SPEED,
    SPLINE_ACCELERATION,
    SPLINE_ANGULAR_ACCELERATION,
    come_to_rest,
    hold_while_gripping,
    prepare_execution,
    resample,
)
from services.robot.trajectory import Trajectory, TrajectorySampler, min_jerk, retime
from services.sim.driver import MuJoCoDriver
from services.sim.world import World, top_down_quat
from shared.geometry import quat_to_matrix

FloatArray = NDArray[np.float64]
TOL = 1.05  # the result may exceed a target by 5 % (the spline the robot builds differs a little)


def _fast_prediction(at_once: bool = True, scale: float = 1.0) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A prediction-like 2 s path in front of the robot at z 0.3: turns 90° about z in 0.3 s
    (at once, at a constant 5.2 rad/s, or min-jerk from rest), then moves 0.3 m along y in
    0.5 s (peak 1.1 m/s), closes the gripper at 0.9 s, rises 0.1 m in 1 s and opens at 1.8 s.
    ``scale`` stretches the time."""
    t = np.linspace(0.0, 2.0, 101)
    s = np.clip(t / 0.3, 0.0, 1.0) if at_once else min_jerk(t / 0.3)
    yaw = np.pi / 2 + np.pi / 2 * s
    pos = np.stack(
        [np.full_like(t, 0.5), -0.15 + 0.3 * min_jerk((t - 0.3) / 0.5), 0.3 + 0.1 * min_jerk(t - 1.0)], axis=1
    )
    quat = np.array([top_down_quat(a) for a in yaw])
    gripper = np.where((t >= 0.9) & (t < 1.8), 0.0, 1.0)
    return t * scale, np.hstack([pos, quat]), gripper


def _peaks(traj: Trajectory) -> tuple[float, float, float, float]:
    """Peak speed, angular speed, acceleration, angular acceleration on the robot's spline."""
    sampler = TrajectorySampler(traj)
    _, _, vel, acc = sampler.dense(0.01)
    _, om, al = sampler.angular(0.01)
    return tuple(float(np.linalg.norm(x, axis=1).max()) for x in (vel, om, acc, al))  # type: ignore[return-value]


def _polyline_distance(points: FloatArray, polyline: FloatArray) -> FloatArray:
    """Distance of every point to the nearest segment of ``polyline``."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    L2 = np.maximum(np.sum(ab * ab, axis=1), 1e-18)
    out = np.empty(len(points))
    for i in range(0, len(points), 2000):
        p = points[i : i + 2000, None, :]
        u = np.clip(np.sum((p - a) * ab, axis=2) / L2, 0.0, 1.0)
        out[i : i + 2000] = np.min(np.linalg.norm(p - (a + u[..., None] * ab), axis=2), axis=1)
    return out


def _switches(gripper: FloatArray) -> NDArray[np.intp]:
    closed = np.asarray(gripper) < 0.5
    return np.flatnonzero(closed[1:] != closed[:-1]) + 1


# -- hold_while_gripping ---------------------------------------------------------------------


def test_hold_inserts_the_dwell_at_every_switch_and_changes_nothing_else() -> None:
    t = np.round(np.arange(0.0, 1.0 + 1e-9, 0.01), 10)
    poses = np.zeros((len(t), 7))
    poses[:, 0] = 0.4 + 0.2 * t  # moving along x: a hold is visible as a constant pose
    poses[:, 6] = 1.0
    # threshold 0.5: 1 → 0.7 → 0.6 is no switch, 0.6 → 0.4 closes (index 40), 0.3 → 1 opens (70)
    g = np.ones(len(t))
    g[20:40] = 0.7
    g[38:40] = 0.6
    g[40:70] = 0.4
    g[60:70] = 0.3
    t2, p2, g2 = hold_while_gripping(t, poses, g)
    n = int(round(GRIPPER_DWELL / 0.01))
    assert n == 40 and len(t2) == len(t) + 2 * n
    assert t2[-1] == pytest.approx(t[-1] + 2 * GRIPPER_DWELL, abs=1e-9)
    assert np.all(np.diff(t2) > 0)
    # the first dwell: samples 40..79, the pose where the command switched (sample 39), new command
    for k, start, held_g in ((40, 40, 0.4), (70, 70 + n, 1.0)):
        seg = slice(start, start + n)
        np.testing.assert_array_equal(p2[seg], np.repeat(poses[k - 1 : k], n, axis=0))
        np.testing.assert_array_equal(g2[seg], np.full(n, held_g))
        np.testing.assert_allclose(np.diff(t2[start - 1 : start + n]), 0.01, atol=1e-9)
        assert t2[start + n - 1] - t2[start - 1] == pytest.approx(GRIPPER_DWELL, abs=1e-9)
    # without the dwell samples it is the input, its times shifted by 0.4 s per earlier switch
    keep = np.r_[0:40, 80:110, 150 : len(t2)]
    np.testing.assert_array_equal(p2[keep], poses)
    np.testing.assert_array_equal(g2[keep], g)
    shift = np.r_[np.zeros(40), np.full(30, GRIPPER_DWELL), np.full(len(t) - 70, 2 * GRIPPER_DWELL)]
    np.testing.assert_allclose(t2[keep], t + shift, atol=1e-9)
    assert len(_switches(g2)) == 2 and list(t2[_switches(g2)]) == pytest.approx([0.40, 1.10])


def test_hold_leaves_a_trajectory_without_switches_as_it_is() -> None:
    t = np.linspace(0.0, 1.0, 51)
    poses = np.zeros((51, 7))
    poses[:, 2] = 0.3 + 0.1 * t
    poses[:, 6] = 1.0
    for g in (np.ones(51), np.zeros(51), np.linspace(1.0, 0.5, 51), np.linspace(0.0, 0.49, 51)):
        t2, p2, g2 = hold_while_gripping(t, poses, g)
        assert np.array_equal(t2, t) and np.array_equal(p2, poses) and np.array_equal(g2, g)
    # a switch, but no dwell asked for
    g = np.r_[np.ones(25), np.zeros(26)]
    t3, _, g3 = hold_while_gripping(t, poses, g, dwell=0.0)
    assert np.array_equal(t3, t) and np.array_equal(g3, g)


# -- prepare_execution -----------------------------------------------------------------------


def test_prepared_fast_prediction_respects_the_targets_and_keeps_its_path() -> None:
    t, poses, g = _fast_prediction()
    raw = _peaks(Trajectory.from_arrays(t, poses, g))
    assert raw[0] > 3 * RETIME_SPEED and raw[1] > 5 * RETIME_ANGULAR  # the input is far too fast
    t2, p2, g2 = prepare_execution(t, poses, g)
    out = Trajectory.from_arrays(t2, p2, g2)
    speed, angular, acc, angular_acc = _peaks(out)
    assert speed <= RETIME_SPEED * TOL and angular <= RETIME_ANGULAR * TOL
    assert acc <= SPLINE_ACCELERATION * TOL and angular_acc <= SPLINE_ANGULAR_ACCELERATION * TOL
    # same ends, same path
    np.testing.assert_allclose(p2[0], poses[0], atol=1e-9)
    np.testing.assert_allclose(p2[-1], poses[-1], atol=1e-9)
    sampler = TrajectorySampler(out)
    _, dense, _, _ = sampler.dense(0.01)
    assert float(np.max(_polyline_distance(dense, poses[:, :3]))) < 0.001
    quats, _, _ = sampler.angular(0.01)
    R = np.stack([quat_to_matrix(q) for q in quats[::10]])
    assert np.all(R[:, 2, 2] < -np.cos(np.deg2rad(0.5)))  # still pointing down throughout
    yaw = np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    # only the 90° turn, no detour (the spline through the input's sudden stop of the turn
    # overshoots it by 1.3°: the resampling keeps what the robot's spline did)
    assert yaw.min() > np.pi / 2 - 0.01 and yaw.max() < np.pi + np.deg2rad(2.0)
    # the gripper switches at the same points of the path, in the same order, held still 0.4 s
    sw_in, sw_out = _switches(g), _switches(g2)
    assert len(sw_out) == len(sw_in) == 2
    assert [g2[k] for k in sw_out] == [g[k] for k in sw_in] == [0.0, 1.0]
    ts, _, _, _ = sampler.dense(0.01)
    for k_in, k_out in zip(sw_in, sw_out, strict=True):
        assert np.linalg.norm(p2[k_out, :3] - poses[k_in, :3]) < 0.002
        held = (ts >= t2[k_out] + 0.05) & (ts <= t2[k_out] + GRIPPER_DWELL - 0.05)
        assert np.ptp(dense[held], axis=0).max() < 0.0005
        assert sampler.gripper(t2[k_out] + GRIPPER_DWELL / 2) == g[k_in]
    assert t2[sw_out[0]] < t2[sw_out[1]]
    # local: the slow rise (0.31 → 0.39 m takes 0.51 s) keeps its pace; the fast parts paid
    after = ts > t2[sw_out[0]]
    z = np.maximum.accumulate(dense[after, 2])
    rise = np.interp(0.39, z, ts[after]) - np.interp(0.31, z, ts[after])
    assert rise == pytest.approx(0.507, rel=0.1)


def test_prepared_slow_trajectory_keeps_its_duration_but_for_the_dwells() -> None:
    t, poses, g = _fast_prediction(at_once=False, scale=20.0)  # 40 s, peaks 0.06 m/s, 0.26 rad/s
    t2, p2, g2 = prepare_execution(t, poses, g)
    assert t2[-1] == pytest.approx(t[-1] + 2 * GRIPPER_DWELL, abs=0.02)
    np.testing.assert_allclose(p2[[0, -1]], poses[[0, -1]], atol=1e-9)
    # and without a gripper switch: unchanged
    t3, _, _ = prepare_execution(t, poses, np.ones(len(t)))
    assert t3[-1] == pytest.approx(t[-1], abs=0.02)


def test_prediction_that_starts_turning_passes_the_safety_check_behind_the_approach() -> None:
    """The junction case: the approach the robot prepends ends at rest; a prediction that starts
    turning at once met it with an angular-acceleration spike (measured 8.8 rad/s² and more)."""
    world = World(("cracker_box",), poses={"cracker_box": [0.55, 0.3, 0.0, 0, 0, 0, 1]})
    robot = Robot(MuJoCoDriver(world))
    # slow enough on its own (0.8 rad/s, no angular acceleration), turning from its first sample
    t = np.arange(0.0, 2.0 + 1e-9, 0.01)
    pos = np.tile([0.5, -0.15, 0.3], (len(t), 1))
    pos[:, 0] += 0.05 * min_jerk(t / 2.0)
    turning = Trajectory.from_arrays(t, np.hstack([pos, [top_down_quat(np.pi / 2 + 0.8 * x) for x in t]]))
    own = _peaks(turning)
    assert own[1] == pytest.approx(0.8, abs=1e-6) and own[3] < 0.1
    full, rejection = robot.validate(turning)
    assert full.duration > turning.duration + 1.0  # an approach from home was prepended
    assert rejection is not None and rejection.code == "angular_acceleration", rejection
    assert rejection.time == pytest.approx(full.duration - turning.duration, abs=0.1)  # at the junction
    t2, p2, g2 = prepare_execution(turning.t, turning.poses, turning.gripper)
    full2, rejection2 = robot.validate(Trajectory.from_arrays(t2, p2, g2))
    assert rejection2 is None, rejection2
    assert _peaks(full2)[3] <= SPLINE_ANGULAR_ACCELERATION * TOL
    # the fast prediction as well (too fast on its own, turning at 5.2 rad/s from the start)
    tf, pf, gf = _fast_prediction()
    assert robot.validate(Trajectory.from_arrays(tf, pf, gf))[1] is not None
    t3, p3, g3 = prepare_execution(tf, pf, gf)
    full3, rejection3 = robot.validate(Trajectory.from_arrays(t3, p3, g3))
    assert rejection3 is None, rejection3
    speed, angular, acc, angular_acc = _peaks(full3)
    assert speed <= RETIME_SPEED * TOL and angular <= RETIME_ANGULAR * TOL
    assert acc <= SPLINE_ACCELERATION * TOL and angular_acc <= SPLINE_ANGULAR_ACCELERATION * TOL


# -- found by these tests and fixed in trajectory.retime -------------------------------------
# (the ease used to multiply the limit factor, and the fallback stretch kept sparse samples)


def test_a_fast_start_is_not_slowed_far_beyond_the_targets() -> None:
    t, poses, g = _fast_prediction()
    t2, p2, g2 = prepare_execution(t, poses, g)
    # one uniform stretch by the worst factor respects every target in 19.3 s; the ease in and
    # out of 0.5 s each adds at most a few seconds (combined with max instead of product: 21.2 s)
    assert t2[-1] < 30.0
    assert _peaks(Trajectory.from_arrays(t2, p2, g2))[1] > 0.2 * RETIME_ANGULAR


def test_the_uniform_fallback_respects_the_targets_it_was_stretched_for() -> None:
    t, poses, g = _fast_prediction()
    traj = Trajectory.from_arrays(*hold_while_gripping(*resample(*come_to_rest(t, poses, g))))
    out = retime(
        traj,
        RETIME_SPEED,
        RETIME_ANGULAR,
        SPLINE_ACCELERATION,
        SPLINE_ANGULAR_ACCELERATION,
        1.0,
        iterations=1,
    )
    speed, angular, acc, angular_acc = _peaks(out)
    assert speed <= RETIME_SPEED * TOL and angular <= RETIME_ANGULAR * TOL
    assert acc <= SPLINE_ACCELERATION * TOL and angular_acc <= SPLINE_ANGULAR_ACCELERATION * TOL


# -- issue 11: the executed path ends at the predicted end ----------------------------------


@pytest.mark.parametrize(
    ("length", "duration"),
    [(0.1, 1.0), (0.1, 0.1), (0.3, 0.5), (0.4, 0.2), (0.05, 2.0), (0.2, 3.0)],
)
def test_a_moving_end_is_brought_to_rest_at_the_last_pose(length: float, duration: float) -> None:
    """A prediction that ends at speed (``length`` m in ``duration`` s at constant speed) is
    slowed to rest *at* its last pose: the reference the robot follows ends there within 1 mm
    and never passes it (before: a braking tail of v²/0.8 m beyond it, 15 mm for 0.1 m in 1 s,
    1.35 m for 0.1 m in 0.1 s)."""
    t = np.linspace(0.0, duration, 11)
    poses = np.tile(np.r_[0.5, -0.2, 0.3, top_down_quat()], (11, 1))
    poses[:, 1] += length * t / duration
    t2, p2, g2 = prepare_execution(t, poses, np.ones(11))
    sampler = TrajectorySampler(Trajectory.from_arrays(t2, p2, g2))
    _, dense, vel, _ = sampler.dense(0.005)
    assert np.linalg.norm(dense[-1] - poses[-1, :3]) < 0.001
    assert float(np.max(dense[:, 1] - poses[-1, 1])) < 0.001  # never beyond the end
    assert np.linalg.norm(vel[-1]) < 0.01 and np.linalg.norm(p2[-1] - poses[-1]) < 1e-9  # at rest
    # the path stays on the line it was sent along
    assert np.max(np.abs(dense[:, [0, 2]] - poses[0, [0, 2]])) < 1e-6
    # and the brought-to-rest trajectory on its own, before the warp
    t3, p3, _ = come_to_rest(t, poses, np.ones(11))
    assert np.linalg.norm(p3[-1] - poses[-1]) < 1e-9 and t3[-1] > t[-1]
    assert float(np.max(p3[:, 1])) <= poses[-1, 1] + 1e-6


def test_a_fast_prediction_executed_by_the_arm_ends_where_it_was_predicted() -> None:
    """Through the controller: 0.1 m in 0.1 s, prepared and executed, ends at the last pose
    (the arm within 1 mm of it: the reference ends exactly there, the impedance's settling
    error is the rest) and never passes it by more than that."""
    world = World(("cracker_box",), poses={"cracker_box": [0.6, 0.35, 0.0, 0, 0, 0, 1]})
    drv = MuJoCoDriver(world)
    robot = Robot(drv)
    start = drv.state().ee_pose.copy()
    t = np.linspace(0.0, 0.1, 11)
    poses = np.tile(start, (11, 1))
    poses[:, 1] += 0.1 * t / 0.1
    robot.execute(*prepare_execution(t, poses, np.ones(11)), commander="test")
    ys = []
    while robot.mode == "executing":
        robot.step()
        ys.append(drv.state().ee_pose[1])
    assert robot.last_result is not None and robot.last_result.ok
    end = drv.state().ee_pose[:3]
    err, over = np.linalg.norm(end - poses[-1, :3]), max(ys) - poses[-1, 1]
    print(f"end error {err * 1000:.2f} mm, overshoot {over * 1000:.2f} mm")
    assert np.linalg.norm(end - poses[-1, :3]) < 0.001
    assert max(ys) - poses[-1, 1] < 0.001
