""" "Measure the ring" end to end: agent -> real skill engine (separate process) -> robot stand-in.

The skill library holds TP-KMPs trained on the skill engine's synthetic demonstrations with
the thesis skills' schemas; ``skillweave skills serve`` runs the real engine on a private bus.
The test process plays perception (the ring scene) and the robot (records the trajectory it
is asked to execute) as STAND-INs. ``skillweave say`` must combine grasp-and-place's grasp
frame with insert-ring's frame (thesis Table 5.2), have the engine build the skill, and send
its prediction: the path must pass the ring first and the measurement unit later.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from services.agent.library import load_library
from services.skills.library import train_skill
from services.skills.synthetic import make_skill_demos
from shared.bus import ENV_PORT, Bus, free_port
from shared.messages import (
    CaptureRequest,
    ExecuteReply,
    ExecuteRequest,
    ExecutionFinished,
    Scene,
    SceneObject,
    SceneReply,
)
from shared.objects import task_frame
from shared.skill_schema import load_schema

from .agent_proc import agent_service
from .conftest import SKILLS_DIR

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow

RING = np.array([0.55, 0.25, 0.05, 0, 0, 0, 1.0])
UNIT = np.array([0.60, 0.0, 0.05, 0, 0, 0, 1.0])


def test_measure_the_ring_combines_trains_nothing_and_moves_past_ring_then_unit(tmp_path, monkeypatch):
    schemas = load_library(SKILLS_DIR)
    for task, name in [
        ("grasp_and_place", "SkillGraspAndPlace"),
        ("grasp_and_pour", "SkillGraspAndPour"),
        ("insert", "SkillInsertRing"),
    ]:
        demos, _ = make_skill_demos(task, 4, seed=1)
        train_skill(tmp_path, name, demos, schema=schemas[name])

    port, robot_id = str(free_port()), "t" + uuid.uuid4().hex[:8]
    monkeypatch.setenv(ENV_PORT, port)
    env = {**os.environ, ENV_PORT: port, "PYTHONPATH": str(ROOT), "HF_HUB_OFFLINE": "1"}
    executed: list[ExecuteRequest] = []
    with Bus("standin", robot_id) as bus:
        scene = [
            SceneObject(
                name="bearing_ring",
                object_class="bearing_ring",
                pose=RING,
                size=[0.06, 0.06, 0.02],
                confidence=0.9,
            ),
            SceneObject(
                name="ring_measurement_unit",
                object_class="ring_measurement_unit",
                pose=UNIT,
                size=[0.12, 0.14, 0.16],
                confidence=1.0,
                source="declared",
            ),
        ]
        bus.queryable(
            bus.keys.perception_capture,
            CaptureRequest,
            lambda req: SceneReply(scene=Scene(stamp=time.time(), objects=scene)),
        )

        def execute(req: ExecuteRequest) -> ExecuteReply:
            executed.append(req)
            done = ExecutionFinished(
                execution_id=req.execution_id, rms_error_mm=2.0, max_error_mm=5.0, duration=10.0
            )
            threading.Timer(0.3, bus.emit, args=(done,)).start()
            return ExecuteReply(execution_id=req.execution_id)

        bus.queryable(bus.keys.robot_execute, ExecuteRequest, execute)
        engine = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "shared.cli",
                "--robot-id",
                robot_id,
                "skills",
                "serve",
                "--library",
                str(tmp_path),
            ],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            assert bus.wait_alive("skills", timeout=60)
            time.sleep(1.0)  # the engine's queryables are declared right after its token
            with agent_service(bus, env, robot_id, tmp_path):  # `say` is its thin client
                r = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "shared.cli",
                        "--robot-id",
                        robot_id,
                        "say",
                        "Measure the ring",
                        "--skills",
                        str(tmp_path),
                        "--json",
                    ],
                    cwd=ROOT,
                    env=env,
                    capture_output=True,
                    text=True,
                    timeout=180,
                )
        finally:
            engine.send_signal(signal.SIGTERM)
            engine.communicate(timeout=20)
    assert r.returncode == 0, r.stdout[-1500:] + r.stderr[-1500:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    names = [c["name"] for c in out["tool_calls"]]
    assert names[0] == "CombineSkills"
    assert out["tool_calls"][0]["arguments"]["combination_dict"] == {
        "SkillGraspAndPlace": "self.object_to_grasp",
        "SkillInsertRing": "self.measurement_unit",
    }
    combined = names[1]
    assert out["executed"][0]["compatibility"]["verdict"] in ("compatible", "needs_manipulation")
    saved = load_schema(tmp_path / combined / "schema.yaml")  # the engine stored it with the agent's schema
    assert saved.object_order == ["self.object_to_grasp", "self.measurement_unit"]

    assert len(executed) == 1 and executed[0].skill == combined
    pos = executed[0].trajectory.pose[:, :3]
    # the skill engine parameterises skills with the objects' task frames (shared.objects.task_frame)
    ring_frame = task_frame("bearing_ring", RING)[:3]
    unit_frame = task_frame("ring_measurement_unit", UNIT)[:3]
    n = len(pos)
    d_ring = np.linalg.norm(pos - ring_frame, axis=1)
    d_unit = np.linalg.norm(pos - unit_frame, axis=1)
    assert d_ring[: n // 2].min() < 0.04  # the grasp approaches the ring (within 40 mm) in the first half
    assert d_unit[n // 2 :].min() < 0.10  # and the insertion reaches the unit in the second half
    assert int(np.argmin(d_ring)) < int(np.argmin(d_unit))
