"""A new reference while an execution runs: the old one blended into the re-predicted one.

Why a blend of displacements: the robot follows the prediction as it was made executable
(brought to rest, held still while the gripper switches, time-warped to the limits:
:func:`services.robot.timing.prepare_execution`). A re-prediction with moved frames is a new
path on the same phase grid; what changed is, at each phase ``s``, the displacement
``Δ(s) = new(s) ⊖ old(s)``. Applying ``w(τ)·Δ(s(τ))`` to the reference being followed — ``s(τ)``
the phase of each of its samples, ``w`` a minimum-jerk ramp from 0 at the switch to 1 after
``T_b`` seconds — keeps the timing the old reference was checked with (dwells at the gripper
switches stay where they were along the path) and makes the switch continuous in position,
velocity and acceleration (w, w′, w″ are 0 at the start of the ramp). From ``T_b`` on the path
is the new prediction's, so it ends in the new frame. ``T_b`` is the shortest of a few candidates
for which the blended reference stays within the speed and acceleration limits.

The phase of each sample is recovered by arc length (position, plus :data:`TURN_LENGTH` metres
per radian of turn, so a turn in place advances it): the warp and the dwells keep the path, only
its pace changes, so the same fraction of the way along the path is the same phase.

The result is checked by the robot's safety checks from the switch on
(:meth:`services.robot.arm.Robot.prepare_reference`) before the control loop takes it
(:meth:`services.robot.arm.Robot.swap_reference`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from services.robot.safety import SafetyLimits
from services.robot.trajectory import Trajectory, TrajectorySampler, min_jerk

FloatArray = NDArray[np.float64]

#: m of path a radian of end-effector turn counts as when the phase is found by arc length
TURN_LENGTH = 0.1
#: fraction of each limit a blended reference may use (the robot's check applies the full limit)
BLEND_MARGIN = 0.9
#: s: the blend durations tried, shortest first
BLEND_DURATIONS = (0.3, 0.5, 0.8, 1.2, 1.8, 2.5)


class BlendError(ValueError):
    """No blend to the new reference within the limits before the motion ends."""


def _path_length(poses: FloatArray) -> FloatArray:
    """Cumulative arc length (m, turns counted :data:`TURN_LENGTH` m/rad) along ``poses``."""
    dp = np.linalg.norm(np.diff(poses[:, :3], axis=0), axis=1)
    dots = np.clip(np.abs(np.sum(poses[1:, 3:] * poses[:-1, 3:], axis=1)), 0.0, 1.0)
    da = 2.0 * np.arccos(dots)
    return np.r_[0.0, np.cumsum(dp + TURN_LENGTH * da)]


def phase_along(poses: ArrayLike, pred_s: ArrayLike, pred_poses: ArrayLike, start: int = 0) -> FloatArray:
    """The prediction's phase at each sample of ``poses`` (a reference made from it): the same
    fraction of the path's length. Samples before ``start`` (an approach put in front) are at 0."""
    p = np.asarray(poses, float)
    s = np.asarray(pred_s, float)
    q = np.asarray(pred_poses, float)
    if p.ndim != 2 or p.shape[1] != 7 or q.shape != (len(s), 7) or len(s) < 2:
        raise ValueError("phase_along needs poses (n, 7) and a prediction's phase (N,) with poses (N, 7)")
    out = np.zeros(len(p))
    own = _path_length(p[start:])
    ref = _path_length(q)
    if own[-1] <= 0 or ref[-1] <= 0:
        out[start:] = np.linspace(s[0], s[-1], len(p) - start)
        return out
    out[start:] = np.interp(own / own[-1], ref / ref[-1], s)
    return out


@dataclass
class Blend:
    """A blended reference: the whole trajectory (its time axis is the old one's) and the ramp."""

    trajectory: Trajectory
    t_switch: float  # s into the reference where the blend starts (the two agree before)
    duration: float  # s the ramp lasts
    window: Window  # its splines from shortly before the switch (checked and tabulated from them)
    peak: dict[str, float]  # peak speed, angular speed, acceleration, angular acceleration after the switch


#: s of the reference before a switch that the new splines are built over: the knots are local
#: means every 50 ms and a cubic spline's coupling decays ~4x per knot, so the spline's clamped
#: start 10 knots before the switch changes nothing measurable at the switch (< 1 µm)
WINDOW_BEFORE = 0.5


@dataclass
class Window:
    """The splines of a reference from ``start`` (s into it) on: what changes at a switch is
    splined, checked and tabulated there, not the whole reference again (3x faster for a 25 s
    reference). ``sampler``'s time 0 is ``start``."""

    start: float
    sampler: TrajectorySampler


def window_of(traj: Trajectory, t_switch: float, before: float = WINDOW_BEFORE) -> Window:
    """The reference ``traj`` splined from ``before`` s ahead of ``t_switch`` (on a sample) to its end."""
    j = max(int(np.searchsorted(traj.t, t_switch - before, side="right")) - 1, 0)
    start = float(traj.t[j])
    sub = Trajectory(t=traj.t[j:] - start, poses=traj.poses[j:], gripper=traj.gripper[j:])
    return Window(start, TrajectorySampler(sub))


def tabulate_switch(old: TrajectorySampler, window: Window, t_switch: float, dt: float) -> TrajectorySampler:
    """A control-period table of the whole new reference: the rows of ``old`` before the
    switch (what the arm followed), those of ``window``'s splines from it on."""
    table = getattr(old, "_table", None)
    if table is None or abs(table[0] - dt) > 1e-12:
        table = TrajectorySampler(old.traj, dt=dt)._table
    assert table is not None
    _dt, pos, rot, vel, acc = table
    full = window.sampler.traj
    duration = window.start + full.duration
    n = int(round(duration / dt)) + 1
    k = min(max(int(np.ceil(t_switch / dt - 1e-9)), 0), len(pos), n)
    ts = np.clip(np.arange(k, n) * dt - window.start, 0.0, full.duration)
    sp = window.sampler
    new_pos = sp._pos(ts)
    new_rot = sp._rot(ts).as_matrix()
    new_vel = np.hstack([sp._vel(ts), sp._rot(ts, 1)])
    new_acc = np.hstack([sp._acc(ts), sp._rot(ts, 2)])
    if len(ts):
        new_vel[-1] = new_acc[-1] = 0.0
    traj = Trajectory(
        t=np.r_[old.traj.t[old.traj.t < window.start], window.start + full.t],
        poses=np.vstack([old.traj.poses[old.traj.t < window.start], full.poses]),
        gripper=np.r_[old.traj.gripper[old.traj.t < window.start], full.gripper],
    )
    return TrajectorySampler.from_table(
        traj,
        (
            dt,
            np.vstack([pos[:k], new_pos]),
            np.concatenate([rot[:k], new_rot]),
            np.vstack([vel[:k], new_vel]),
            np.vstack([acc[:k], new_acc]),
        ),
    )


def _peaks(sampler: TrajectorySampler, t_from: float) -> dict[str, float]:
    ts, _p, vel, acc = sampler.dense(0.01)
    _q, om, al = sampler.angular(0.01)
    keep = ts >= t_from - 1e-9
    return {
        "speed": float(np.max(np.linalg.norm(vel[keep], axis=1), initial=0.0)),
        "angular_speed": float(np.max(np.linalg.norm(om[keep], axis=1), initial=0.0)),
        "acceleration": float(np.max(np.linalg.norm(acc[keep], axis=1), initial=0.0)),
        "angular_acceleration": float(np.max(np.linalg.norm(al[keep], axis=1), initial=0.0)),
    }


def _within(peak: dict[str, float], lim: SafetyLimits, margin: float) -> bool:
    return (
        peak["speed"] <= margin * lim.max_speed
        and peak["angular_speed"] <= margin * lim.max_angular_speed
        and peak["acceleration"] <= margin * lim.max_acceleration
        and peak["angular_acceleration"] <= margin * lim.max_angular_acceleration
    )


def blend_reference(
    current: Trajectory,
    phase: ArrayLike,
    t_switch: float,
    pred_s: ArrayLike,
    old_poses: ArrayLike,
    new_poses: ArrayLike,
    limits: SafetyLimits | None = None,
    margin: float = BLEND_MARGIN,
    durations: tuple[float, ...] = BLEND_DURATIONS,
) -> Blend:
    """``current`` (the reference being followed, ``phase`` its samples' phases) blended from
    ``t_switch`` on into the prediction ``new_poses`` that replaces ``old_poses`` (both on the
    phase grid ``pred_s``); raises :class:`BlendError` when no ramp of ``durations`` keeps within
    ``margin`` of the limits and finishes before the motion ends."""
    lim = limits or SafetyLimits()
    ph = np.asarray(phase, float)
    s = np.asarray(pred_s, float)
    old = np.asarray(old_poses, float)
    new = np.asarray(new_poses, float)
    if ph.shape != current.t.shape:
        raise ValueError(f"phase has {ph.size} entries for {len(current.t)} samples")
    if old.shape != (len(s), 7) or new.shape != old.shape:
        raise ValueError("old and new predictions must be (N, 7) on the same phase grid")
    if not 0.0 <= t_switch < current.duration:
        raise BlendError(
            f"the switch at {t_switch:.2f} s is not within the motion (0..{current.duration:.2f} s)"
        )
    d_pos = new[:, :3] - old[:, :3]
    d_rot = (Rotation.from_quat(new[:, 3:]) * Rotation.from_quat(old[:, 3:]).inv()).as_rotvec()
    ahead = current.t > t_switch
    dp = np.column_stack([np.interp(ph[ahead], s, d_pos[:, j]) for j in range(3)])
    dr = np.column_stack([np.interp(ph[ahead], s, d_rot[:, j]) for j in range(3)])
    rot_now = Rotation.from_quat(current.poses[ahead, 3:])
    left = current.duration - t_switch
    tried: list[str] = []
    for T in durations:
        if T > left - 0.05:
            break
        w = min_jerk((current.t[ahead] - t_switch) / T)[:, None]
        poses = current.poses.copy()
        poses[ahead, :3] += w * dp
        poses[ahead, 3:] = (Rotation.from_rotvec(w * dr) * rot_now).as_quat()
        traj = Trajectory(t=current.t.copy(), poses=poses, gripper=current.gripper.copy())
        window = window_of(traj, t_switch)
        peak = _peaks(window.sampler, t_switch - window.start)
        if _within(peak, lim, margin):
            return Blend(traj, float(t_switch), float(T), window, peak)
        tried.append(
            f"{T:.1f} s: {peak['speed']:.2f} m/s, {peak['acceleration']:.2f} m/s², "
            f"{peak['angular_speed']:.2f} rad/s, {peak['angular_acceleration']:.2f} rad/s²"
        )
    raise BlendError(
        f"no blend within {margin:.0%} of the limits finishes in the {left:.2f} s left"
        + (f" (tried {'; '.join(tried)})" if tried else "")
    )
