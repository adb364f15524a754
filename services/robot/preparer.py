"""Execution requests prepared in a process of their own, so preparing never slows the control loop.

Why a process and not a thread: preparing a long request (retiming 10,000 points, splines,
IK along 40 m of path) is CPU-bound Python and numpy/scipy calls that hold the GIL, some for
hundreds of milliseconds at a time (measured 322 ms on a loaded machine); in a thread of the
robot's process that throttled its 100 Hz state stream to 16–50 Hz. In a child process the
control loop only waits for the OS scheduler.

Protocol (stdin/stdout of ``python -m services.robot.preparer``): frames of a 4-byte
big-endian length and a msgpack map; arrays as ``{"nd": dtype, "shape": [...], "data": bytes}``
(no pickle). The child first sends ``{"ready": true}``. A request holds ``t``, ``pose``,
``gripper``, ``skill`` (bool: time it with :func:`services.robot.timing.prepare_execution`),
``retime``, ``q`` and ``ee`` (the start state) and ``dt``; the answer is either the prepared
trajectory with its reference tabulated at ``dt`` or ``{"ok": false, "code", "reason", "time"}``.
A request nobody waits for any more is abandoned by killing the child (a fresh one starts).
"""

from __future__ import annotations

import logging
import os
import select
import struct
import subprocess
import sys
import threading
from collections.abc import Callable
from typing import IO, Any, BinaryIO

import msgpack
import numpy as np

from services.robot.safety import Rejection
from services.robot.trajectory import Cancelled, Trajectory, TrajectorySampler

log = logging.getLogger("skillweave.robot.preparer")

#: s the child gets to import and build its model before a request is sent
STARTUP_TIMEOUT_S = 60.0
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


def _read_frame(stream: IO[bytes]) -> Any:
    head = stream.read(4)
    if len(head) < 4:
        raise EOFError("the other side closed the pipe")
    (n,) = struct.unpack(">I", head)
    if n > MAX_FRAME_BYTES:
        raise ValueError(f"frame of {n} bytes exceeds {MAX_FRAME_BYTES}")
    body = b""
    while len(body) < n:
        chunk = stream.read(n - len(body))
        if not chunk:
            raise EOFError("the other side closed the pipe mid-frame")
        body += chunk
    return _unpack(body)


class Preparer:
    """The parent's handle on the child process (one request at a time; thread-safe)."""

    def __init__(self, timestep: float) -> None:
        self.timestep = timestep
        self._lock = threading.Lock()
        self._proc: subprocess.Popen[bytes] | None = None
        self._ready = threading.Event()
        self._closed = False
        self._spawning = False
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
        proc = subprocess.Popen(
            [sys.executable, "-m", "services.robot.preparer", str(self.timestep)],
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
        (the child is killed and restarted) and ``ExecutionRejected``'s :class:`Rejection` as
        :class:`PrepareRefused`."""
        with self._lock:
            while not self._ready.wait(0.01):
                if dead():
                    raise Cancelled("the preparer process was not ready in time")
                if self._proc is None and not self._spawning and not self._closed:
                    self._spawn_async()
            proc = self._proc
            assert proc is not None and proc.stdin is not None and proc.stdout is not None
            try:
                proc.stdin.write(_pack({**request, "dt": self.timestep}))
                proc.stdin.flush()
                fd = proc.stdout.fileno()
                while True:
                    ready, _, _ = select.select([fd], [], [], 0.01)
                    if ready:
                        break
                    if dead() or proc.poll() is not None:
                        raise Cancelled("abandoned")
                answer = _read_frame(proc.stdout)
            except (Cancelled, OSError, EOFError, ValueError) as exc:
                self._kill()
                self.restarts += 1
                self._spawn_async()
                if isinstance(exc, Cancelled):
                    raise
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
def _serve(timestep: float) -> int:
    # the protocol owns the real stdout; anything a library prints goes to stderr
    out: BinaryIO = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    from services.robot.arm import ExecutionRejected, Robot
    from services.robot.driver import ArmState, MuJoCoDriver
    from services.robot.timing import prepare_execution
    from services.robot.world import World

    world = World((), timestep=timestep)
    driver = MuJoCoDriver(world)
    robot = Robot(driver)
    inp = sys.stdin.buffer
    out.write(_pack({"ready": True}))
    out.flush()
    while True:
        try:
            req = _read_frame(inp)
        except EOFError:
            return 0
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
                    np.asarray(t, float), np.asarray(pose, float), np.asarray(gripper, float)
                )
            prep = robot.prepare(
                t, pose, gripper, retime=bool(req.get("retime")), start=start, check_size=False
            )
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
    sys.exit(_serve(float(sys.argv[1]) if len(sys.argv) > 1 else 0.002))
