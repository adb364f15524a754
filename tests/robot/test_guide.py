"""``robot/guide`` over a real bus against a running robot service in simulation: a push moves the
zero-gravity arm by a measured amount, the 100 ms lease lets go, e-stop acts within a cycle, and
guiding is refused outside teaching mode; ``skillweave robot guide`` with the keyboard in a
pseudo-terminal records a demonstration to MCAP; ``--path`` records one the task's judge accepts.

One robot service (in this process, so each control cycle's applied wrench can be read) and one
recorder serve the whole module; the clients are real ``skillweave`` processes (the keyboard's
on a pseudo-terminal, standard library ``pty``).
"""

from __future__ import annotations

import os
import pty
import re
import subprocess
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from services.recorder.service import RecorderService
from services.robot.guiding import GuideLimits
from services.robot.service import RobotService
from services.sim.hand import HandGains
from services.sim.teacher import judge_run, random_task_scene, run_tracker
from services.skills.scene_frames import recorded_frames
from shared.bus import ENV_PORT, Bus, RemoteError, free_port
from shared.config import ENV_TASKS
from shared.eventlog import read_messages
from shared.messages import (
    GUIDE_LEASE_S,
    DemonstrationRecorded,
    GuideReply,
    GuideRequest,
    ModeRequest,
    StopRequest,
)
from shared.tasks import load_task

ROOT = Path(__file__).resolve().parents[2]

#: a task in no file of the repository: lift the can and set it back (judged by the physics)
TASK = """\
name: lift_the_can
skill: SkillLiftTheCan
description: Lift the potted meat can from above and set it back down where it was.
fields:
  can: The detected can the robot lifts.
demonstrations: 1
objects:
  frames: [potted_meat_can]
scene:
  sampler: uniform
  x: [0.50, 0.58]
  y: [-0.10, 0.10]
path:
  waypoints:
    - {at: potted_meat_can, reference: top, offset: [0, 0, 0.0], orientation: top_down, yaw_deg: 90,
       duration: 2.0, vary: [approach_height, bulge, yaw]}
    - {at: potted_meat_can, reference: top, offset: [0, 0, -0.02], duration: 1.0, vary: [grasp_height],
       gripper: close, settle: true, dwell: 0.4}
    - {at: potted_meat_can, reference: top, offset: [0, 0, 0.12], duration: 1.2}
    - {at: potted_meat_can, reference: top, offset: [0, 0, -0.016], duration: 1.2, gripper: open,
       settle: true, dwell: 0.3}
    - {at: potted_meat_can, reference: top, offset: [0, 0, 0.06], duration: 0.6}
success:
  demonstration:
    - lifted: {object: potted_meat_can, min: 0.10}
    - upright: {object: potted_meat_can, max_deg: 10.0}
    - not_moved: {object: potted_meat_can, max: 0.02, label: can}
"""


@dataclass
class Cycle:
    wall: float  # time.monotonic()
    t: float  # s of robot time
    mode: str
    force: float  # N the hand applies in this cycle
    speed: float  # m/s of the end-effector


@dataclass
class Rig:
    robot_id: str
    port: int
    svc: RobotService
    bus: Bus
    recordings: Path
    tasks: Path
    cycles: deque[Cycle]
    per_cycle: list[Callable[[], None]] = field(default_factory=list)

    def since(self, wall: float) -> list[Cycle]:
        return [c for c in list(self.cycles) if c.wall >= wall]

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env[ENV_PORT] = str(self.port)
        env[ENV_TASKS] = str(self.tasks)
        env["PYTHONPATH"] = str(ROOT)
        return env

    def ee(self) -> np.ndarray:
        return np.asarray(self.svc.driver.state().ee_pose, float).copy()


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    tasks = tmp_path_factory.mktemp("tasks")
    (tasks / "lift_the_can.yaml").write_text(TASK)
    recordings = tmp_path_factory.mktemp("recordings")
    port, robot_id = free_port(), f"gd{uuid.uuid4().hex[:6]}"
    saved = {k: os.environ.get(k) for k in (ENV_PORT, ENV_TASKS)}
    os.environ[ENV_PORT], os.environ[ENV_TASKS] = str(port), str(tasks)
    rbus, recbus = Bus("robot", robot_id), Bus("recorder", robot_id)
    recorder = RecorderService(recbus, recordings)
    svc = RobotService(
        rbus,
        speed=1.0,
        isolate_preparation=False,
        objects=("potted_meat_can",),
        scene_seed=None,
    )
    world = svc.backend.world  # type: ignore[attr-defined]
    body = world.ee_body
    cycles: deque[Cycle] = deque(maxlen=20_000)
    rig = Rig(robot_id, port, svc, Bus("cli", robot_id), recordings, tasks, cycles)
    inner = svc.robot.on_cycle
    assert inner is not None

    def hook(robot: Any) -> None:  # the control thread, right before the physics step
        inner(robot)
        s = robot.driver.state()
        f = float(np.linalg.norm(world.data.xfrc_applied[body, :3]))
        cycles.append(Cycle(time.monotonic(), s.t, robot.mode, f, float(np.linalg.norm(s.ee_twist[:3]))))
        for fn in list(rig.per_cycle):
            fn()

    svc.robot.on_cycle = hook
    svc.start()
    try:
        assert rig.bus.wait_alive("robot", timeout=30)
        assert rig.bus.wait_alive("recorder", timeout=30)
        _lay_out(rig, seed=1)  # the can on the table, the arm at home
        yield rig
    finally:
        rig.bus.close()
        svc.close()
        rbus.close()
        recorder.close()
        recbus.close()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _lay_out(rig: Rig, seed: int) -> dict[str, np.ndarray]:
    """A new scene of the task from its sampler (the arm at home, holding), in the control thread."""
    svc = rig.svc
    spec = load_task(rig.tasks / "lift_the_can.yaml")

    def lay_out() -> dict[str, np.ndarray]:
        scene = random_task_scene(svc.backend.world, spec, np.random.default_rng(seed))  # type: ignore[attr-defined]
        svc.robot.set_mode("hold")
        svc.refresh_state()
        return scene

    scene: dict[str, np.ndarray] = svc.call(lay_out, timeout=20)
    return scene


def _stream(
    bus: Bus, seconds: float, rate: float = 50.0, clock: Callable[[], float] = time.monotonic, **push: Any
) -> tuple[int, float]:
    """Pushes at ``rate`` for ``seconds`` of ``clock``; returns how many and when the last was answered."""
    n, t0, c0 = 0, time.monotonic(), clock()
    last = t0
    while clock() - c0 < seconds:
        reply = bus.get(bus.keys.robot_guide, GuideRequest(**push), GuideReply)
        assert reply.ok and reply.lease_s == GUIDE_LEASE_S
        last = time.monotonic()
        n += 1
        time.sleep(max(0.0, t0 + n / rate - time.monotonic()))
    return n, last


def _speed_now(rig: Rig, cycles: int = 25) -> float:
    """m/s: the end-effector's top speed over the last ``cycles`` control cycles."""
    return max(c.speed for c in list(rig.cycles)[-cycles:])


def _float(rig: Rig) -> None:
    rig.bus.get(rig.bus.keys.robot_mode, ModeRequest(mode="zero_gravity"))
    time.sleep(0.3)


def _settle(rig: Rig, speed: float = 0.002, within: float = 5.0) -> None:
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        if _speed_now(rig, 50) < speed:
            return
        time.sleep(0.05)


def test_the_guiding_hand_has_the_simulated_teachers_limits() -> None:
    g, h = GuideLimits(), HandGains()
    assert (g.max_force, g.max_torque, g.stiffness, g.damping) == (
        h.max_force,
        h.max_torque,
        h.stiffness,
        h.damping,
    )
    assert (g.rot_stiffness, g.rot_damping) == (h.rot_stiffness, h.rot_damping)
    assert (g.max_speed, g.max_turn) == (0.4, 1.2)  # the teacher's peak speeds (services/sim/hand.py)


def test_guiding_is_refused_outside_teaching_mode_with_the_reason(rig: Rig) -> None:
    bus = rig.bus
    bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"))
    before = rig.ee()
    with pytest.raises(
        RemoteError, match=r"guiding needs teaching mode \(zero gravity\); the robot is in hold"
    ):
        bus.get(bus.keys.robot_guide, GuideRequest(wrench=np.r_[20.0, 0, 0, 0, 0, 0]), GuideReply)
    with pytest.raises(RemoteError, match="either 'wrench' or 'twist'"):
        bus.get(bus.keys.robot_guide, GuideRequest.model_construct(wrench=None, twist=None), GuideReply)
    time.sleep(0.2)
    assert np.linalg.norm(rig.ee()[:3] - before[:3]) < 0.001
    assert max(c.force for c in rig.since(time.monotonic() - 0.2)) == 0.0


def test_a_wrench_along_x_moves_the_floating_arm_along_x_and_the_lease_lets_go(rig: Rig) -> None:
    _float(rig)
    p0 = rig.ee()
    t_start = time.monotonic()
    # 0.25 s of robot time: ~0.3 m/s, below a person's top speed, where the push would fade
    n, last = _stream(rig.bus, 0.25, clock=lambda: rig.svc.driver.time, wrench=np.r_[10.0, 0, 0, 0, 0, 0])
    g = rig.svc.guiding
    time.sleep(0.3)
    lease = g.let_go_at - g.last_push_at  # type: ignore[operator]
    pushed = [c for c in rig.since(t_start) if c.force > 0]
    after = rig.since(g.let_go_at)  # type: ignore[arg-type]
    moved = rig.ee()[:3] - p0[:3]
    print(
        f"wrench: {n} pushes, {len(pushed)} cycles at {pushed[0].force:.1f} N, lease {lease * 1000:.1f} ms, "
        f"moved {np.round(moved * 1000, 1)} mm"
    )
    assert n >= 10 and len(pushed) > 100
    assert all(abs(c.force - 10.0) < 1e-6 for c in pushed if c.speed < 0.39), max(c.speed for c in pushed)
    # let go in the first control cycle past the lease (a loaded machine's cycles come late)
    assert GUIDE_LEASE_S <= lease < GUIDE_LEASE_S + 0.05
    assert after and max(c.force for c in after) == 0.0  # no force once the lease lapsed
    assert moved[0] > 0.02 and moved[0] / np.linalg.norm(moved) > 0.85
    # the arm floats on after the hand let go, slowed by its joints: it stops within 1.5 s
    let_go = g.let_go_at
    t_stop = time.monotonic()
    while time.monotonic() - t_stop < 3.0 and _speed_now(rig) > 0.005:
        time.sleep(0.02)
    stopped = time.monotonic() - let_go  # type: ignore[operator]
    speeds = [c.speed for c in rig.since(let_go)]  # type: ignore[arg-type]
    print(f"after letting go: {speeds[0] * 1000:.0f} mm/s, below 5 mm/s after {stopped:.2f} s")
    assert stopped < 1.5
    assert speeds[-1] < 0.5 * speeds[0]  # it slows down: nothing pushes any more


def test_a_twist_along_x_moves_the_hand_at_that_speed_and_a_zero_twist_holds(rig: Rig) -> None:
    _float(rig)
    _settle(rig)
    robot_time = lambda: rig.svc.driver.time  # noqa: E731
    start = rig.ee()
    _stream(rig.bus, 0.3, clock=robot_time, twist=np.r_[0.1, 0, 0, 0, 0, 0])  # takes hold, speeds up
    p0 = rig.ee()
    t0 = rig.svc.driver.time
    _stream(rig.bus, 0.7, clock=robot_time, twist=np.r_[0.1, 0, 0, 0, 0, 0])
    t1 = rig.svc.driver.time
    mid = rig.ee()
    # the hand at rest on the arm stops it (0.4 s of robot time: a loaded machine runs it slower)
    _stream(rig.bus, 0.4, clock=robot_time, twist=np.zeros(6))
    held = rig.ee()
    moved = mid[:3] - start[:3]
    speed = (mid[0] - p0[0]) / (t1 - t0)
    print(f"twist 0.1 m/s: moved {np.round(moved * 1000, 1)} mm, at {speed:.3f} m/s over {t1 - t0:.2f} s")
    assert abs(speed - 0.1) < 0.01  # the hand's speed, measured in the robot's time
    assert np.linalg.norm(moved[1:]) < 0.1 * moved[0]  # along +x: off the axis by under a tenth
    assert np.linalg.norm(held[:3] - mid[:3]) < 0.02  # brought to a stop within 2 cm
    assert _speed_now(rig, 50) < 0.02


def test_estop_during_guiding_lets_go_in_the_same_cycle_and_refuses_guiding(rig: Rig) -> None:
    _float(rig)
    bus = rig.bus
    stop = threading.Event()
    errors: list[str] = []

    def push() -> None:
        with Bus("cli", rig.robot_id) as b:
            while not stop.is_set():
                try:
                    b.get(b.keys.robot_guide, GuideRequest(twist=np.r_[0.0, 0.1, 0, 0, 0, 0]), GuideReply)
                except RemoteError as exc:
                    errors.append(str(exc))
                time.sleep(0.02)

    th = threading.Thread(target=push, daemon=True)
    th.start()
    try:
        time.sleep(0.6)
        t_estop = time.monotonic()
        bus.get(bus.keys.robot_estop, StopRequest(source="test_guide"))
        time.sleep(0.3)
    finally:
        stop.set()
        th.join(5)
    cyc = rig.since(t_estop - 0.3)
    first = next(i for i, c in enumerate(cyc) if c.mode == "estop")
    last_push = max(i for i, c in enumerate(cyc) if c.force > 0.0)
    # the hand lets go as soon as the e-stop is requested (at the latest in the cycle that applies it)
    assert last_push < first and cyc[first].t - cyc[last_push].t <= 0.0041, "the hand pushed on"
    assert all(c.force == 0.0 for c in cyc[first:]), "a push after the e-stop"
    halted = next(c for c in cyc[first:] if c.speed < 0.002)
    gap = (cyc[first].t - cyc[last_push].t) * 1000
    halt_ms = (halted.t - cyc[first].t) * 1000
    print(f"e-stop while guiding: let go {gap:.0f} ms before it applied, halted in {halt_ms:.0f} ms")
    assert halted.t - cyc[first].t < 0.05
    assert errors and "e-stop is active" in errors[-1]
    with pytest.raises(RemoteError, match="e-stop is active"):
        bus.get(bus.keys.robot_guide, GuideRequest(wrench=np.zeros(6)), GuideReply)
    bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"))  # release


def _demos_since(rig: Rig, before: set[Path]) -> list[DemonstrationRecorded]:
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        new = sorted(set(rig.recordings.glob("*_demonstration_*.mcap")) - before)
        demos = [
            m.message for f in new for m in read_messages(f) if isinstance(m.message, DemonstrationRecorded)
        ]
        if demos:
            return demos
        time.sleep(0.2)
    return []


class Terminal:
    """A process on a pseudo-terminal (standard library ``pty``): type keys, wait for text."""

    def __init__(self, argv: list[str], env: dict[str, str]) -> None:
        master, slave = pty.openpty()
        self.proc = subprocess.Popen(
            argv, cwd=ROOT, env=env, stdin=slave, stdout=slave, stderr=slave, start_new_session=True
        )
        os.close(slave)
        self.master = master
        self.text = ""
        self.seen = 0  # where the next expect() starts looking
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.master, 4096)
            except OSError:  # the process closed the terminal
                return
            if not data:
                return
            with self._lock:
                self.text += data.decode(errors="replace")

    def send(self, keys: str) -> None:
        os.write(self.master, keys.encode())

    def expect(self, what: str, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                at = self.text.find(what, self.seen)
            if at >= 0:
                self.seen = at + len(what)
                return
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.02)
        raise AssertionError(f"{what!r} not on the terminal; it shows:\n{self.text[-3000:]}")

    def close(self) -> int:
        try:
            return self.proc.wait(timeout=20)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self._reader.join(2)
            os.close(self.master)


def test_keyboard_guiding_in_a_pseudo_terminal_records_a_demonstration(rig: Rig) -> None:
    rig.bus.get(rig.bus.keys.robot_mode, ModeRequest(mode="hold"))
    before = set(rig.recordings.glob("*.mcap"))
    p0 = rig.ee()
    child = Terminal(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "--robot-id",
            rig.robot_id,
            "robot",
            "guide",
            "--task",
            "lift_the_can",
        ],
        rig.env(),
    )

    def hold(key: str, seconds: float) -> None:
        """Hold ``key`` for ``seconds`` of robot time (a loaded machine simulates slower than
        wall time); a held key repeats ~33 times a second."""
        t0 = rig.svc.driver.time
        while rig.svc.driver.time - t0 < seconds:
            child.send(key)
            time.sleep(0.03)

    try:
        child.expect("hold a key to push the arm")
        child.expect("teaching mode: the arm floats")
        child.send("b")
        child.expect("recording a demonstration of lift_the_can")
        time.sleep(0.3)
        hold("w", 1.0)  # +x at 25 % of 0.4 m/s
        time.sleep(0.8)
        at_x = rig.ee()
        child.send(" ")
        child.expect("gripper closed")
        hold("r", 0.6)  # up
        time.sleep(0.8)
        child.send("e")
        child.expect("demonstration saved")
        child.send("q")
        child.expect("the arm holds where it is")
    finally:
        code = child.close()
    assert code == 0, child.text[-3000:]
    demos = _demos_since(rig, before)
    assert len(demos) == 1
    d = demos[0]
    t, pose, grip = np.asarray(d.t), np.asarray(d.pose), np.asarray(d.gripper)
    rate = (len(t) - 1) / (t[-1] - t[0])
    dx = at_x[0] - p0[0]
    closed = grip < 0.5
    z_gripped = pose[np.argmax(closed), 2]
    print(
        f"keyboard: {len(t)} samples at {rate:.1f} Hz over {t[-1]:.1f} s, +x {dx * 1000:.0f} mm, "
        f"gripper closed {closed.mean() * 100:.0f} % of it, lifted {(pose[-1, 2] - z_gripped) * 1000:.0f} mm"
    )
    # the recording carries its start scene; its frames are what the skill engine derives from it
    assert d.task == "lift_the_can" and recorded_frames(d.task, d.frames, d.scene)[0] == ["potted_meat_can"]
    assert np.allclose(np.diff(t), 0.01, atol=1e-6) and abs(rate - 100.0) < 0.01
    assert grip[0] == 1.0 and closed.any() and closed[-1] and not closed[: len(t) // 4].any()
    # held 1 s at 0.1 m/s, then stopped by the hand: 0.1 m and a little more along +x
    assert 0.08 < dx < 0.2 and abs(at_x[1] - p0[1]) < 0.01
    assert pose[-1, 2] - z_gripped > 0.04  # 'r' lifted the hand
    assert pose[:, 0].max() - pose[0, 0] > 0.06  # the +x motion is in the recording


def test_a_scripted_path_records_a_demonstration_the_tasks_judge_accepts(rig: Rig) -> None:
    svc, bus = rig.svc, rig.bus
    bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"))
    spec = load_task(rig.tasks / "lift_the_can.yaml")
    world = svc.backend.world  # type: ignore[attr-defined]
    scene = _lay_out(rig, seed=7)
    tracker, feed = run_tracker(world, spec.judge_set("demonstration"), extra=spec.task_objects[:1])
    rig.per_cycle.append(feed)
    before = set(rig.recordings.glob("*.mcap"))
    try:
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "shared.cli",
                "--robot-id",
                rig.robot_id,
                "robot",
                "guide",
                "--path",
                str(rig.tasks / "lift_the_can.yaml"),
                "--no-perception",
                "--seed",
                "3",
            ],
            cwd=ROOT,
            env=rig.env(),
            capture_output=True,
            text=True,
            timeout=120,
        )
        time.sleep(0.8)  # the can comes to rest
    finally:
        rig.per_cycle.remove(feed)
    print(out.stdout.strip())
    assert out.returncode == 0, out.stdout + out.stderr
    verdict = svc.call(lambda: judge_run(world, spec, scene, tracker))
    print(f"judge: {verdict.detail}")
    assert verdict.ok, verdict.detail
    demos = _demos_since(rig, before)
    assert len(demos) == 1 and demos[0].task == "lift_the_can"
    d = demos[0]
    assert np.allclose(np.diff(d.t), 0.01, atol=1e-6) and (np.asarray(d.gripper) < 0.5).any()
    assert recorded_frames(d.task, d.frames, d.scene)[0] == ["potted_meat_can"]


def test_bad_path_files_and_flags_are_clear_errors(rig: Rig, tmp_path: Path) -> None:
    from services.sim.guide_path import PathFileError, load_path

    bad = tmp_path / "p.yaml"
    cases = [
        (
            "task: lift_the_can\npath:\n  waypoints:\n    - {at: potted_meat_can, duration: -1}\n",
            "greater than 0",
        ),
        (
            "path:\n  waypoints:\n    - {at: potted_meat_can, duration: 1}\n",
            "give 'task:' in the file or --task",
        ),
        ("task: t\nwaypoints: []\n", "a mapping with 'path:'"),
        ("task: t\ncolour: red\npath: {planner: grasp_and_place}\n", "unknown key(s) ['colour']"),
        ("task: t\npath: {planner: teleport}\n", "path.planner: Extra inputs are not permitted"),
    ]
    for text, message in cases:
        bad.write_text(text)
        with pytest.raises(PathFileError, match=re.escape(message)):
            load_path(bad)
    with pytest.raises(PathFileError, match="none.yaml: cannot read"):
        load_path(tmp_path / "none.yaml")
    assert load_path(rig.tasks / "lift_the_can.yaml").objects == ("potted_meat_can",)
    for flags, message in [
        (["--path", str(bad)], "path.planner: Extra inputs are not permitted"),
        (["--rate", "5"], "--rate must be within 20..200"),
        ([], "keyboard guiding needs a terminal"),
    ]:
        out = subprocess.run(
            [sys.executable, "-m", "shared.cli", "--robot-id", rig.robot_id, "robot", "guide", *flags],
            cwd=ROOT,
            env=rig.env(),
            capture_output=True,
            text=True,
            stdin=subprocess.DEVNULL,
            timeout=60,
        )
        assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_a_guided_start_hands_the_robot_perceptions_scene_else_none(rig: Rig) -> None:
    """Every guiding device starts through :meth:`GuideClient.start`: the scene perception captures
    now goes with the request and is what the demonstration records (the skill engine's frames
    come from it); with no perception the robot records the simulator's true poses. The
    perception peer here is a stand-in queryable that reports the can 30 mm off its true pose, so
    which scene was recorded can be told apart."""
    from services.robot.guide_client import GuideClient
    from services.robot.teaching import scene_from_poses
    from shared.messages import EpisodeStarted, SceneReply

    truth = rig.svc.call(lambda: rig.svc.backend.world.object_poses(), timeout=10)  # type: ignore[attr-defined]
    seen = {"potted_meat_can": np.asarray(truth["potted_meat_can"], float) + np.r_[0.03, 0, 0, 0, 0, 0, 0]}

    def started_scenes(before: set[Path]) -> list[EpisodeStarted]:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            new = sorted(set(rig.recordings.glob("*.mcap")) - before)
            got = [m.message for f in new for m in read_messages(f) if isinstance(m.message, EpisodeStarted)]
            if got:
                return got
            time.sleep(0.2)
        return []

    client = GuideClient(rig.bus)
    perception = Bus("perception", rig.robot_id)
    try:
        # no perception on the bus: nothing handed, the robot's ground truth recorded
        before = set(rig.recordings.glob("*.mcap"))
        assert client.start("lift_the_can") == (0, "ground_truth")
        client.teach("cancel")
        (ep,) = started_scenes(before)
        assert ep.scene_source == "ground_truth" and ep.scene is not None
        (can,) = [o for o in ep.scene.objects if o.object_class == "potted_meat_can"]
        assert np.linalg.norm(np.asarray(can.pose)[:3] - truth["potted_meat_can"][:3]) < 1e-6

        perception.queryable(
            perception.keys.perception_capture,
            None,
            lambda _req: SceneReply(scene=scene_from_poses(seen, source="detected")),
        )
        time.sleep(0.5)  # the queryable's declaration reaches the router
        before = set(rig.recordings.glob("*.mcap"))
        assert client.start("lift_the_can") == (1, "perception")
        client.teach("cancel")
        (ep,) = started_scenes(before)
        assert ep.scene_source == "perception" and ep.scene is not None
        (can,) = [o for o in ep.scene.objects if o.object_class == "potted_meat_can"]
        off = np.asarray(can.pose)[:3] - truth["potted_meat_can"][:3]
        assert abs(off[0] - 0.03) < 1e-6 and abs(off[1]) < 1e-6  # perception's scene, not the truth
    finally:
        perception.close()
        client.close()
        rig.bus.get(rig.bus.keys.robot_mode, ModeRequest(mode="hold"))
