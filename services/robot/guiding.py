"""``robot/guide``: a person's hand on the floating arm, as a wrench or a desired twist.

Kinesthetic teaching without a body to push: in teaching mode (zero gravity, with or without a
demonstration recording) a device — the keyboard of ``skillweave robot guide``, a scripted path,
a viewer's mouse — streams :class:`~shared.messages.GuideRequest` s and this module turns each
into a push on the end-effector, applied through the backend seam
(:meth:`~services.robot.backend.RobotBackend.apply_guide_wrench`; in simulation the same
``xfrc_applied`` hand the simulated teacher pushes with). The recorded motion is the arm's
physics response to the push, never a written pose.

- **wrench**: applied as sent, capped at a person's 40 N and 6 Nm; a person cannot push faster
  than they move, so the part of the force along the motion is dropped above 0.4 m/s (torque:
  1.2 rad/s).
- **twist**: the hand moves at the twist (capped at 0.4 m/s, 1.2 rad/s) from where it took hold
  of the end-effector, and the simulated teacher's force-limited PD hand (1000 N/m, 141 Ns/m,
  30 Nm/rad, 6 Nms/rad, |F| ≤ 40 N, |τ| ≤ 6 Nm: :class:`services.sim.hand.HandGains`) pulls the
  arm after it, every control cycle. A zero twist holds the arm still (a hand at rest on it).
- **the lease**: a dead-man switch on the wall clock (the person's): when no request arrived for
  :data:`~shared.messages.GUIDE_LEASE_S` (0.1 s) the hand lets go (zero wrench) and the arm
  floats; the next request takes hold anew where the end-effector is then.

Refused, with the reason, outside teaching mode, while e-stopped, while the simulated teacher
runs (its hand is the same body) and when the simulation is not paced to wall time (``speed`` 0:
a 0.1 s lease would be seconds of simulated push). The push is computed in the control thread
right before each physics step, after the step applied any e-stop: an e-stop (or any mode
change) lets go in that very cycle.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from services.robot.control import orientation_error
from shared.messages import GUIDE_LEASE_S, GuideReply, GuideRequest

if TYPE_CHECKING:
    from services.robot.service import RobotService

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GuideLimits:
    """A person's hand: the simulated teacher's (``services.sim.hand``; a test keeps them equal)."""

    max_force: float = 40.0  # N
    max_torque: float = 6.0  # Nm
    max_speed: float = 0.4  # m/s, a person's arm at its peak
    max_turn: float = 1.2  # rad/s, a person's wrist
    stiffness: float = 1000.0  # N/m
    damping: float = 141.0  # Ns/m
    rot_stiffness: float = 30.0  # Nm/rad
    rot_damping: float = 6.0  # Nms/rad


def _cap(v: FloatArray, limit: float) -> tuple[FloatArray, bool]:
    n = float(np.linalg.norm(v))
    return (v * (limit / n), True) if n > limit else (v, False)


def _rotation(rotvec: FloatArray) -> FloatArray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    th = float(np.linalg.norm(rotvec))
    if th < 1e-12:
        return np.eye(3)
    k = rotvec / th
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * (K @ K)


@dataclass
class _Push:
    kind: str  # "wrench" | "twist"
    vec: FloatArray  # (6,) as sent
    frame: str
    received: float  # time.monotonic()


class Guiding:
    """The ``robot/guide`` verb and its hand, for one :class:`RobotService` (see the module)."""

    def __init__(self, service: RobotService, limits: GuideLimits | None = None) -> None:
        self.service = service
        self.limits = limits or GuideLimits()
        self.lease_s = GUIDE_LEASE_S
        self._lock = threading.Lock()
        self._push: _Push | None = None
        self._holding = False  # a non-zero push was applied in the last cycle
        self._ref: tuple[FloatArray, FloatArray] | None = None  # the twist hand's (position, rotation)
        #: what the hand did, for tests and status: cycles pushed, the last push (N, Nm), and when
        self.cycles_pushed = 0
        self.last_force = np.zeros(3)
        self.last_torque = np.zeros(3)
        self.let_go_at: float | None = None  # time.monotonic() when the hand last let go
        self.last_push_at: float | None = None  # time.monotonic() when the last push arrived

    # -- the verb (a Zenoh worker thread) -----------------------------------------------------------
    def refusal(self) -> str | None:
        """Why a push cannot be taken now (None: it can)."""
        svc, robot = self.service, self.service.robot
        why = svc.backend.guide_refusal()
        if why is not None:
            return why
        if robot.mode == "estop" or robot.estop_pending:
            return "e-stop is active; reset it first (skillweave robot mode hold)"
        if svc.teach_running:
            return "the simulated teacher is demonstrating; guide after its run"
        if svc.speed <= 0:
            return (
                "guiding needs the robot paced to wall time (robot --speed > 0, not 0 = as fast as it goes)"
            )
        if robot.mode != "zero_gravity":
            shown = "execute" if robot.mode in ("executing", "streaming") else robot.mode
            return (
                f"guiding needs teaching mode (zero gravity); the robot is in {shown}: start a "
                "demonstration (skillweave robot demo start TASK) or set robot mode zero_gravity"
            )
        return None

    def handle(self, req: GuideRequest) -> GuideReply:
        why = self.refusal()
        if why is not None:
            return GuideReply(ok=False, error=why, lease_s=0.0)
        lim = self.limits
        if req.wrench is not None:
            kind, vec = "wrench", np.asarray(req.wrench, float)
            limited = bool(
                np.linalg.norm(vec[:3]) > lim.max_force or np.linalg.norm(vec[3:]) > lim.max_torque
            )
        else:
            assert req.twist is not None
            kind, vec = "twist", np.asarray(req.twist, float)
            limited = bool(np.linalg.norm(vec[:3]) > lim.max_speed or np.linalg.norm(vec[3:]) > lim.max_turn)
        with self._lock:
            self._push = _Push(kind, vec.copy(), req.frame, time.monotonic())
            self.last_push_at = self._push.received
        return GuideReply(lease_s=self.lease_s, limited=limited)

    # -- the hand (the control thread, every cycle, right before the physics step) ---------------------
    def on_cycle(self) -> None:
        with self._lock:
            push = self._push
        now = time.monotonic()
        if push is not None and now - push.received > self.lease_s:
            with self._lock:
                if self._push is push:
                    self._push = None
            push = None
        if push is None or self.refusal() is not None:
            self._let_go(now)
            return
        s = self.service.driver.state()
        vec = push.vec
        if push.frame == "ee":  # the end-effector's axes as they are now
            vec = np.r_[s.ee_rot @ vec[:3], s.ee_rot @ vec[3:]]
        if push.kind == "wrench":
            F, T = self._wrench(vec, s.ee_twist)
            self._ref = None
        else:
            F, T = self._follow(vec, s.ee_pose[:3], s.ee_rot, s.ee_twist)
        self.service.backend.apply_guide_wrench(F, T)
        self._holding = True
        self.cycles_pushed += 1
        self.last_force, self.last_torque = F, T

    def _let_go(self, now: float) -> None:
        self._ref = None
        if self._holding:
            self.service.backend.apply_guide_wrench(np.zeros(3), np.zeros(3))
            self._holding = False
            self.last_force, self.last_torque = np.zeros(3), np.zeros(3)
            self.let_go_at = now

    def _wrench(self, vec: FloatArray, twist: FloatArray) -> tuple[FloatArray, FloatArray]:
        lim = self.limits
        F, _ = _cap(vec[:3].copy(), lim.max_force)
        T, _ = _cap(vec[3:].copy(), lim.max_torque)
        for part, vel, top in ((F, twist[:3], lim.max_speed), (T, twist[3:], lim.max_turn)):
            n = float(np.linalg.norm(vel))
            if n > top:  # a person pushes no faster than they move
                u = vel / n
                along = float(part @ u)
                if along > 0:
                    part -= along * u
        return F, T

    def _follow(
        self, vec: FloatArray, p: FloatArray, R: FloatArray, twist: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The PD hand moving at ``vec`` from where it took hold; it slips (its reference stays
        within the force limit's reach) rather than winding up when the arm is blocked."""
        lim = self.limits
        dt = self.service.driver.dt
        v, _ = _cap(vec[:3], lim.max_speed)
        w, _ = _cap(vec[3:], lim.max_turn)
        if self._ref is None:
            self._ref = (p.copy(), R.copy())
        p_ref, R_ref = self._ref
        p_ref = p_ref + v * dt
        R_ref = _rotation(w * dt) @ R_ref
        e, _ = _cap(p_ref - p, lim.max_force / lim.stiffness)
        er, _ = _cap(orientation_error(R_ref, R), lim.max_torque / lim.rot_stiffness)
        self._ref = (p + e, _rotation(er) @ R)
        F, _ = _cap(lim.stiffness * e + lim.damping * (v - twist[:3]), lim.max_force)
        T, _ = _cap(lim.rot_stiffness * er + lim.rot_damping * (w - twist[3:]), lim.max_torque)
        return F, T
