"""``skillweave teach`` end to end, with tasks that are in no file of the repository.

The test writes only a scripted path (data, in a temporary folder); ``skillweave teach`` does
the rest as a user would run it: five demonstrations guided through ``robot/guide`` along that
path from the scene perception captured at each start (never the built-in teacher), the task file
written to a temporary task folder, the skill trained and its schema generated from the
description. Then the agent is told, in other words than the description ("the spam"), to do it
on novel scenes, perception in the loop, and the physics judges each outcome by the task file's
own predicates (``--judge``).

One stack (recorder, robot at wall-clock speed — guiding needs it —, perception, skills, agent,
as processes on a private bus) serves the module.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shared.bus import ENV_PORT, Bus, free_port
from shared.config import ENV_TASKS, calibration_file
from shared.judge import judge
from shared.tasks import TaskSpec, load_task

ROOT = Path(__file__).resolve().parents[2]

# the scripted hand of robot/guide (branch wt-guide): until it is merged there is nothing to guide with
pytest.importorskip("services.sim.guide_path", reason="robot/guide's scripted hand is not in this tree yet")
pytestmark = pytest.mark.slow

#: the can into the bowl: a top grasp across the can's 60 mm side, over the bowl's rim, let go low.
#: ``down``, not ``top_down``: the grasp keeps one yaw in the can's own frame (a folded yaw would
#: put it at 90° in some demonstrations and 270° in others, two motions the skill would average)
PATH_INTO_BOWL = """\
task: put_in_bowl
path:
  waypoints:
    - {at: potted_meat_can, reference: top, orientation: down, yaw_deg: 90, duration: 2.0,
       vary: [approach_height, bulge, yaw]}
    - {name: grasp, at: potted_meat_can, reference: top, offset: [0, 0, -0.02], duration: 1.0,
       vary: [grasp_height], gripper: close, settle: true, dwell: 0.4}
    - {at: potted_meat_can, reference: top, offset: [0, 0, 0.10], duration: 1.2}
    - {name: over_bowl, at: bowl, z: {from: table, grip: grasp}, offset: [0, 0, 0.11], duration: 2.0,
       vary: {place_offset: 1, bulge: -1}}
    - {at: bowl, z: {from: table, grip: grasp}, offset: [0, 0, 0.03], duration: 1.2,
       gripper: open, settle: true, dwell: 0.4}
    - {at: over_bowl, duration: 1.0}
"""

#: the meat can stacked on the coffee can: carried over its top, set down 6 mm above it
PATH_STACK = """\
task: stack_on_can
path:
  waypoints:
    - {at: potted_meat_can, reference: top, orientation: down, yaw_deg: 90, duration: 2.0,
       vary: [approach_height, bulge, yaw]}
    - {name: grasp, at: potted_meat_can, reference: top, offset: [0, 0, -0.02], duration: 1.0,
       vary: [grasp_height], gripper: close, settle: true, dwell: 0.4}
    - {at: potted_meat_can, reference: top, offset: [0, 0, 0.10], duration: 1.2}
    - {name: over_can, at: master_chef_can, z: {from: table, heights: {master_chef_can: 1}, grip: grasp},
       offset: [0, 0, 0.05], duration: 2.0, vary: {place_offset: 0.5, bulge: -1}}
    - {at: master_chef_can, z: {from: table, heights: {master_chef_can: 1}, grip: grasp},
       offset: [0, 0, 0.006], duration: 1.2, gripper: open, settle: true, dwell: 0.4}
    - {at: over_can, duration: 1.0}
"""


@dataclass
class Stack:
    workdir: Path
    tasks: Path
    robot_id: str
    port: int
    bus: Bus
    sup: Any

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env[ENV_PORT] = str(self.port)
        env["PYTHONPATH"] = str(ROOT)
        return env

    def teach(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "shared.cli", "--robot-id", self.robot_id, "teach", *args],
            cwd=ROOT,
            env=self.env(),
            capture_output=True,
            text=True,
            timeout=600,
        )


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    from services.demo.processes import SERVICES, demo_supervisor, service_command

    workdir = tmp_path_factory.mktemp("teach")
    tasks = workdir / "tasks"  # empty: every task of this test is made by `skillweave teach`
    tasks.mkdir()
    port, robot_id = free_port(), f"tn{uuid.uuid4().hex[:6]}"
    sup = demo_supervisor(workdir, robot_id, port, calibration_file())
    assert sup.env is not None
    sup.env[ENV_TASKS] = str(tasks)
    saved = os.environ.get(ENV_PORT)
    os.environ[ENV_PORT] = str(port)
    (workdir / "skills").mkdir()
    bus = Bus("cli", robot_id)
    try:
        for name in SERVICES:
            sup.start(name, service_command(name, workdir, 1.0))  # wall-clock speed: guiding needs it
        for name in SERVICES:
            assert bus.wait_alive(name, timeout=240.0), f"{name} did not come up:\n{sup.log_tail(name)}"
        yield Stack(workdir, tasks, robot_id, port, bus, sup)
    finally:
        bus.close()
        sup.stop(grace=10.0)
        if saved is None:
            os.environ.pop(ENV_PORT, None)
        else:
            os.environ[ENV_PORT] = saved


def truth(bus: Bus) -> dict[str, np.ndarray]:
    from shared.messages import Empty, SimSceneReply

    reply = bus.get(bus.keys.robot_scene, Empty(), SimSceneReply, timeout=5.0)
    return {o.name: np.asarray(o.pose, float) for o in reply.objects}


def episodes(
    stack: Stack, spec: TaskSpec, prompt: str, objects: list[str], seeds: range
) -> list[tuple[int, bool, str]]:
    """Novel scenes (``--scatter``'s layout, other seeds than the teaching ones); the agent is told
    ``prompt``; each outcome judged from the simulator's true poses by the task's predicates."""
    from services.demo.teach import scatter
    from shared.messages import SayReply, SayRequest

    out = []
    for seed in seeds:
        scatter(stack.bus, objects, seed)
        time.sleep(0.5)  # perception's copy of the world follows the robot's state stream
        start = truth(stack.bus)
        reply = stack.bus.get(
            stack.bus.keys.agent_say,
            SayRequest(text=prompt, session=f"s{seed}", wait=True),
            SayReply,
            timeout=180.0,
            raise_on_error=False,  # a refused or failed motion is a failed episode, not an error
        )
        time.sleep(1.5)  # the objects come to rest
        verdict = judge(spec.judge_set("eval"), truth(stack.bus), start)
        calls = ", ".join(f"{c.name}({c.arguments})" for c in reply.tool_calls)
        out.append((seed, verdict.ok and reply.ok, f"{calls} -> {reply.outcome}: {verdict.detail}"))
    return out


def _teach_and_judge(
    stack: Stack,
    tmp_path: Path,
    name: str,
    path_text: str,
    describe: str,
    objects: list[str],
    judge_kind: str,
    prompt: str,
    scenes: int,
    need: int,
) -> None:
    path = tmp_path / f"{name}_path.yaml"
    path.write_text(path_text)
    t0 = time.monotonic()
    proc = stack.teach(
        name,
        "--describe",
        describe,
        "--objects",
        ",".join(objects),
        "--demos",
        "5",
        "--path",
        str(path),
        "--scatter",
        ",".join(objects),
        "--judge",
        judge_kind,
        "--tasks",
        str(stack.tasks),
        "--seed",
        "1",
    )
    print(proc.stdout, proc.stderr)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    taught_s = time.monotonic() - t0
    # five demonstrations guided through robot/guide (the follower's pushes), from perception
    assert proc.stdout.count("pushes on robot/guide") == 5
    assert proc.stdout.count("(perception,") == 5
    spec = load_task(stack.tasks / f"{name}.yaml")  # the file it wrote loads with the registry
    assert spec.frames == tuple(objects)
    assert spec.demonstrations == 5 and spec.description == describe
    assert [p.kind for p in spec.judge_set("eval")][0] == (
        "inside" if judge_kind == "inside" else "resting_on"
    )
    assert "trained Skill" in proc.stdout
    results = episodes(stack, spec, prompt, objects, range(5000, 5000 + scenes))
    for seed, ok, detail in results:
        print(f"{name} scene seed {seed}: {'ok' if ok else 'FAILED'} {detail}")
    good = sum(ok for _, ok, _ in results)
    print(f"{name}: {good}/{scenes} judged successes (taught in {taught_s:.0f} s)")
    # the agent mapped the prompt's words onto the new skill's fields
    assert all(spec.skill in d for _, _, d in results), results
    assert good >= need, results


def test_put_the_spam_in_the_bowl(stack: Stack, tmp_path: Path) -> None:
    _teach_and_judge(
        stack,
        tmp_path,
        "put_in_bowl",
        PATH_INTO_BOWL,
        "put the meat can into the bowl",
        ["potted_meat_can", "bowl"],
        "inside",
        "put the spam in the bowl",
        scenes=10,
        # the target is 8/10. Measured with the robot taking the other of a parallel
        # gripper's two equal grasps when joint 7 cannot turn to the taught one
        # (services.robot.preparation.half_turned; before it, seed 5001 was refused at joint 7
        # 172.4°): 9/10 on seeds 5000-5009 and 8/10 on 6000-6009 (load 10-13). Every miss left is
        # joint 4 (the elbow, -117.0 to -117.5° against -117° allowed: seeds 5004, 6000, 6004):
        # the predicted carry passes 0.38-0.405 m from the base axis at 0.18 m height, where a
        # downward hand needs the elbow bent beyond its limit. 8/10 on the second range leaves no
        # margin, so the floor stays one scene below it until that is fixed (issue 13 open)
        need=7,
    )


def test_stack_the_spam_on_the_coffee_can(stack: Stack, tmp_path: Path) -> None:
    _teach_and_judge(
        stack,
        tmp_path,
        "stack_on_can",
        PATH_STACK,
        "stack the meat can on the coffee can",
        ["potted_meat_can", "master_chef_can"],
        "on",
        "stack the spam on the coffee can",
        scenes=5,
        # the rate, 8 in 10: measured 5/5 on seeds 5000-5004 (seed 5001 was refused at
        # joint 7 before the half-turned grasp) and 9/10 on 6000-6009 (the miss: joint 4 at
        # -117.0°, seed 6004, as in the bowl task)
        need=4,
    )
