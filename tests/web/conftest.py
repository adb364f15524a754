"""One simulated stack, one ``skillweave web`` and one headless Chromium per module.

The stack is the fault matrix's (``tests.faults.harness.FaultStack``: ``skillweave up`` in a work
folder of its own, robot id and bus port of its own, perception's calibration cached between
runs) and the robot beside it at full speed, as the demo runs it. Grasp-and-place is taught
in the simulator (three demonstrations through the robot's teach verb, trained by the skill
engine: what the page runs must be a motion the arm can do); insert-ring is synthetic
(``services.skills.synthetic``: seconds to train), a second skill to combine with.
``skillweave web`` runs as its own process on a free port, as a user starts it; the browser is
the repository's DevTools driver (tests/viewer/chromium.py).

Screenshots go to ``$SKILLWEAVE_WEB_SHOTS`` when set (docs/img is refreshed from there by
hand), else to the test's temporary folder.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
import urllib.request
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from shared.bus import ENV_PORT, free_port
from tests.faults.harness import FaultStack
from tests.viewer.chromium import Chromium, find_chromium

REPO = Path(__file__).resolve().parents[2]
AGENT_SKILLS = REPO / "tests" / "agent" / "skills"  # the thesis skills' schemas


def train_synthetic(library: Path) -> None:
    """Insert-ring, trained on synthetic demonstrations (~2 s): a second skill to combine with."""
    from services.agent.library import load_library
    from services.skills.library import train_skill
    from services.skills.synthetic import make_skill_demos

    schemas = load_library(AGENT_SKILLS)
    demos, _ = make_skill_demos("insert", 4, seed=1)
    train_skill(library, "SkillInsertRing", demos, schema=schemas["SkillInsertRing"], overwrite=True)


def teach_and_train(stack: FaultStack, task: str = "grasp_and_place", n: int = 3) -> float:
    """``n`` simulated kinesthetic demonstrations of ``task`` through the robot's teach verb, then
    the skill trained on them through the skill engine's train verb (the demo's way, at the
    robot's full speed; a synthetic grasp-and-place plans paths the arm cannot follow), then a
    fresh box-and-cans scene. Returns the seconds it took."""
    from services.agent.library import load_library
    from shared.messages import (
        DataReply,
        DemonstrationData,
        DemonstrationRecorded,
        EpisodeStopped,
        Reply,
        SimLayoutRequest,
        SimSceneReply,
        TeachRequest,
        TrainRequest,
    )
    from shared.tasks import get_task

    assert stack.bus is not None and stack.observer is not None
    bus, obs, t0 = stack.bus, stack.observer, time.time()
    bus.get(bus.keys.robot_teach, TeachRequest(verb="run", task=task, demos=n, seed=0), Reply, timeout=10.0)
    good: list[DemonstrationRecorded] = []
    stopped_ids: set[str] = set()
    while len(stopped_ids) < n:
        stop = obs.wait_for(
            lambda s: s.type == "EpisodeStopped" and s.message.episode_id not in stopped_ids,  # type: ignore[attr-defined]
            timeout=180,
            since=t0,
        )
        if stop is None:
            raise RuntimeError(f"teaching {task} did not finish: {stack.log_text(tail=30)}")
        msg = stop.message
        assert isinstance(msg, EpisodeStopped)
        stopped_ids.add(msg.episode_id)
        rec = obs.event("DemonstrationRecorded", timeout=10, since=t0, episode_id=msg.episode_id)
        if msg.outcome == "completed" and rec is not None:
            assert isinstance(rec.message, DemonstrationRecorded)
            good.append(rec.message)
    if len(good) < 2:
        raise RuntimeError(f"only {len(good)} of {n} demonstrations of {task} succeeded")
    schema = load_library(AGENT_SKILLS)[get_task(task).skill]
    # the scene at each start travels with it: the skills service derives the task frames
    data = [DemonstrationData.of_recording(d) for d in good]
    bus.get(
        bus.keys.skills_train,
        TrainRequest(
            name=schema.action_name, demos=data, schema_yaml=schema.to_yaml(), hyper={"overwrite": 1}
        ),
        DataReply,
        timeout=120.0,
    )
    bus.get(
        bus.keys.robot_sim_layout, SimLayoutRequest(layout="box_cans", seed=5), SimSceneReply, timeout=30.0
    )
    time.sleep(1.5)  # perception's next scene is of the new layout
    return time.time() - t0


@dataclass
class WebStack:
    stack: FaultStack
    web: subprocess.Popen[bytes]
    url: str
    browser: Chromium
    shots: Path
    log: Path

    def shot(self, name: str) -> Path:
        return self.browser.save_screenshot(self.shots / f"{name}.png")


def _wait_http(url: str, proc: subprocess.Popen[bytes], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"skillweave web exited with {proc.returncode}")
        try:
            with urllib.request.urlopen(url + "api/config", timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.2)
    raise RuntimeError(f"skillweave web did not answer {url} within {timeout} s")


@contextlib.contextmanager
def web_stack(
    workdir: Path,
    services: tuple[str, ...],
    robot_speed: str,
    prepare: Callable[[FaultStack], float] | None = None,
    ready_timeout: float = 420.0,
) -> Iterator[WebStack]:
    """``skillweave up`` of ``services``, the robot beside it at ``robot_speed``, ``skillweave web``
    on a free port and a headless Chromium; ``prepare(stack)`` runs once everything is ready."""
    chromium = find_chromium()
    if chromium is None:
        pytest.skip("no chromium on PATH")
    saved_port = os.environ.get(ENV_PORT)
    rid = "w" + uuid.uuid4().hex[:8]
    stack = FaultStack(
        workdir=workdir, robot_id=rid, port=free_port(), services=services, observer_name="webtest"
    )
    robot: subprocess.Popen[bytes] | None = None
    web_proc: subprocess.Popen[bytes] | None = None
    browser: Chromium | None = None
    log = workdir / "web.log"
    try:
        with (workdir / "robot.log").open("wb") as out:
            robot = subprocess.Popen(
                [
                    sys.executable,
                    "-u",
                    "-m",
                    "shared.cli",
                    "--robot-id",
                    rid,
                    "robot",
                    "serve",
                    "--speed",
                    robot_speed,
                ],
                cwd=workdir,
                env=stack.env(),
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        stack.start()
        port = free_port()
        with log.open("wb") as out:
            web_proc = subprocess.Popen(
                [
                    sys.executable,
                    "-u",
                    "-m",
                    "shared.cli",
                    "--robot-id",
                    stack.robot_id,
                    "web",
                    "--port",
                    str(port),
                ],
                cwd=workdir,
                env=stack.env(),
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        url = f"http://127.0.0.1:{port}/"
        # 420 s: with no cached calibration perception calibrates first (measured 143 s at load 10)
        startup = stack.wait_all_ready(timeout=ready_timeout)
        startup["robot"] = stack.wait_ready("robot", timeout=60)
        missing = [name for name, t in startup.items() if t is None]
        if missing:
            pytest.fail(f"not ready in {ready_timeout:.0f} s: {missing}\n{stack.log_text(tail=60)}")
        if "perception" in services:
            stack.keep_calibration()
        took = prepare(stack) if prepare is not None else 0.0
        print(f"stack ready in {max(t or 0 for t in startup.values()):.0f} s; prepared in {took:.0f} s")
        _wait_http(url, web_proc, 30)
        browser = Chromium(chromium, width=1400, height=900)
        shots = Path(os.environ.get("SKILLWEAVE_WEB_SHOTS") or workdir / "shots")
        yield WebStack(stack, web_proc, url, browser, shots, log)
    finally:
        if browser is not None:
            browser.close()
        if web_proc is not None and web_proc.poll() is None:
            web_proc.terminate()
            try:
                web_proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                web_proc.kill()
                web_proc.wait()
        stack.close()
        if robot is not None and robot.poll() is None:
            robot.terminate()
            try:
                robot.wait(timeout=15)
            except subprocess.TimeoutExpired:
                robot.kill()
                robot.wait()
        if saved_port is None:
            os.environ.pop(ENV_PORT, None)
        else:
            os.environ[ENV_PORT] = saved_port


@pytest.fixture(scope="module")
def web(tmp_path_factory: pytest.TempPathFactory) -> Iterator[WebStack]:
    """The chat's stack: grasp-and-place taught in the simulator, the robot at full speed (as the
    demo runs it, so teaching takes seconds)."""
    workdir = tmp_path_factory.mktemp("web")
    train_synthetic(workdir / "skills")
    with web_stack(
        workdir, ("recorder", "perception", "skills", "agent"), "0", prepare=teach_and_train
    ) as ws:
        yield ws


@pytest.fixture(scope="module")
def teach_web(tmp_path_factory: pytest.TempPathFactory) -> Iterator[WebStack]:
    """The teach panel's stack: the robot paced to wall time (the guide verb's 0.1 s lease is wall
    time; it refuses pushes to a simulation running faster), the recorder and the skill engine.
    No perception: a demonstration's start scene is the simulator's truth (flagged so)."""
    workdir = tmp_path_factory.mktemp("teachweb")
    with web_stack(workdir, ("recorder", "skills"), "1", ready_timeout=180.0) as ws:
        yield ws
