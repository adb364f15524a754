"""Execution requests prepared in a process of their own, so preparing never slows the control loop.

Why a process and not a thread: preparing a long request (retiming 10,000 points, splines,
IK along 40 m of path) is CPU-bound Python and numpy/scipy calls that hold the GIL, some for
hundreds of milliseconds at a time (measured 322 ms on a loaded machine); in a thread of the
robot's process that throttled its 100 Hz state stream to 16–50 Hz. In a child process the
control loop only waits for the OS scheduler.

Protocol (stdin/stdout of ``python -m services.robot.preparer``, started at niceness
:data:`CHILD_NICENESS`): frames of a 4-byte
big-endian length and a msgpack map; arrays as ``{"nd": dtype, "shape": [...], "data": bytes}``
(no pickle). The child first sends ``{"ready": true}``. A request holds ``t``, ``pose``,
``gripper``, ``skill`` (bool: time it with :func:`services.robot.timing.prepare_execution`),
``retime``, ``q`` and ``ee`` (the start state) and ``dt``; the answer is either the prepared
trajectory with its reference tabulated at ``dt`` or ``{"ok": false, "code", "reason", "time"}``.
A request nobody waits for any more is cancelled with ``{"cancel": seq}``: the child stops at
its next check (each retime pass, every 50 IK steps) and answers ``cancelled``; one that does
not within :data:`CANCEL_GRACE_S` is killed and a fresh one started.
"""

from __future__ import annotations

import logging
import os
import select
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import IO, Any, BinaryIO

import msgpack
import numpy as np

from services.robot.safety import Rejection
from services.robot.trajectory import Cancelled, Trajectory, TrajectorySampler

log = logging.getLogger("skillweave.robot.preparer")

#: s the child gets to import and build its model before a request is sent
STARTUP_TIMEOUT_S = 60.0
#: s the child gets to stop working on a cancelled request before it is killed (and restarted)
CANCEL_GRACE_S = 5.0
#: largest frame either side accepts (a 300 s reference tabulated at 2 ms is ~29 MB)
MAX_FRAME_BYTES = 64 * 1024 * 1024


def _pack(obj: Any) -> bytes:
    def default(o: Any) -> Any:
        if isinstance(o, np.ndarray):
            a = np.ascontiguousarray(o)
            return {"nd": a.dtype.str, "shape": list(a.shape), "data": a.tobytes()}
        if isinstance(o, np.generic):
            return o.item()
        raise TypeError(f"cannot send {type(o).__name__}")

    body: bytes = msgpack.packb(obj, default=default, use_bin_type=True)
    return struct.pack(">I", len(body)) + body


def _unpack(body: bytes) -> Any:
    def hook(d: dict[str, Any]) -> Any:
        if "nd" in d and "data" in d and len(d) == 3:
            return np.frombuffer(d["data"], dtype=np.dtype(d["nd"])).reshape(d["shape"])
        return d

    return msgpack.unpackb(body, object_hook=hook, raw=False)


def _read_exact(stream: IO[bytes], n: int) -> bytes:
    parts: list[bytes] = []
    got = 0
    while got < n:
        chunk = stream.read(n - got)
        if not chunk:
            raise EOFError("the other side closed the pipe")
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def _read_frame(stream: IO[bytes]) -> Any:
    (n,) = struct.unpack(">I", _read_exact(stream, 4))
    if n > MAX_FRAME_BYTES:
        raise ValueError(f"frame of {n} bytes exceeds {MAX_FRAME_BYTES}")
    return _unpack(_read_exact(stream, n))


class Preparer:
    """The parent's handle on the child process (one request at a time; thread-safe)."""

    def __init__(self, timestep: float, kinematics_factory: str) -> None:
        #: ``"module:function"`` the child calls with the timestep to build the
        #: :class:`~services.robot.driver.RobotDriver` whose kinematics it checks with (the
        #: driver backend names it, so this module imports no simulator)
        self.kinematics_factory = kinematics_factory
        self.timestep = timestep
        self._lock = threading.Lock()
        self._proc: subprocess.Popen[bytes] | None = None
        self._ready = threading.Event()
        self._closed = False
        self._spawning = False
        self._seq = 0
        self.restarts = 0

    # -- lifetime ----------------------------------------------------------------------------
    def start(self) -> None:
        """Start the child (in the background: it imports MuJoCo and builds the arm's model)."""
        self._spawn_async()

    @property
    def ready(self) -> bool:
        return self._ready.is_set()

    def _spawn(self) -> None:
        try:
            self._start_child()
        finally:
            self._spawning = False

    def _start_child(self) -> None:
        if self._closed:
            return
        env = dict(os.environ)
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        # niced before its first import: importing MuJoCo and SciPy and building the model is
        # seconds of CPU that must not slow the robot's control loop
        boot = (
            f"import os\ntry:\n    os.nice({CHILD_NICENESS})\nexcept OSError:\n    pass\n"
            "import runpy\nrunpy.run_module('services.robot.preparer', run_name='__main__')"
        )
        proc = subprocess.Popen(
            [sys.executable, "-c", boot, str(self.timestep), self.kinematics_factory],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            cwd=root,
        )
        self._proc = proc
        try:
            assert proc.stdout is not None
            hello = _read_frame(proc.stdout)
            if hello.get("ready"):
                self._ready.set()
        except (EOFError, ValueError) as exc:
            log.error("the preparer process did not start: %s", exc)

    def _kill(self) -> None:
        proc, self._proc = self._proc, None
        self._ready.clear()
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(5)

    def close(self) -> None:
        self._closed = True
        proc = self._proc
        if proc is not None and proc.stdin is not None:
            try:
                proc.stdin.close()
                proc.wait(2)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self._kill()

    # -- requests ----------------------------------------------------------------------------
    def prepare(
        self,
        request: dict[str, Any],
        dead: Callable[[], bool],
    ) -> tuple[Trajectory, TrajectorySampler]:
        """Prepare ``request`` in the child; raises :class:`Cancelled` when ``dead()`` says so
        (the child is told to stop and stays warm; killed and restarted only when it has not
        stopped within :data:`CANCEL_GRACE_S`) and a refusal as :class:`PrepareRefused`."""
        with self._lock:
            while not self._ready.wait(0.01):
                if dead():
                    raise Cancelled("the preparer process was not ready in time")
                if self._proc is None and not self._spawning and not self._closed:
                    self._spawn_async()
            proc = self._proc
            assert proc is not None and proc.stdin is not None and proc.stdout is not None
            try:
                self._seq += 1
                seq = self._seq
                proc.stdin.write(_pack({**request, "dt": self.timestep, "seq": seq}))
                proc.stdin.flush()
                fd = proc.stdout.fileno()
                cancel_sent: float | None = None
                while True:
                    ready, _, _ = select.select([fd], [], [], 0.01)
                    if ready:
                        break
                    if proc.poll() is not None:
                        raise EOFError("the preparer process exited")
                    if cancel_sent is None and dead():
                        # the child stops at its next check (a retime pass, 50 IK steps) and says so
                        proc.stdin.write(_pack({"cancel": seq}))
                        proc.stdin.flush()
                        cancel_sent = time.monotonic()
                    elif cancel_sent is not None and time.monotonic() - cancel_sent > CANCEL_GRACE_S:
                        raise Cancelled("the preparer process did not stop in time")
                answer = _read_frame(proc.stdout)
                if cancel_sent is not None:  # (finished first: the child ignores the stale cancel)
                    raise Cancelled("abandoned")
            except Cancelled:
                if cancel_sent is not None and time.monotonic() - cancel_sent <= CANCEL_GRACE_S:
                    raise
                self._kill()
                self.restarts += 1
                self._spawn_async()
                raise
            except (OSError, EOFError, ValueError) as exc:
                self._kill()
                self.restarts += 1
                self._spawn_async()
                raise PrepareRefused(Rejection("error", f"the preparer process failed: {exc}")) from None
        if not answer.get("ok"):
            raise PrepareRefused(Rejection(str(answer["code"]), str(answer["reason"]), answer.get("time")))
        traj = Trajectory(t=answer["t"], poses=answer["poses"], gripper=answer["gripper"])
        table = (
            float(answer["dt"]),
            answer["pos"],
            answer["rot"].reshape(-1, 3, 3),
            answer["vel"],
            answer["acc"],
        )
        return traj, TrajectorySampler.from_table(traj, table)

    def _spawn_async(self) -> None:
        if not self._closed and not self._spawning:
            self._spawning = True
            self._ready.clear()
            threading.Thread(target=self._spawn, name="robot-preparer-start", daemon=True).start()


class PrepareRefused(Exception):
    """The child refused the request; ``rejection`` says why."""

    def __init__(self, rejection: Rejection) -> None:
        super().__init__(str(rejection))
        self.rejection = rejection


# -- the child ---------------------------------------------------------------------------------
#: how much nicer than the robot's process the child runs: on a busy machine the control loop
#: gets the CPU first, the preparation waits (and may expire, refused, never late)
CHILD_NICENESS = 5


def load_factory(spec: str) -> Callable[..., Any]:
    """The callable named by ``"package.module:function"`` (a plug-in chosen by configuration)."""
    import importlib

    module, sep, attr = spec.partition(":")
    if not sep or not module or not attr:
        raise ValueError(f"expected 'module:function', got {spec!r}")
    fn = getattr(importlib.import_module(module), attr, None)
    if not callable(fn):
        raise ValueError(f"{spec!r} names nothing callable")
    return fn  # type: ignore[no-any-return]


def _serve(timestep: float, kinematics_factory: str) -> int:
    # the protocol owns the real stdout; anything a library prints goes to stderr
    out: BinaryIO = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    from services.robot.arm import ExecutionRejected, Robot
    from services.robot.driver import ArmState
    from services.robot.timing import prepare_execution

    driver = load_factory(kinematics_factory)(timestep)
    robot = Robot(driver)
    inp: IO[bytes] = os.fdopen(0, "rb", buffering=0)  # unbuffered: select() sees every frame
    out.write(_pack({"ready": True}))
    out.flush()
    current = [0]  # the request being prepared (its seq)

    def cancelled() -> bool:
        """A cancel of the current request arrived (polled by the retime and the IK walk);
        stale cancels (of a request answered already) are dropped."""
        while select.select([inp], [], [], 0)[0]:
            frame = _read_frame(inp)
            if frame.get("cancel") == current[0]:
                return True
        return False

    while True:
        try:
            req = _read_frame(inp)
        except EOFError:
            return 0
        if "cancel" in req:
            continue  # a cancel that came after the answer
        current[0] = int(req.get("seq", 0))
        q = np.asarray(req["q"], float)
        ee = np.asarray(req["ee"], float)
        start = ArmState(
            t=0.0,
            q=q,
            dq=np.zeros(7),
            tau=np.zeros(7),
            ee_pose=ee,
            ee_rot=np.eye(3),
            ee_twist=np.zeros(6),
            gripper_width=0.0,
            gripper_command=1.0,
            brakes=False,
        )
        t, pose, gripper = req["t"], req["pose"], req["gripper"]
        try:
            if req.get("skill"):
                t, pose, gripper = prepare_execution(
                    np.asarray(t, float),
                    np.asarray(pose, float),
                    np.asarray(gripper, float),
                    cancelled=cancelled,
                )
            prep = robot.prepare(
                t,
                pose,
                gripper,
                retime=bool(req.get("retime")),
                start=start,
                check_size=False,
                cancelled=cancelled,
            )
        except Cancelled:
            out.write(_pack({"ok": False, "code": "cancelled", "reason": "cancelled"}))
            out.flush()
            continue
        except ExecutionRejected as exc:
            r = exc.rejection
            out.write(_pack({"ok": False, "code": r.code, "reason": r.reason, "time": r.time}))
            out.flush()
            continue
        except Exception as exc:  # noqa: BLE001 - the parent gets the error
            out.write(_pack({"ok": False, "code": "error", "reason": f"{type(exc).__name__}: {exc}"}))
            out.flush()
            continue
        table = prep.sampler._table
        assert table is not None
        dt, pos, rot, vel, acc = table
        tr = prep.trajectory
        out.write(
            _pack(
                {
                    "ok": True,
                    "t": tr.t,
                    "poses": tr.poses,
                    "gripper": tr.gripper,
                    "dt": dt,
                    "pos": pos,
                    "rot": rot.reshape(-1, 9),
                    "vel": vel,
                    "acc": acc,
                }
            )
        )
        out.flush()


if __name__ == "__main__":
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    if len(sys.argv) != 3:
        sys.exit("usage: python -m services.robot.preparer TIMESTEP MODULE:FUNCTION")
    sys.exit(_serve(float(sys.argv[1]), sys.argv[2]))
