"""Executions on the bus: checked in a worker thread (or the preparer process), started by the
control thread, with deadlines and live commanders.

A mixin of :class:`services.robot.service.RobotService`, split from it along this seam; the
module docstring of :mod:`services.robot.service` describes the protocol (deadlines, commanders,
``robot/home`` without one).
"""

from __future__ import annotations

import functools
import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from services.robot.arm import ExecutionRejected, PreparedExecution
from services.robot.preparer import PrepareRefused
from services.robot.safety import Cancelled, Rejection, check_request_size
from services.robot.timing import prepare_execution
from services.robot.trajectory import MAX_COORDINATE, QUATERNION_NORM_TOLERANCE
from services.robot.workcell import home_pose
from shared.geometry import quat_angle
from shared.keys import timeout
from shared.messages import (
    Empty,
    EpisodeStarted,
    ExecuteReply,
    ExecuteRequest,
    ExecutionStarted,
    Reply,
)
from shared.messages import ExecutionRejected as ExecutionRejectedEvent

if TYPE_CHECKING:
    from services.robot.arm import Robot
    from services.robot.backend import RobotBackend
    from services.robot.preparer import Preparer
    from shared.bus import Bus

log = logging.getLogger("skillweave.robot")

COMMAND_TIMEOUT = 5.0  # s a verb waits for the control thread at most
#: s a verb's server side leaves of its caller's timeout (shared.keys.TIMEOUTS): a command not
#: taken by the control thread by then is dropped before the caller gives up, never run later
VERB_MARGIN_S = 0.5
#: s after a ``robot/execute`` request arrived by which it must have started or it is refused
#: (``expired``) and dropped: inside the 5 s callers wait by default (``TIMEOUTS["robot.execute"]``)
EXECUTE_DEADLINE_S = timeout("robot.execute") - 1.0
#: s before the caller's own timeout (``ExecuteRequest.reply_timeout``) by which the robot has
#: answered: a request not started by then is refused, so no caller is told "timeout" while its
#: motion starts later
REPLY_MARGIN_S = 1.0
#: s the robot waits at most to start a request, whatever its caller is ready to wait
MAX_START_WAIT_S = 30.0


def start_within(reply_timeout: float | None) -> float:
    """s after its arrival by which an execute request must have started, else it never does."""
    if reply_timeout is None:
        return EXECUTE_DEADLINE_S
    return min(max(reply_timeout - REPLY_MARGIN_S, 0.05), MAX_START_WAIT_S)


#: s the e-stop / stop verb waits for the control loop to apply the flag before answering
#: (one cycle is 2 ms; a loaded machine takes longer, and the flag is set whatever happens)
ESTOP_ACK_WAIT_S = 0.04
#: s the execute verb waits for a liveliness query when the commander's token was not seen yet
COMMANDER_QUERY_S = 0.5
#: ``robot/home`` (no commander) is accepted only as a short move: within this of home
HOME_UNSUPERVISED_M = 0.15
HOME_UNSUPERVISED_RAD = float(np.deg2rad(30.0))


def verb_wait(verb: str) -> float:
    """How long a verb's server side waits for the control thread (see :data:`VERB_MARGIN_S`)."""
    return max(0.2, min(COMMAND_TIMEOUT, timeout(verb) - VERB_MARGIN_S))


def verb_wait_long(verb: str) -> float:
    """The same for verbs that wait for long work (no :data:`COMMAND_TIMEOUT` cap)."""
    return max(0.2, timeout(verb) - VERB_MARGIN_S)


@dataclass
class _Job:
    """One execution request on its way through the worker thread to the control thread.

    ``state``: pending → preparing → started | refused | cancelled; ``cancelled`` is final
    (set by the waiting verb at its deadline, or by e-stop / stop) and the control thread never
    starts a cancelled or expired job."""

    t: Any
    pose: Any
    gripper: Any
    commander: str | None
    execution_id: str | None
    retime: bool
    skill: str | None
    deadline: float
    start_within: float = EXECUTE_DEADLINE_S  # s from arrival to the deadline (for the reason)
    checked_at: float = 0.0  # when the commander was found alive
    state: str = "pending"
    why: str = ""
    execution: str | None = None
    duration: float = 0.0
    rejection: Rejection | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    done: threading.Event = field(default_factory=threading.Event)

    def cancel(self, why: str) -> bool:
        """Cancel unless it started already; True when it is (now) cancelled."""
        with self.lock:
            if self.state in ("pending", "preparing"):
                self.state, self.why = "cancelled", why
            return self.state == "cancelled"

    def dead(self) -> bool:
        return self.state == "cancelled" or time.monotonic() > self.deadline


class ExecutionMixin:
    """``robot/execute`` and ``robot/home``: requests through the worker to the control thread."""

    # provided by RobotService (the attributes this mixin works with)
    bus: Bus
    robot: Robot
    backend: RobotBackend
    preparing: _Job | None
    _alive: set[str]
    _announced: set[str]
    _exec_episode: dict[str, str]
    _gone_at: dict[str, float]
    _job_list: dict[int, _Job]
    _jobs: queue.Queue[_Job]
    _jobs_lock: threading.Lock
    _kinematics: Any
    _preparer: Preparer | None
    _stop: threading.Event
    call: Callable[..., Any]

    def _commander_alive(self, name: str, until: float) -> bool:
        if name in self._alive:
            return True
        wait = min(COMMANDER_QUERY_S, until - time.monotonic())
        if wait <= 0:
            return False
        try:
            replies = self.bus.session.liveliness().get(self.bus.keys.alive(name), timeout=wait)
            return any(r.ok is not None for r in replies)
        except Exception:  # noqa: BLE001 - a closing session: not alive
            return False

    def _refused(self, job: _Job | None, execution_id: str | None, rejection: Rejection) -> ExecuteReply:
        try:
            self.bus.emit(ExecutionRejectedEvent(execution_id=execution_id or "", reasons=[str(rejection)]))
        except Exception:  # noqa: BLE001 - the caller gets the reply whatever happens
            log.exception("could not publish the rejection")
        return ExecuteReply(
            ok=False, error=str(rejection), execution_id=execution_id, reasons=[str(rejection)]
        )

    def _submit(self, job: _Job) -> ExecuteReply | None:
        """Queue ``job`` for the worker and wait for it until its deadline; an error reply, or
        None once it started."""
        with self._jobs_lock:
            self._job_list[id(job)] = job
        try:
            self._jobs.put(job)
            job.done.wait(max(0.0, job.deadline - time.monotonic()))
            if not job.done.is_set():
                job.cancel(f"not started within {job.start_within:.1f} s of its arrival")
                job.done.wait(0.2)  # a start in progress finishes (the caller waits 1 s more)
            with job.lock:
                state = job.state
                if state in ("pending", "preparing"):  # still running: it will never start now
                    job.state = state = "cancelled"
                    job.why = job.why or f"not started within {job.start_within:.1f} s of its arrival"
            if state == "started":
                return None
            if state == "cancelled":
                return self._refused(
                    job, job.execution_id, Rejection("expired", f"{job.why}; it will not run")
                )
            return self._refused(job, job.execution_id, job.rejection or Rejection("refused", job.why))
        finally:
            with self._jobs_lock:
                self._job_list.pop(id(job), None)

    def _prepare_loop(self) -> None:
        """The worker thread: prepares one request at a time, then hands it to the control thread."""
        while not self._stop.is_set():
            try:
                job = self._jobs.get(timeout=0.2)
            except queue.Empty:
                continue
            self.preparing = job
            try:
                self._prepare(job)
            except Exception as exc:  # noqa: BLE001 - never lose the worker
                log.exception("preparing execution %s failed", job.execution_id)
                with job.lock:
                    if job.state in ("pending", "preparing"):
                        job.state, job.rejection = (
                            "refused",
                            Rejection("error", f"{type(exc).__name__}: {exc}"),
                        )
            finally:
                self.preparing = None
                job.done.set()

    def _prepare_job(self, job: _Job, start: Any) -> PreparedExecution:
        """Prepare ``job`` from the arm state ``start``: in the preparer process (never slowing
        the control loop), or in this thread when the service runs without one or it is not
        ready (starting up, or restarting after a cancelled request)."""
        if self._preparer is not None and self._preparer.ready:
            try:
                traj, sampler = self._preparer.prepare(
                    {
                        "t": np.asarray(job.t, float),
                        "pose": np.asarray(job.pose, float),
                        "gripper": np.asarray(job.gripper, float),
                        "skill": bool(job.skill) and self._timeable(job),
                        "retime": bool(job.retime),
                        "q": np.asarray(start.q, float),
                        "ee": np.asarray(start.ee_pose, float),
                    },
                    job.dead,
                )
            except PrepareRefused as exc:
                raise ExecutionRejected(exc.rejection) from None
            return PreparedExecution(
                id=job.execution_id or uuid.uuid4().hex[:12],
                trajectory=traj,
                sampler=sampler,
                commander=job.commander,
                q_start=np.asarray(start.q, float).copy(),
                ee_start=np.asarray(start.ee_pose, float).copy(),
            )
        t, pose, gripper = self._timed_for_execution(job, cancelled=job.dead)
        return self.robot.prepare(
            t,
            pose,
            gripper,
            commander=job.commander,
            execution_id=job.execution_id,
            retime=job.retime,
            start=start,
            kinematics=self._kinematics,
            cancelled=job.dead,
            check_size=False,
        )

    def _prepare(self, job: _Job) -> None:
        with job.lock:
            if job.state != "pending" or job.dead():
                job.state = "cancelled"
                job.why = job.why or "its deadline passed while it waited to be prepared"
                return
            job.state = "preparing"
        try:
            for attempt in range(2):
                start = self.robot.state  # the latest step's reading (never mutated afterwards)
                prep = self._prepare_job(job, start)
                try:
                    swap = functools.partial(self._swap, job, prep)
                    self.call(swap, timeout=max(0.05, job.deadline - time.monotonic()))
                    return
                except ExecutionRejected as exc:
                    if exc.rejection.code != "moved" or attempt == 1:
                        raise
                    log.info("execution %s: %s; checking again", job.execution_id, exc.rejection.reason)
        except ExecutionRejected as exc:
            with job.lock:
                if job.state == "preparing":
                    job.state, job.rejection = "refused", exc.rejection
        except (Cancelled, TimeoutError):
            with job.lock:
                if job.state == "preparing":
                    job.state = "cancelled"
                    job.why = job.why or f"not started within {job.start_within:.1f} s of its arrival"

    def _swap(self, job: _Job, prep: PreparedExecution) -> str:
        """Control thread: start the prepared execution unless its request is dead."""
        with job.lock:
            if job.state != "preparing" or time.monotonic() > job.deadline:
                if job.state == "preparing":
                    job.state = "cancelled"
                    job.why = f"not started within {job.start_within:.1f} s of its arrival"
                raise Cancelled(job.why)
            c = job.commander
            if c is not None and c not in self._alive and self._gone_at.get(c, -1.0) >= job.checked_at:
                raise ExecutionRejected(Rejection("commander", f"commander {c!r} left the bus"))
            ex_id = self.robot.start_prepared(prep)
            job.state, job.execution = "started", ex_id
            job.duration = prep.sampler.duration
            return ex_id

    def _h_execute(self, req: ExecuteRequest) -> Reply:
        arrived = time.monotonic()
        tr = req.trajectory
        too_big = check_request_size(tr.t, tr.pose, tr.gripper, tr.position_cov)
        if too_big is not None:
            return self._refused(None, req.execution_id, too_big)
        wait = start_within(req.reply_timeout)
        job = _Job(
            t=tr.t,
            pose=tr.pose,
            gripper=tr.gripper,
            commander=req.commander,
            execution_id=req.execution_id,
            retime=req.retime,
            skill=req.skill,
            deadline=arrived + wait,
            start_within=wait,
        )
        if not req.commander:
            return self._refused(
                job,
                req.execution_id,
                Rejection("commander", "a motion needs a commander: the caller's own bus service name"),
            )
        if not self._commander_alive(req.commander, job.deadline):
            return self._refused(
                job,
                req.execution_id,
                Rejection(
                    "commander",
                    f"commander {req.commander!r} holds no liveliness token on the bus; a motion "
                    "needs a live commander (pass your own bus service name)",
                ),
            )
        job.checked_at = time.monotonic()
        try:
            self.robot._refuse_busy()
        except ExecutionRejected as exc:
            return self._refused(job, req.execution_id, exc.rejection)
        failed = self._submit(job)
        if failed is not None:
            return failed
        ex_id = str(job.execution)
        self.bus.emit(
            ExecutionStarted(execution_id=ex_id, skill=req.skill, duration=job.duration, n_points=len(tr.t))
        )
        if req.episode:
            from services.robot.teaching import scene_from_poses  # (teaching imports this module)

            ep = f"exec_{ex_id}"
            self._exec_episode[ex_id] = ep  # before the emit: an end in between still closes it
            self.bus.emit(
                EpisodeStarted(
                    episode_id=ep,
                    kind="execution",
                    skill=req.skill,
                    scene=scene_from_poses(self.backend.object_poses() or {}),
                    scene_source="ground_truth",
                )
            )
            # states name the episode only once its start is out (a recorder restarted now
            # resumes it; one that sees a state first would otherwise guess)
            self._announced.add(ep)
        return ExecuteReply(execution_id=ex_id)

    @staticmethod
    def _timeable(req: Any) -> bool:
        """Whether a request's arrays are sane enough to be timed (else the checks say why)."""
        tr = getattr(req, "trajectory", req)
        t = np.asarray(tr.t, float)
        poses = np.asarray(tr.pose, float)
        gripper = np.asarray(tr.gripper, float)
        if check_request_size(t, poses, gripper) is not None:
            return False  # refused by the limits, not timed
        with np.errstate(all="ignore"):
            return (
                t.ndim == 1
                and len(t) >= 3
                and poses.shape == (len(t), 7)
                and gripper.shape == (len(t),)
                and bool(np.all(np.isfinite(poses)))
                and bool(np.all(np.isfinite(t)))
                and bool(np.all(np.diff(t) > 0))
                and bool(np.all(np.abs(poses[:, :3]) <= MAX_COORDINATE))
                and bool(
                    np.all(np.abs(np.linalg.norm(poses[:, 3:], axis=1) - 1.0) <= QUATERNION_NORM_TOLERANCE)
                )
            )

    @classmethod
    def _timed_for_execution(
        cls, req: Any, cancelled: Callable[[], bool] | None = None
    ) -> tuple[Any, Any, Any]:
        """A skill's prediction brought to rest and slowed to the limits
        (:func:`services.robot.timing.prepare_execution`) instead of being refused for the
        demonstrations' pace; anything else (no skill named, or too malformed to time: the
        checks then say why) as sent. ``req`` has ``t``, ``pose``, ``gripper`` and ``skill``
        (a job) or a ``trajectory`` (an :class:`ExecuteRequest`)."""
        tr = getattr(req, "trajectory", req)
        if req.skill and cls._timeable(req):
            t = np.asarray(tr.t, float)
            before = float(t[-1] - t[0])
            t, poses, gripper = prepare_execution(
                t, np.asarray(tr.pose, float), np.asarray(tr.gripper, float), cancelled=cancelled
            )
            log.info(
                "prediction of %s timed for the limits: %.1f s -> %.1f s", req.skill, before, float(t[-1])
            )
            return t, poses, gripper
        return tr.t, tr.pose, tr.gripper

    def _h_home(self, _req: Empty) -> Reply:
        home = home_pose()
        s = self.robot.state
        dist = float(np.linalg.norm(s.ee_pose[:3] - home[:3]))
        ang = float(quat_angle(s.ee_pose[3:], home[3:]))
        if dist > HOME_UNSUPERVISED_M or ang > HOME_UNSUPERVISED_RAD:
            rej = Rejection(
                "commander",
                f"the arm is {dist:.2f} m and {np.degrees(ang):.0f}° from home: robot/home moves without "
                f"a commander only within {HOME_UNSUPERVISED_M} m and "
                f"{np.degrees(HOME_UNSUPERVISED_RAD):.0f}°; `skillweave robot home` sends a supervised "
                "execution",
            )
            return ExecuteReply(ok=False, error=str(rej), reasons=[str(rej)])
        job = _Job(
            t=np.array([0.0, 0.5]),
            pose=np.stack([home, home]),
            gripper=np.ones(2),
            commander=None,
            execution_id=None,
            retime=False,
            skill=None,
            deadline=time.monotonic() + min(EXECUTE_DEADLINE_S, verb_wait_long("robot.home")),
        )
        try:
            self.robot._refuse_busy()
        except ExecutionRejected as exc:
            return ExecuteReply(ok=False, error=str(exc.rejection), reasons=[str(exc.rejection)])
        failed = self._submit(job)
        if failed is not None:
            return failed
        return ExecuteReply(execution_id=job.execution)
