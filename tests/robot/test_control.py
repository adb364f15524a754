"""Impedance tracking and zero gravity, measured in the physics."""

from __future__ import annotations

import numpy as np

from services.robot.arm import Robot
from services.robot.control import CartesianImpedanceController, ImpedanceGains, rotation_log
from services.robot.kinematics import solve_ik
from services.robot.trajectory import TrajectorySampler, straight_line
from services.sim.driver import MuJoCoDriver
from services.sim.world import HOME_Q, World, top_down_quat
from shared.geometry import rotation_about


def _track_line(feedforward: bool) -> tuple[float, float]:
    world = World(())
    drv = MuJoCoDriver(world)
    start = np.r_[0.5, -0.25, 0.3, top_down_quat()]
    end = np.r_[0.5, 0.25, 0.3, top_down_quat()]
    ik = solve_ik(drv, start, HOME_Q)
    assert ik.converged
    world.reset_arm(ik.q)
    ctl = CartesianImpedanceController(ImpedanceGains(feedforward=feedforward), posture=ik.q)
    traj = straight_line(start, end, speed=0.2)
    sampler = TrajectorySampler(traj)
    peak_speed = np.max(np.linalg.norm(sampler.dense(0.01)[2], axis=1))
    errors = []
    t0 = drv.time
    while drv.time - t0 < traj.duration:
        target = sampler.target(drv.time - t0)
        dyn = drv.dynamics()
        drv.command_torque(ctl.torque(dyn, world.q(), world.dq(), target))
        drv.step()
        errors.append(np.linalg.norm(target.position - dyn.ee_pos))
    return float(np.sqrt(np.mean(np.square(errors)))), float(peak_speed)


def test_half_metre_line_at_200mm_per_s_tracks_within_1mm_rms_at_750_N_per_m() -> None:
    rms, peak = _track_line(feedforward=True)
    assert abs(peak - 0.2) < 0.005  # the reference really cruises at 0.2 m/s
    print(f"tracking RMS with feed-forward: {rms * 1000:.2f} mm")
    assert rms <= 1e-3


def test_without_feedforward_the_arm_lags_by_centimetres() -> None:
    rms, _ = _track_line(feedforward=False)
    assert rms > 0.02  # D v / K lag: the feed-forward is what makes the millimetre possible


def test_zero_gravity_drifts_less_than_1mm_per_s_and_follows_a_push() -> None:
    world = World(())
    drv = MuJoCoDriver(world)
    robot = Robot(drv)
    robot.set_mode("zero_gravity")
    robot.run_for(0.2)
    p0 = drv.state().ee_pose[:3].copy()
    robot.run_for(2.0)
    drift = np.linalg.norm(drv.state().ee_pose[:3] - p0) / 2.0
    assert drift < 1e-3, f"drift {drift * 1000:.2f} mm/s"
    # a 10 N push along +y for 0.5 s moves the floating arm noticeably in that direction
    for _ in range(int(0.5 / drv.dt)):
        drv.apply_hand_wrench([0.0, 10.0, 0.0], [0.0, 0.0, 0.0])
        robot.step()
    drv.clear_hand_wrench()
    moved = drv.state().ee_pose[:3] - p0
    assert moved[1] > 0.02 and abs(moved[1]) > 3 * np.hypot(moved[0], moved[2])


def test_rotation_log_inverts_rodrigues_including_near_pi() -> None:
    rng = np.random.default_rng(0)
    for angle in [1e-8, 0.3, 2.0, np.pi - 1e-6]:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        w = rotation_log(rotation_about(axis, angle))
        assert np.isclose(np.linalg.norm(w), angle, atol=1e-5)
        assert np.allclose(
            rotation_about(w, np.linalg.norm(w)) if angle > 1e-6 else np.eye(3),
            rotation_about(axis, angle),
            atol=1e-5,
        )
