"""A real ``skillweave up`` stack to break on purpose, and the instruments that measure what breaks.

Shared by the fault-matrix tests (``tests/faults``) and ``benchmarks/faults.py``: both need the
same things — the stack as a user starts it (one ``skillweave up`` in a work folder of its own,
with its own robot id and bus port), the process id of each service (read from ``/proc``, so
it follows the supervisor's restarts whatever ``up`` prints), a probe per service that asks the
verb the service exists for (a liveliness token is not "ready": issue 11, defect 8), and an
observer session that keeps every envelope it sees so what the recorder lost can be counted by
envelope id.

Nothing here asserts; callers decide what a figure must be.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared.bus import ENV_PORT, Bus, BusError
from shared.keys import ROOT, Keys
from shared.messages import (
    CaptureRequest,
    Empty,
    EpisodeListReply,
    Message,
    Reply,
    RobotState,
    SayReply,
    SayRequest,
    SceneReply,
    SimSceneReply,
    SkillListReply,
    Trajectory,
)

REPO = Path(__file__).resolve().parents[2]

#: Services of the matrix, in ``skillweave up``'s start order.
SERVICES: tuple[str, ...] = ("recorder", "robot", "perception", "skills", "agent")

#: Simulated seconds between two RobotState messages (the robot publishes at 100 Hz).
STATE_PERIOD = 0.01


@dataclass(frozen=True)
class Seen:
    """One envelope as the observer received it (times are unix seconds on this machine)."""

    key: str
    type: str
    id: str
    created: float  # when the sender made it
    received: float  # when the observer got it
    message: Message


@dataclass(frozen=True)
class Probe:
    """The outcome of asking one service its verb."""

    service: str
    answered: bool  # some reply came back (ok or an error reply)
    ok: bool  # the reply said ok
    seconds: float
    error: str = ""


@dataclass
class ProbeSpec:
    key: str  # attribute of shared.keys.Keys
    request: Callable[[], Message]
    reply: type[Reply]
    timeout: float
    #: whether an ``ok=False`` reply still shows the verb works (the agent answers "I cannot see
    #: the table" while perception restarts: that is the agent working)
    error_reply_is_ready: bool = False


#: The verb each service exists for; "ready" means it answers this (not just a liveliness token).
PROBES: dict[str, ProbeSpec] = {
    "recorder": ProbeSpec("recorder_episodes", Empty, EpisodeListReply, 10.0),
    "robot": ProbeSpec("robot_scene", Empty, SimSceneReply, 5.0),
    "perception": ProbeSpec("perception_capture", CaptureRequest, SceneReply, 15.0),
    "skills": ProbeSpec("skills_list", Empty, SkillListReply, 10.0),
    "agent": ProbeSpec(
        "agent_say", lambda: SayRequest(text="hello", dry_run=True), SayReply, 60.0, error_reply_is_ready=True
    ),
}


def observed_keys(keys: Keys) -> list[str]:
    """What the observer watches: the state stream, every event, statuses, scenes, the agent's
    messages — all the recorder must keep. Not ``robot/target`` and the like, where a benchmark's
    flood goes (decoding it would make the observer, not the stack, the bottleneck), nor images."""
    return [
        keys.robot_state,
        keys.robot_progress,
        keys.events_all,
        f"{ROOT}/{keys.robot_id}/*/status",
        keys.perception_scene,
        keys.agent_messages,
    ]


class Observer:
    """Every valid envelope on :func:`observed_keys`, kept in arrival order (Bus subscriptions)."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self.items: list[Seen] = []
        self.states: list[Seen] = []
        self.subs = [bus.subscribe_received(k, self._on, queue_size=100_000) for k in observed_keys(bus.keys)]

    def _on(self, rec: Any) -> None:
        env = rec.envelope
        seen = Seen(rec.key, env.type, env.id, env.created, rec.received_at, rec.message)
        with self._cond:
            self.items.append(seen)
            if env.type == "RobotState":
                self.states.append(seen)
            self._cond.notify_all()

    def latest_state(self, timeout: float = 10.0) -> RobotState:
        with self._cond:
            if not self._cond.wait_for(lambda: bool(self.states), timeout):
                raise TimeoutError(f"no RobotState within {timeout} s")
            msg = self.states[-1].message
        assert isinstance(msg, RobotState)
        return msg

    def wait_for(self, pred: Callable[[Seen], bool], timeout: float, since: float = 0.0) -> Seen | None:
        """The first envelope received at or after ``since`` (unix s) matching ``pred``."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for s in self.items:
                    if s.received >= since and pred(s):
                        return s
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))

    def event(self, type_name: str, timeout: float, since: float = 0.0, **fields: Any) -> Seen | None:
        """The first event of ``type_name`` whose payload has ``fields``."""

        def match(s: Seen) -> bool:
            return s.type == type_name and all(getattr(s.message, k, None) == v for k, v in fields.items())

        return self.wait_for(match, timeout, since)

    def between(self, t0: float, t1: float, types: Iterable[str] | None = None) -> list[Seen]:
        wanted = set(types) if types is not None else None
        with self._lock:
            return [s for s in self.items if t0 <= s.received < t1 and (wanted is None or s.type in wanted)]

    def states_between(self, t0: float, t1: float) -> list[Seen]:
        """States the robot created in [t0, t1) (unix s, the robot's clock = this machine's)."""
        with self._lock:
            return [s for s in self.states if t0 <= s.created < t1]


def drift_mm(states: Sequence[Seen]) -> float:
    """Largest distance (mm) of the hand from where it was in the first of ``states``."""
    if len(states) < 2:
        return float("nan")
    p = np.array([np.asarray(s.message.ee_pose)[:3] for s in states])  # type: ignore[attr-defined]
    return float(np.max(np.linalg.norm(p - p[0], axis=1)) * 1000.0)


def max_gap_s(states: Sequence[Seen]) -> float:
    """Largest wall-clock gap (s) between consecutive states as they reached the observer."""
    if len(states) < 2:
        return float("inf")
    t = np.array([s.received for s in states])
    return float(np.max(np.diff(t)))


def there_and_back(
    start: np.ndarray, duration: float, amplitude: float = 0.06, dt: float = 0.05
) -> Trajectory:
    """A smooth trajectory from ``start`` that moves ``amplitude`` m along y and comes back.

    ``sin²`` profile: at rest at both ends, peak speed ``amplitude·π/duration``; it ends where
    it began, so the matrix can run execution after execution without walking off the table.
    """
    n = int(round(duration / dt)) + 1
    t = np.linspace(0.0, duration, n)
    poses = np.repeat(np.asarray(start, float)[None, :7], n, axis=0)
    poses[:, 1] += amplitude * np.sin(np.pi * t / duration) ** 2
    return Trajectory(t=t, pose=poses, gripper=np.ones(n))


def _ppid(pid: int) -> int:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return -1
    # the command name (field 2) may hold spaces and parentheses: split after the last ')'
    return int(stat.rsplit(")", 1)[1].split()[1])


def _cmdline(pid: int) -> list[str]:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    return [a.decode("utf-8", "replace") for a in raw.split(b"\0") if a]


def service_of(argv: Sequence[str]) -> str | None:
    """Which service a ``python -m shared.cli [global flags] SERVICE ...`` command line runs."""
    if "shared.cli" not in argv:
        return None
    rest = list(argv[argv.index("shared.cli") + 1 :])
    while rest and rest[0].startswith("-"):
        flag = rest.pop(0)
        if flag in ("--robot-id", "--zenoh-config") and rest:
            rest.pop(0)
    return rest[0] if rest else None


def descendants(root: int) -> list[int]:
    """Every live process below ``root`` (children, grandchildren, ...)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            parents[int(entry.name)] = _ppid(int(entry.name))
    out: list[int] = []
    frontier = [root]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parents.items() if pp == p]
        out.extend(kids)
        frontier.extend(kids)
    return out


def pid_alive(pid: int) -> bool:
    """Running, not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


#: perception's calibration file, relative to its working folder (its default)
CALIBRATION = Path("calibration") / "scene_camera.yaml"


def calibration_cache() -> Path:
    """Where a calibration of the simulated camera is kept between runs.

    Perception calibrates on its first start in a fresh folder (~30 s on 2 cores: most of a
    stack's start). The result depends only on the simulated camera, so it is kept in the
    user's cache, keyed by the source it is computed from (perception's calibration, camera,
    simulated world and system modules, and the robot's world: any change there calibrates
    anew). ``SKILLWEAVE_FAULTS_CACHE`` moves the folder.
    """
    h = hashlib.sha256()
    # what the calibration is computed from (not the service or its CLI, which change often)
    sources = ["perception/calibration.py", "perception/camera.py", "sim/calibration.py", "sim/camera.py"]
    sources += ["perception/system.py", "sim/world.py", "sim/mjcf.py"]
    for src in sources:
        path = REPO / "services" / src
        h.update(path.read_bytes() if path.exists() else src.encode())
    base = os.environ.get("SKILLWEAVE_FAULTS_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "skillweave"
    )
    return Path(base) / f"scene_camera-{h.hexdigest()[:16]}.yaml"


@dataclass
class HealthWatch:
    """What a service's health verb said while it came up (see :meth:`FaultStack.wait_ready`)."""

    available: bool = False  # the bus serves <service>/health
    health_at: float | None = None  # unix s it first said ready and healthy
    failures_after_health: list[str] = field(default_factory=list)  # verb probes that failed since


@dataclass
class Kill:
    service: str
    pid: int
    at: float  # unix s just before SIGKILL


@dataclass
class FaultStack:
    """``skillweave up`` in ``workdir`` on ``port`` for ``robot_id``, and a bus session to watch it.

    ``observer_name`` is the service name of the test's own session: the commander of the
    executions it sends (its liveliness token is what the robot watches).
    """

    workdir: Path
    robot_id: str
    port: int
    services: Sequence[str] = SERVICES
    observer_name: str = "faults"
    log_path: Path | None = None
    up: subprocess.Popen[bytes] | None = None
    bus: Bus | None = None
    observer: Observer | None = None
    known_pids: set[int] = field(default_factory=set)
    #: service -> the pid that last answered its verb (a later pid has to answer again)
    answered: dict[str, int] = field(default_factory=dict)
    starts: int = 0

    # -- lifetime ---------------------------------------------------------------------------
    def env(self) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("SKILLWEAVE_")}
        env.update(
            {
                ENV_PORT: str(self.port),
                "PYTHONPATH": str(REPO),
                "PYTHONUNBUFFERED": "1",
                "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
                "HF_HUB_OFFLINE": "1",
                "TRANSFORMERS_OFFLINE": "1",
            }
        )
        return env

    def start(self) -> None:
        """Start ``skillweave up`` (its own session: Ctrl-C on the test runner does not reach it)."""
        (self.workdir / "recordings").mkdir(parents=True, exist_ok=True)
        (self.workdir / "skills").mkdir(parents=True, exist_ok=True)
        cached, mine = calibration_cache(), self.workdir / CALIBRATION
        if cached.exists() and not mine.exists():
            mine.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(cached, mine)
        self.log_path = self.log_path or self.workdir / "up.log"
        log = self.log_path.open("ab")
        cmd = [sys.executable, "-u", "-m", "shared.cli", "--robot-id", self.robot_id, "up"]
        cmd += ["--services", ",".join(self.services)]
        self.up = subprocess.Popen(
            cmd,
            cwd=self.workdir,
            env=self.env(),
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        log.close()
        self.starts += 1
        if self.bus is None:
            os.environ[ENV_PORT] = str(self.port)  # the observer meets the stack on its port
            self.bus = Bus(self.observer_name, self.robot_id)
            self.observer = Observer(self.bus)

    def keep_calibration(self) -> None:
        """Store perception's calibration for the next run (once perception has made it)."""
        cached, mine = calibration_cache(), self.workdir / CALIBRATION
        if mine.exists() and not cached.exists():
            with contextlib.suppress(OSError):
                cached.parent.mkdir(parents=True, exist_ok=True)
                tmp = cached.with_suffix(f".{os.getpid()}.tmp")
                shutil.copyfile(mine, tmp)
                tmp.replace(cached)  # atomic: a parallel run never reads half a file

    def log_text(self, tail: int = 0) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        text = self.log_path.read_text(errors="replace")
        return "\n".join(text.splitlines()[-tail:]) if tail else text

    def stop_up(self, grace: float = 30.0) -> int | None:
        """SIGINT ``up`` (it stops its children in order); SIGKILL what is left by pid."""
        if self.up is None:
            return None
        self.known_pids.update(descendants(self.up.pid))
        if self.up.poll() is None:
            self.up.send_signal(signal.SIGINT)
            try:
                self.up.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                self.up.kill()
                self.up.wait()
        for pid in sorted(self.known_pids):  # only processes this stack started
            if pid_alive(pid) and service_of(_cmdline(pid)) is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        code = self.up.returncode
        self.up = None
        return code

    def close(self) -> None:
        self.stop_up()
        if self.bus is not None:
            self.bus.close()
            self.bus = None

    def restart_stack(self) -> None:
        """A fresh ``up`` (used when a previous fault left a service that nobody restarted)."""
        self.stop_up()
        time.sleep(0.5)
        self.start()

    # -- processes ----------------------------------------------------------------------------
    def pids(self) -> dict[str, int]:
        """service -> pid of its live process, a child of ``up`` (the newest when there are
        several). Only direct children: a service's own workers (the robot prepares executions
        in a forked process, whose command line is the robot's) are not the service."""
        if self.up is None:
            return {}
        out: dict[str, int] = {}
        for pid in sorted(descendants(self.up.pid)):
            if _ppid(pid) != self.up.pid:
                continue
            name = service_of(_cmdline(pid))
            if name is not None and name in self.services and pid_alive(pid):
                self.known_pids.add(pid)
                out[name] = pid
        return out

    def kill(self, service: str) -> Kill:
        pid = self.pids().get(service)
        if pid is None:
            raise RuntimeError(f"{service} has no live process to kill")
        at = time.time()
        os.kill(pid, signal.SIGKILL)
        return Kill(service, pid, at)

    def wait_new_pid(self, service: str, old: int, timeout: float) -> int | None:
        """The pid of a process of ``service`` other than ``old`` (the supervisor restarted it)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            pid = self.pids().get(service)
            if pid is not None and pid != old:
                return pid
            time.sleep(0.1)
        return None

    # -- readiness ----------------------------------------------------------------------------
    def probe(self, service: str, timeout: float | None = None) -> Probe:
        assert self.bus is not None
        spec = PROBES[service]
        t0 = time.monotonic()
        try:
            reply = self.bus.get(
                getattr(self.bus.keys, spec.key),
                spec.request(),
                spec.reply,
                timeout=timeout or spec.timeout,
                raise_on_error=False,
            )
        except BusError as exc:
            return Probe(service, False, False, time.monotonic() - t0, f"{type(exc).__name__}: {exc}")
        if reply.ok or spec.error_reply_is_ready:
            pid = self.pids().get(service)
            if pid is not None:
                self.answered[service] = pid
        return Probe(service, True, bool(reply.ok), time.monotonic() - t0, reply.error or "")

    def ready(self, service: str, timeout: float | None = None) -> bool:
        p = self.probe(service, timeout)
        return p.answered and (p.ok or PROBES[service].error_reply_is_ready)

    def unconfirmed(self) -> list[str]:
        """Services whose live process has not answered its verb yet (none: nothing to probe)."""
        pids = self.pids()
        return [s for s in self.services if pids.get(s) is None or self.answered.get(s) != pids[s]]

    def health(self, service: str) -> tuple[bool, bool] | None:
        """(ready, healthy) as the service's ``<service>/health`` queryable says; None where the
        bus has no health verb (before issue 11). No answer is (False, False)."""
        assert self.bus is not None
        health_key = getattr(self.bus.keys, "health", None)
        if health_key is None:
            return None
        import shared.messages as messages

        reply_type: type[Reply] = getattr(messages, "HealthReply", Reply)
        try:
            reply = self.bus.get(health_key(service), Empty(), reply_type, timeout=2.0, raise_on_error=False)
        except BusError:
            return (False, False)
        status = getattr(reply, "status", None)
        if status is None:
            return (False, False)
        return (bool(getattr(status, "ready", False)), bool(getattr(status, "healthy", False)))

    def wait_ready(
        self, service: str, timeout: float, poll: float = 0.25, watch: HealthWatch | None = None
    ) -> float | None:
        """Seconds until ``service`` answers its verb, or None after ``timeout``.

        With ``watch``, the service's ``<service>/health`` verb is asked before every verb probe:
        when it first said ready and healthy, and which verb probes failed after that (a health
        that says ready before the verbs answer is issue 11's defect 8).
        """
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if watch is not None and watch.health_at is None:
                h = self.health(service)
                watch.available = h is not None
                if h is not None and all(h):
                    watch.health_at = time.time()
            left = timeout - (time.monotonic() - t0)
            p = self.probe(service, timeout=max(1.0, min(PROBES[service].timeout, left)))
            if p.answered and (p.ok or PROBES[service].error_reply_is_ready):
                return time.monotonic() - t0
            if watch is not None and watch.health_at is not None:
                watch.failures_after_health.append(p.error or "ok=False")
            time.sleep(poll)
        return None

    def wait_all_ready(self, timeout: float) -> dict[str, float | None]:
        """Seconds to ready per service (probed in parallel threads: perception is the slowest)."""
        out: dict[str, float | None] = {}
        threads = [
            threading.Thread(target=lambda s=s: out.__setitem__(s, self.wait_ready(s, timeout)))
            for s in self.services
        ]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        return out

    # -- recordings -----------------------------------------------------------------------------
    def recordings_list(self) -> list[dict[str, Any]]:
        """``skillweave recordings list --dir recordings --json`` (run in this process), parsed."""
        import json

        from shared.cli import main

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            main(["recordings", "list", "--dir", str(self.workdir / "recordings"), "--json"])
        out = []
        for line in buf.getvalue().splitlines():
            line = line.strip()
            if line.startswith("{"):
                out.append(json.loads(line))
        return out

    def recorded_ids(self, since: float, types: Iterable[str] | None = None) -> set[str]:
        """Envelope ids in every recording file written to since ``since`` (unix s)."""
        from shared.eventlog import read_envelopes

        ids: set[str] = set()
        for path in sorted((self.workdir / "recordings").glob("*.mcap")):
            try:
                if path.stat().st_mtime < since:
                    continue
                for logged in read_envelopes(path, types=list(types) if types else None):
                    with contextlib.suppress(ValueError):
                        ids.add(logged.envelope.id)
            except (OSError, ValueError):
                continue
        return ids


def library_digest(directory: Path) -> dict[str, str]:
    """sha256 of every file of the skill library (path relative to the library -> hex)."""
    import hashlib

    return {
        str(p.relative_to(directory)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(directory.rglob("*"))
        if p.is_file()
    }


def verify_library(directory: Path) -> list[str]:
    """Problems with the skill library (empty: it verifies).

    Uses the library's own ``verify`` when it has one (issue 11 adds it), else loads every
    skill it lists: a skill that lists but does not load is the failure that matters.
    """
    from services.skills.library import SkillLibrary

    lib = SkillLibrary(directory)
    verify = getattr(lib, "verify", None)
    problems: list[str] = []
    if callable(verify):
        try:
            result = verify()
        except Exception as exc:  # noqa: BLE001 - a verify that raises is a finding, not a crash
            return [f"verify raised {type(exc).__name__}: {exc}"]
        problems.extend(_verify_problems(result))
    for name in lib.names():
        try:
            lib.load(name)
        except Exception as exc:  # noqa: BLE001 - reported, the matrix goes on
            problems.append(f"{name} does not load: {type(exc).__name__}: {exc}")
    return problems


def _verify_problems(result: Any) -> list[str]:
    """Whatever shape ``SkillLibrary.verify`` returns, the problems in it as lines."""
    if result is None or result is True:
        return []
    if result is False:
        return ["verify returned False"]
    if isinstance(result, dict):
        bad = {k: v for k, v in result.items() if v not in (None, True, "ok", [], "")}
        return [f"{k}: {v}" for k, v in bad.items()]
    if isinstance(result, (list, tuple)):
        out = []
        for item in result:
            ok = getattr(item, "ok", None)
            if ok is None and isinstance(item, dict):
                ok = item.get("ok")
            if ok is False or isinstance(item, str):
                out.append(str(item))
        return out
    ok = getattr(result, "ok", None)
    if ok is False:
        return [str(result)]
    problems = getattr(result, "problems", None)
    return [str(p) for p in problems] if problems else []
