"""``skillweave robot guide --viewer`` under Xvfb: a real mouse drag in MuJoCo's viewer moves the
floating arm the way it was dragged, the demonstration it records lands in MCAP at 100 Hz, and
releasing the mouse lets go within the robot's lease; without a display the command says what to
do instead.

The mouse is real: ``xdotool`` on an Xvfb display, Ctrl+double-click on the hand (the viewer opens
looking at it from in front, screen right = the base's +y, screen up = +z), then Ctrl+right-drag.
One robot service runs in this process (each control cycle's applied force is read), over a real
Zenoh router with a recorder; the viewer is a real ``skillweave`` process, the robot's client.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from services.recorder.service import RecorderService
from services.robot.service import RobotService
from services.sim.guide_viewer import VIEW
from shared.bus import ENV_PORT, Bus, free_port
from shared.config import ENV_TASKS
from shared.eventlog import read_messages
from shared.messages import GUIDE_LEASE_S, DemonstrationRecorded, ModeRequest
from tests.robot.test_guide import TASK

ROOT = Path(__file__).resolve().parents[2]
HAVE_X = shutil.which("Xvfb") is not None and shutil.which("xdotool") is not None


@dataclass
class Cycle:
    wall: float  # time.monotonic()
    force: float  # N the hand applies in this cycle


class Output:
    """A child's stdout+stderr, read on a thread: wait for a line."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.text = ""
        self.seen = 0
        self._lock = threading.Lock()
        self._th = threading.Thread(target=self._read, daemon=True)
        self._th.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._lock:
                self.text += line

    def expect(self, what: str, timeout: float = 30.0) -> float:
        """Waits for ``what`` after the last match; returns when it was seen (time.monotonic())."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                at = self.text.find(what, self.seen)
            if at >= 0:
                self.seen = at + len(what)
                return time.monotonic()
            if self.proc.poll() is not None and not self._th.is_alive():
                break
            time.sleep(0.01)
        raise AssertionError(f"{what!r} not in the viewer's output; it shows:\n{self.text[-3000:]}")


@pytest.fixture(scope="module")
def xdisplay() -> Iterator[str]:
    """An Xvfb display (the screen is small: the viewer's window is 2/3 of it, drawn in software)."""
    if not HAVE_X:
        pytest.skip("Xvfb and xdotool are not installed (scripts/bootstrap.sh installs them)")
    r, w = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(w), "-screen", "0", "640x480x24", "-nolisten", "tcp"],
        pass_fds=(w,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(w)
    try:
        with os.fdopen(r) as f:
            number = f.readline().strip()
        assert number.isdigit(), "Xvfb did not report its display"
        yield f":{number}"
    finally:
        proc.terminate()
        proc.wait(10)


def _xdo(display: str, *args: str) -> str:
    out = subprocess.run(
        ["xdotool", *args], env={**os.environ, "DISPLAY": display}, capture_output=True, text=True, timeout=30
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_a_mouse_drag_in_the_viewer_moves_the_arm_records_and_lets_go(
    xdisplay: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    tasks = tmp_path_factory.mktemp("tasks")
    (tasks / "lift_the_can.yaml").write_text(TASK)
    recordings = tmp_path_factory.mktemp("recordings")
    port, robot_id = free_port(), f"gv{uuid.uuid4().hex[:6]}"
    saved = {k: os.environ.get(k) for k in (ENV_PORT, ENV_TASKS)}
    os.environ[ENV_PORT], os.environ[ENV_TASKS] = str(port), str(tasks)
    rbus, recbus, bus = Bus("robot", robot_id), Bus("recorder", robot_id), Bus("cli", robot_id)
    recorder = RecorderService(recbus, recordings)
    svc = RobotService(
        rbus, speed=1.0, isolate_preparation=False, objects=("potted_meat_can",), scene_seed=None
    )
    world = svc.backend.world  # type: ignore[attr-defined]
    cycles: deque[Cycle] = deque(maxlen=20_000)
    inner = svc.robot.on_cycle
    assert inner is not None

    def hook(robot: Any) -> None:  # the control thread, right before the physics step
        inner(robot)
        cycles.append(
            Cycle(time.monotonic(), float(np.linalg.norm(world.data.xfrc_applied[world.ee_body, :3])))
        )

    svc.robot.on_cycle = hook
    svc.start()
    viewer: subprocess.Popen[str] | None = None
    try:
        assert bus.wait_alive("robot", timeout=30) and bus.wait_alive("recorder", timeout=30)
        bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"))
        ee = lambda: np.asarray(svc.driver.state().ee_pose[:3], float).copy()  # noqa: E731
        env = {
            **os.environ,
            "DISPLAY": xdisplay,
            "MUJOCO_GL": "glfw",
            "LP_NUM_THREADS": "1",  # Mesa's software renderer: one thread, the robot needs the other core
            "PYTHONPATH": str(ROOT),
            ENV_PORT: str(port),
            ENV_TASKS: str(tasks),
        }
        cmd = [sys.executable, "-u", "-m", "shared.cli", "--robot-id", robot_id, "robot", "guide", "--viewer"]
        viewer = subprocess.Popen(
            [*cmd, "--task", "lift_the_can"],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        out = Output(viewer)
        out.expect("the viewer is open", timeout=60)
        win = _xdo(xdisplay, "search", "--sync", "--onlyvisible", "--name", "MuJoCo").split()[0]
        geo = dict(kv.split("=") for kv in _xdo(xdisplay, "getwindowgeometry", "--shell", win).split())
        cx, cy = int(geo["X"]) + int(geo["WIDTH"]) // 2, int(geo["Y"]) + int(geo["HEIGHT"]) // 2
        height = int(geo["HEIGHT"])  # the 3D view is the whole window (the viewer hides its panels)
        # m a pixel of drag moves the grabbed point, whose depth is the view's distance
        per_px = 2.0 * np.tan(np.radians(world.model.vis.global_.fovy) / 2) * VIEW["distance"] / height
        _xdo(xdisplay, "key", "--window", win, "F8")
        out.expect("recording a demonstration of lift_the_can")
        _xdo(xdisplay, "mousemove", str(cx), str(cy))
        time.sleep(0.3)
        # grab the hand: Ctrl+double-click where the viewer looks (again if a loaded box's window
        # handled the two clicks too far apart to make a double-click)
        for attempt in range(3):
            _xdo(xdisplay, "keydown", "Control_L", "click", "--repeat", "2", "--delay", "80", "1")
            _xdo(xdisplay, "keyup", "Control_L")
            try:
                out.expect("selected iiwa/gripper/right_gripper", timeout=4)
                break
            except AssertionError:
                if attempt == 2:
                    raise

        def drag(dx: int, dy: int, hold: float) -> tuple[np.ndarray, float]:
            """Ctrl+right-drag by (dx, dy) pixels, held at least ``hold`` s of robot time and until
            the hand is at rest; the move and when the mouse let go."""
            p0 = ee()
            _xdo(xdisplay, "keydown", "Control_L", "mousedown", "3")
            # the viewer reads the cursor where it is when it handles the press: move once it
            # has (a person's hand, too, waits for the window to answer)
            out.expect("pulling iiwa/", timeout=10)
            for k in range(1, 11):
                _xdo(xdisplay, "mousemove", str(cx + dx * k // 10), str(cy + dy * k // 10))
                time.sleep(0.03)
            # held until the hand has arrived: it moved (the viewer's window has seen the whole
            # drag: a loaded box draws late) and is at rest (< 5 mm/s) for 0.4 s of robot time
            t0 = svc.driver.time
            rest = t0
            while svc.driver.time - t0 < 8.0:
                s = svc.driver.state()
                if np.linalg.norm(s.ee_twist[:3]) > 0.005:
                    rest = s.t
                elif s.t - t0 > hold and s.t - rest > 0.4 and np.linalg.norm(ee() - p0) > 0.01:
                    break
                time.sleep(0.02)
            moved = ee() - p0
            _xdo(xdisplay, "mouseup", "3", "keyup", "Control_L")
            up = time.monotonic()
            out.expect("let go", timeout=10)
            time.sleep(0.4)
            _xdo(xdisplay, "mousemove", str(cx), str(cy))
            return moved, up

        g = svc.guiding
        t_right = time.monotonic()
        right, up_right = drag(60, 0, 1.0)  # screen right: the base's +y
        lease = g.let_go_at - g.last_push_at  # type: ignore[operator]
        release = g.let_go_at - up_right  # type: ignore[operator]
        pushed = [c.force for c in list(cycles) if t_right <= c.wall < up_right and c.force > 0]
        after = [c.force for c in list(cycles) if c.wall > g.let_go_at]  # type: ignore[operator]
        upward, _ = drag(0, -50, 1.0)  # screen up: +z
        _xdo(xdisplay, "key", "--window", win, "F7")
        out.expect("gripper closed")
        time.sleep(0.3)
        _xdo(xdisplay, "key", "--window", win, "F8")
        out.expect("demonstration saved")
        viewer.send_signal(signal.SIGINT)  # Ctrl-C: the viewer closes, the arm holds
        out.expect("the arm holds where it is")
        code = viewer.wait(20)
        print(
            f"viewer drag right 60 px ({60 * per_px * 1000:.0f} mm at the hand): moved "
            f"{np.round(right * 1000, 1)} mm, {len(pushed)} cycles pushed at {np.median(pushed):.1f} N "
            f"median ({max(pushed):.1f} max); drag up 50 px ({50 * per_px * 1000:.0f} mm): moved "
            f"{np.round(upward * 1000, 1)} mm; released: the hand let go {release * 1000:.0f} ms after "
            f"the mouse, {lease * 1000:.0f} ms after the last push"
        )
        assert code == 130, out.text[-2000:]
        assert out.text.count("pulling iiwa/gripper/right_gripper") == 2  # the hand, at the centre
        # dragged right, the hand went +y by centimetres, hardly anywhere else
        # the viewer keeps the dragged point under the cursor (mjv_initPerturb's scale: the view's
        # height at the grabbed point's depth, ~1 m), and the hand follows it there
        assert abs(right[1] - 60 * per_px) < 0.15 * 60 * per_px, (right, 60 * per_px)
        assert abs(upward[2] - 50 * per_px) < 0.15 * 50 * per_px, (upward, 50 * per_px)
        assert np.linalg.norm(right[[0, 2]]) < 0.1 * right[1] and np.linalg.norm(upward[:2]) < 0.1 * upward[2]
        assert len(pushed) > 200 and max(pushed) <= 40.0 + 1e-6  # a person's hand, capped at 40 N
        # released: the viewer stopped pushing when its window saw the mouse let go (a software
        # renderer on a loaded box sees it late: measured 0.25 s idle, 1.5 s at load 15), and the
        # robot's lease let go after the last push (tests/robot/test_guide.py measures the lease
        # to 50 ms; here the renderer shares the two cores with the robot's control thread)
        assert GUIDE_LEASE_S <= lease < GUIDE_LEASE_S + 0.15
        assert release < 3.0 and after and max(after) == 0.0
        demos: list[DemonstrationRecorded] = []
        deadline = time.monotonic() + 10
        while not demos and time.monotonic() < deadline:
            demos = [
                m.message
                for f in sorted(recordings.glob("*_demonstration_*.mcap"))
                for m in read_messages(f)
                if isinstance(m.message, DemonstrationRecorded)
            ]
            time.sleep(0.2)
        assert len(demos) == 1 and demos[0].task == "lift_the_can"
        d = demos[0]
        t, pose, grip = np.asarray(d.t), np.asarray(d.pose), np.asarray(d.gripper)
        rate = (len(t) - 1) / (t[-1] - t[0])
        print(f"viewer demonstration: {len(t)} samples at {rate:.1f} Hz over {t[-1]:.1f} s")
        assert np.allclose(np.diff(t), 0.01, atol=1e-6) and abs(rate - 100.0) < 0.01
        assert pose[:, 1].max() - pose[0, 1] > 0.03 and pose[:, 2].max() - pose[0, 2] > 0.03
        assert grip[0] == 1.0 and grip[-1] < 0.5
    finally:
        if viewer is not None and viewer.poll() is None:
            viewer.kill()
            viewer.wait(10)
        bus.close()
        svc.close()
        rbus.close()
        recorder.close()
        recbus.close()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def test_without_a_display_the_viewer_says_to_use_the_keyboard_or_xvfb() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = str(ROOT)
    for display, message in [
        (None, "the viewer needs a display and $DISPLAY is unset"),
        (":97", "the viewer cannot open a window (X11: Failed to open display :97)"),
    ]:
        out = subprocess.run(
            [sys.executable, "-m", "shared.cli", "robot", "guide", "--viewer"],
            cwd=ROOT,
            env=env if display is None else {**env, "DISPLAY": display},
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 2, out.stderr
        assert message in out.stderr, out.stderr
        assert "guide with the keyboard (skillweave robot guide) or run under xvfb-run" in out.stderr
        assert "Traceback" not in out.stderr and "GLFWError" not in out.stderr, out.stderr
