"""Time-stamped end-effector trajectories: validation, smooth interpolation, simple generators.

A :class:`Trajectory` is what the robot executes and what a skill predicts: times ``t`` (N,)
in seconds from the start, poses (N, 7) ``[x y z qx qy qz qw]`` in the robot base frame,
gripper openings (N,) in ``[0, 1]`` (1 = open) and optionally a position covariance (N, 3, 3).
:class:`TrajectorySampler` turns it into a twice-differentiable reference — a clamped cubic
spline through the positions and a rotation spline (``scipy.spatial.transform.RotationSpline``)
through the orientations — so the impedance controller gets a velocity and acceleration to
feed forward, not finite differences of a staircase.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline, Slerp

from services.robot.control import CartesianTarget
from shared.geometry import quat_angle

FloatArray = NDArray[np.float64]


class TrajectoryError(ValueError):
    """A trajectory that is malformed (shapes, NaN, time not increasing)."""


class Cancelled(Exception):
    """Work on a trajectory abandoned because its caller no longer wants the answer."""


#: m: no coordinate of a usable pose is farther from the base than this. Why: a finite but huge
#: value (x = 1e308) overflows the spline into an all-NaN reference, and NaN passes every ``<``
#: / ``>`` comparison of the safety checks; anything this far is refused here, the workspace
#: check refuses the rest.
MAX_COORDINATE = 100.0
#: how far a quaternion's norm may be from 1 before the pose is refused as malformed (rounding
#: to 4 decimals gives 1e-4; a quaternion off by more is not a rotation someone meant)
QUATERNION_NORM_TOLERANCE = 0.01


@dataclass
class Trajectory:
    t: FloatArray
    poses: FloatArray
    gripper: FloatArray
    covariance: FloatArray | None = None

    @classmethod
    def from_arrays(
        cls,
        t: ArrayLike,
        poses: ArrayLike,
        gripper: ArrayLike | None = None,
        covariance: ArrayLike | None = None,
    ) -> Trajectory:
        """Validated trajectory; raises :class:`TrajectoryError` saying what is wrong."""
        t_a = np.asarray(t, dtype=np.float64).reshape(-1)
        p_a = np.asarray(poses, dtype=np.float64)
        if p_a.ndim != 2 or p_a.shape[1] != 7:
            raise TrajectoryError(f"poses must have shape (N, 7), got {p_a.shape}")
        n = len(p_a)
        if n < 2:
            raise TrajectoryError("a trajectory needs at least 2 points")
        if t_a.shape != (n,):
            raise TrajectoryError(f"t has {t_a.size} entries for {n} poses")
        g_a = np.ones(n) if gripper is None else np.asarray(gripper, dtype=np.float64).reshape(-1)
        if g_a.shape != (n,):
            raise TrajectoryError(f"gripper has {g_a.size} entries for {n} poses")
        for name, arr in (("t", t_a), ("poses", p_a), ("gripper", g_a)):
            if not np.all(np.isfinite(arr)):
                raise TrajectoryError(f"{name} contains NaN or infinite values")
        if np.any(np.diff(t_a) <= 0):
            i = int(np.argmax(np.diff(t_a) <= 0))
            raise TrajectoryError(f"time must increase strictly (t[{i + 1}] = {t_a[i + 1]} after {t_a[i]})")
        big = np.abs(p_a[:, :3]) > MAX_COORDINATE
        if np.any(big):
            i, j = (int(k) for k in np.argwhere(big)[0])
            raise TrajectoryError(
                f"pose {i} has {'xyz'[j]} = {p_a[i, j]:.3g} m, not a usable coordinate "
                f"(|value| <= {MAX_COORDINATE:g} m)"
            )
        qn = np.linalg.norm(p_a[:, 3:], axis=1)
        if np.any(qn < 1e-6):
            raise TrajectoryError("a pose has a zero quaternion")
        off = np.abs(qn - 1.0) > QUATERNION_NORM_TOLERANCE
        if np.any(off):
            i = int(np.argmax(off))
            raise TrajectoryError(
                f"pose {i} has a quaternion of norm {qn[i]:.4g}, not a unit quaternion "
                f"(tolerance {QUATERNION_NORM_TOLERANCE})"
            )
        p_a = p_a.copy()
        p_a[:, 3:] /= qn[:, None]
        cov = None
        if covariance is not None:
            cov = np.asarray(covariance, dtype=np.float64)
            if cov.shape[0] != n or not np.all(np.isfinite(cov)):
                raise TrajectoryError(f"covariance must be finite with {n} entries, got shape {cov.shape}")
        return cls(t=t_a - t_a[0], poses=p_a, gripper=np.clip(g_a, 0.0, 1.0), covariance=cov)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def prepend(self, other: Trajectory) -> Trajectory:
        """``other`` followed by this trajectory (shifted in time; the shared point is dropped)."""
        t = np.r_[other.t, other.t[-1] + self.t[1:]]
        return Trajectory(
            t=t,
            poses=np.vstack([other.poses, self.poses[1:]]),
            gripper=np.r_[other.gripper, self.gripper[1:]],
        )


class TrajectorySampler:
    """Smooth reference (pose, twist, its rate, gripper) at any time of a :class:`Trajectory`.

    Dense input (samples closer than ``knot_spacing``, e.g. a 100 Hz recording) is not
    interpolated sample by sample — differentiating millimetre jitter twice would feed
    metre-per-second² spikes forward — but through knots every ``knot_spacing`` seconds whose
    positions are the local mean of the samples (a moving average over one knot spacing); the
    first and last poses are kept exactly. Sparse input (a skill's prediction) passes as it is.

    With ``dt`` the reference is tabulated once on that grid (the control period), so each
    control cycle is a table look-up instead of two spline evaluations.
    """

    def __init__(self, traj: Trajectory, dt: float | None = None, knot_spacing: float = 0.05) -> None:
        self.traj = traj
        self._table: tuple[float, FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        self._knot_spacing = knot_spacing
        self._build_splines()
        if dt is not None:
            ts = np.arange(0.0, self.duration + 0.5 * dt, dt)
            vel = np.hstack([self._vel(ts), self._rot(ts, 1)])
            acc = np.hstack([self._acc(ts), self._rot(ts, 2)])
            vel[0] = vel[-1] = 0.0
            acc[0] = acc[-1] = 0.0
            self._table = (dt, self._pos(ts), self._rot(ts).as_matrix(), vel, acc)

    def _build_splines(self) -> None:
        t_k, p_k, q_k = _knots(self.traj, self._knot_spacing)
        self._pos = CubicSpline(t_k, p_k, bc_type="clamped", axis=0)
        self._rot = RotationSpline(
            t_k, Rotation.from_quat(q_k)
        )  # relative rotations: quaternion signs do not matter
        self._vel = self._pos.derivative(1)
        self._acc = self._pos.derivative(2)

    @classmethod
    def from_table(
        cls,
        traj: Trajectory,
        table: tuple[float, FloatArray, FloatArray, FloatArray, FloatArray],
        knot_spacing: float = 0.05,
    ) -> TrajectorySampler:
        """A sampler over a reference tabulated elsewhere (``(dt, positions (n, 3), rotation
        matrices (n, 3, 3), twists (n, 6), their rates (n, 6))``, as ``dt`` builds it): the robot's
        checker process sends it, so the control process builds no spline. The splines (for
        :meth:`dense`, :meth:`angular`) are built on first use."""
        self = cls.__new__(cls)
        self.traj = traj
        self._knot_spacing = knot_spacing
        dt, pos, rot, vel, acc = table
        n = len(pos)
        if not (len(rot) == len(vel) == len(acc) == n) or n < 1 or abs((n - 1) * dt - traj.duration) > dt:
            raise TrajectoryError(f"a tabulated reference of {n} rows does not fit {traj.duration:.3f} s")
        self._table = (float(dt), pos, rot, vel, acc)
        return self

    def __getattr__(self, name: str) -> object:
        # splines of a sampler made from a table, built when first needed
        if name in ("_pos", "_rot", "_vel", "_acc") and "traj" in self.__dict__:
            self._build_splines()
            return self.__dict__[name]
        raise AttributeError(name)

    @property
    def duration(self) -> float:
        return self.traj.duration

    def target(self, t: float) -> CartesianTarget:
        if self._table is not None:
            dt, pos, rot, vel, acc = self._table
            i = min(max(int(round(t / dt)), 0), len(pos) - 1)
            if t >= self.duration:
                return CartesianTarget(position=pos[-1], rotation=rot[-1])
            return CartesianTarget(position=pos[i], rotation=rot[i], velocity=vel[i], acceleration=acc[i])
        tc = float(np.clip(t, 0.0, self.duration))
        p = self._pos(tc)
        R = self._rot(tc).as_matrix()
        if t >= self.duration or t <= 0.0:
            v = np.zeros(6)
            a = np.zeros(6)
        else:
            w = self._rot(tc, 1)
            al = self._rot(tc, 2)
            v = np.r_[self._vel(tc), w]
            a = np.r_[self._acc(tc), al]
        return CartesianTarget(position=np.asarray(p), rotation=np.asarray(R), velocity=v, acceleration=a)

    def gripper(self, t: float) -> float:
        """Commanded gripper opening at ``t``: the latest sample's value, thresholded (open ≥ 0.5)."""
        i = int(np.searchsorted(self.traj.t, t, side="right")) - 1
        i = min(max(i, 0), len(self.traj.t) - 1)
        return 1.0 if self.traj.gripper[i] >= 0.5 else 0.0

    def dense(self, dt: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Samples every ``dt``: times, positions (n, 3), linear velocities, linear accelerations."""
        ts = np.arange(0.0, self.duration + 1e-9, dt)
        return ts, self._pos(ts), self._vel(ts), self._acc(ts)

    def angular(self, dt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Rotations (n, 4 quats), angular velocity (n, 3) and acceleration (n, 3) every ``dt``."""
        ts = np.arange(0.0, self.duration + 1e-9, dt)
        return self._rot(ts).as_quat(), self._rot(ts, 1), self._rot(ts, 2)


def _knots(traj: Trajectory, spacing: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Spline knots: the samples themselves, or for dense input local means every ``spacing`` s."""
    t, pos, quat = traj.t, traj.poses[:, :3], traj.poses[:, 3:]
    if len(t) < 4 or float(np.median(np.diff(t))) >= spacing * 0.6 or traj.duration < 3 * spacing:
        return t, pos, quat
    n = max(int(round(traj.duration / spacing)), 2)
    t_k = np.linspace(0.0, traj.duration, n + 1)
    half = spacing / 2
    p_k = np.empty((len(t_k), 3))
    for i, tk in enumerate(t_k):
        sel = (t >= tk - half) & (t <= tk + half)
        p_k[i] = pos[sel].mean(axis=0) if np.any(sel) else pos[int(np.argmin(np.abs(t - tk)))]
    p_k[0], p_k[-1] = pos[0], pos[-1]
    q_k = Slerp(t, Rotation.from_quat(quat))(t_k).as_quat()  # orientations at exactly the knot times
    return t_k, p_k, q_k


def min_jerk(s: ArrayLike) -> FloatArray:
    """Minimum-jerk blend 10s³ − 15s⁴ + 6s⁵ for s in [0, 1]."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    return np.asarray(s**3 * (10 - 15 * s + 6 * s * s))


def straight_line(
    start: ArrayLike, end: ArrayLike, speed: float, ramp: float = 0.3, rate: float = 100.0
) -> Trajectory:
    """Straight line from pose ``start`` to ``end`` (same orientation as start) cruising at ``speed``.

    The velocity ramps up and down smoothly over ``ramp`` seconds (minimum-jerk acceleration).
    """
    p0 = np.asarray(start, dtype=np.float64)
    p1 = np.asarray(end, dtype=np.float64)
    L = float(np.linalg.norm(p1[:3] - p0[:3]))
    cruise = max(L / speed - ramp, 0.0)
    T = cruise + 2 * ramp
    ts = np.arange(0.0, T + 1e-9, 1.0 / rate)
    if ts[-1] < T:
        ts = np.r_[ts, T]
    # velocity profile: v(t) = speed * blend up, cruise, blend down; integrate for distance
    fine = np.linspace(0.0, T, 20001)
    up = min_jerk(fine / ramp)
    down = min_jerk((T - fine) / ramp)
    v = speed * np.minimum(up, down)
    dist = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(fine))])
    dist *= L / dist[-1]
    s = np.interp(ts, fine, dist) / L
    pos = p0[:3] + s[:, None] * (p1[:3] - p0[:3])
    poses = np.hstack([pos, np.tile(p0[3:], (len(ts), 1))])
    return Trajectory.from_arrays(ts, poses)


def point_to_point(
    start: ArrayLike, end: ArrayLike, duration: float, rate: float = 100.0, gripper: float = 1.0
) -> Trajectory:
    """Minimum-jerk motion between two poses (position and orientation) in ``duration`` seconds."""
    p0 = np.asarray(start, dtype=np.float64)
    p1 = np.asarray(end, dtype=np.float64)
    n = max(int(np.ceil(duration * rate)) + 1, 2)
    ts = np.linspace(0.0, duration, n)
    s = min_jerk(ts / duration)
    r0 = Rotation.from_quat(p0[3:])
    rel = (r0.inv() * Rotation.from_quat(p1[3:])).as_rotvec()
    rots = r0 * Rotation.from_rotvec(s[:, None] * rel[None, :])
    pos = p0[:3] + s[:, None] * (p1[:3] - p0[:3])
    return Trajectory.from_arrays(ts, np.hstack([pos, rots.as_quat()]), np.full(n, gripper))


def retime(
    traj: Trajectory,
    max_speed: float,
    max_angular_speed: float,
    max_acceleration: float,
    max_angular_acceleration: float = 8.0,
    margin: float = 0.8,
    iterations: int = 6,
    cancelled: Callable[[], bool] | None = None,
) -> Trajectory:
    """The same path and gripper sequence, slowed down locally where it is too fast.

    A smooth time warp: at every instant the needed slow-down factor is the largest of
    speed / (margin · limit) and sqrt(acceleration / (margin · limit)) (linear and angular),
    widened and smoothed over ~0.2 s so the warp itself adds little acceleration; new time is
    the integral of that factor, and the path is resampled every 10 ms of new time. Repeated
    until the reference respects the limits (if it has not after ``iterations``, the result is
    stretched uniformly by the worst remaining factor). Parts that were slow enough keep their pace, so a
    prediction that hops between two frames in half a second becomes a motion the arm can
    follow instead of a rejection. The gripper switches at the same points of the path.
    ``cancelled`` is polled before each pass (:class:`Cancelled` is raised when it says so).
    """
    from scipy.ndimage import gaussian_filter1d, maximum_filter1d

    cur = traj
    step = 0.01
    for it in range(iterations):
        if cancelled is not None and cancelled():
            raise Cancelled("retiming abandoned")
        sampler = TrajectorySampler(cur)
        ts, _pos, vel, acc = sampler.dense(step)
        _q, om, al = sampler.angular(step)
        f = np.maximum.reduce(
            [
                np.ones(len(ts)),
                np.linalg.norm(vel, axis=1) / (margin * max_speed),
                np.linalg.norm(om, axis=1) / (margin * max_angular_speed),
                np.sqrt(np.linalg.norm(acc, axis=1) / (margin * max_acceleration)),
                np.sqrt(np.linalg.norm(al, axis=1) / (margin * max_angular_acceleration)),
            ]
        )
        # a reference that ends (or starts) moving would be stopped by the spline's clamped end
        # within one knot: ease out (in) over the last (first) 0.5 s instead
        # (the turn as well: a prediction that starts turning meets the approach, which ends at
        # rest, with an angular-acceleration spike; measured 8.8 rad/s² at that junction)
        ease = np.ones(len(ts))
        window = min(0.5, cur.duration / 4)
        for i, j, u in ((-2, -1, (ts - (cur.duration - window)) / window), (0, 1, (window - ts) / window)):
            dt_end = float(cur.t[j] - cur.t[i])
            v_end = float(np.linalg.norm(cur.poses[j, :3] - cur.poses[i, :3])) / dt_end
            w_end = float(quat_angle(cur.poses[i, 3:], cur.poses[j, 3:])) / dt_end
            fast = max(v_end / 0.01, w_end / 0.05)
            if v_end > 0.02 or w_end > 0.1:
                uu = np.clip(u, 0.0, 1.0)
                ease = np.maximum(ease, 1.0 + (fast - 1.0) * uu**2)
        # settled when every peak is within its limit (f is relative to margin · limit, and for
        # accelerations it is a square root: within the limit means f ≤ 1/√margin, not 1/margin,
        # which let accelerations through at 1.25× their limit)
        within = max(
            float(np.max(np.linalg.norm(vel, axis=1))) / max_speed,
            float(np.max(np.linalg.norm(om, axis=1))) / max_angular_speed,
            float(np.max(np.linalg.norm(acc, axis=1))) / max_acceleration,
            float(np.max(np.linalg.norm(al, axis=1))) / max_angular_acceleration,
        )
        if within <= 1.0 and np.all(ease <= 1.0):
            return cur
        last = it == iterations - 1
        if last:
            # the warp has not settled: one uniform stretch by the worst factor ends it (speeds
            # fall with it, accelerations with its square), resampled densely like every pass
            f = np.full(len(ts), max(1.0, float(np.max(f))))
        else:
            f = gaussian_filter1d(maximum_filter1d(f, size=21, mode="nearest"), sigma=8, mode="nearest")
            # the ease is a floor, not a second factor: a fast start is slowed once
            f = np.maximum(np.maximum(f, 1.0), ease)
        tau = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(ts))])
        # resampled densely (every 10 ms, as a recording): the robot's sampler then builds the
        # same spline from it whether or not an approach segment is put in front of it (a sparse
        # trajectory behind a dense approach is re-knotted, and its peaks move)
        n = max(int(np.ceil(tau[-1] / 0.01)), 2)
        tau_grid = np.linspace(0.0, tau[-1], n + 1)
        src = np.interp(tau_grid, tau, ts)
        src[-1] = cur.duration
        pos = sampler._pos(src)
        quat = sampler._rot(src).as_quat()
        gi = np.clip(np.searchsorted(cur.t, src, side="right") - 1, 0, len(cur.t) - 1)
        cur = Trajectory(t=tau_grid, poses=np.hstack([pos, quat]), gripper=cur.gripper[gi])
        if last:
            return cur
    return cur
