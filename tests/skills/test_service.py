"""The skills service in a real subprocess, queried over Zenoh from this process."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import numpy as np
import pytest

from services.skills.synthetic import make_skill_demos, random_object_pose
from shared.bus import ENV_PORT, Bus, RemoteError, free_port
from shared.geometry import matrix_to_pose
from shared.messages import (
    CombineRequest,
    CompatRequest,
    DataReply,
    DemonstrationData,
    Empty,
    NamedFrame,
    NameRequest,
    PredictReply,
    PredictRequest,
    Reply,
    RoleObject,
    SkillCombined,
    SkillDeleted,
    SkillListReply,
    SkillTrained,
    TrainRequest,
)

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = """action_name: SkillGraspAndPlace
explanation: Grasp an object from the top and place it on another object.
possible_fields:
  object_to_grasp: {type: str, description: the object to pick up}
  object_to_place: {type: str, description: the object to put it on}
object_order: [self.object_to_grasp, self.object_to_place]
"""


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    port = str(free_port())
    old = os.environ.get(ENV_PORT)
    os.environ[ENV_PORT] = port
    robot_id = "t" + uuid.uuid4().hex[:8]
    lib = tmp_path_factory.mktemp("service_lib")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1", ENV_PORT: port}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "--robot-id",
            robot_id,
            "skills",
            "serve",
            "--library",
            str(lib),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
        env=env,
    )
    lines: list[str] = []
    ready = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "serving" in line:
                ready.set()

    threading.Thread(target=read, daemon=True).start()
    assert ready.wait(60), "".join(lines)
    bus = Bus("cli", robot_id, liveliness=False, status_period=None)
    assert bus.wait_alive("skills", timeout=20), "".join(lines)
    yield bus, lib
    bus.close()
    proc.terminate()
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
    if old is None:
        os.environ.pop(ENV_PORT, None)
    else:
        os.environ[ENV_PORT] = old


def test_train_list_predict_combine_delete_over_the_bus(service):
    bus, lib = service
    events: list[object] = []
    for t in (SkillTrained, SkillCombined, SkillDeleted):
        bus.subscribe(bus.keys.event(t.TYPE), t, events.append)

    demos, scenes = make_skill_demos("grasp_and_place", 4, seed=1)
    req = TrainRequest(
        name="SkillGraspAndPlace",
        schema_yaml=SCHEMA,
        demos=[
            DemonstrationData(
                t=d.t,
                pose=d.pose,
                gripper=d.gripper,
                frames=[NamedFrame(name=n, pose=p) for n, p in zip(("box", "can"), d.frames, strict=True)],
            )
            for d in demos
        ],
    )
    r = bus.get(bus.keys.skills_train, req, DataReply, timeout=120)
    assert r.data["name"] == "SkillGraspAndPlace" and r.data["n_frames"] == 2
    assert (lib / "SkillGraspAndPlace" / "model.npz").is_file()
    ins = make_skill_demos("insert", 4, seed=3)[0]
    bus.get(
        bus.keys.skills_train,
        TrainRequest(
            name="SkillInsertRing",
            demos=[
                DemonstrationData(
                    t=d.t, pose=d.pose, gripper=d.gripper, frames=[NamedFrame(name="unit", pose=d.frames[0])]
                )
                for d in ins
            ],
        ),
        DataReply,
        timeout=120,
    )

    listed = bus.get(bus.keys.skills_list, Empty(), SkillListReply)
    assert [s.name for s in listed.skills] == ["SkillGraspAndPlace", "SkillInsertRing"]
    assert listed.skills[0].schema_["object_order"] == ["self.object_to_grasp", "self.object_to_place"]

    rng = np.random.default_rng(3)
    frames = [
        RoleObject(role=r, name=n, pose=matrix_to_pose(random_object_pose(rng, c)))
        for r, n, c in (
            ("object_to_grasp", "box", (0.55, 0.25, 0.05)),
            ("object_to_place", "can", (0.55, -0.25, 0.05)),
        )
    ]
    pr = bus.get(
        bus.keys.skills_predict,
        PredictRequest(skill="SkillGraspAndPlace", objects=frames, n_points=120),
        PredictReply,
    )
    assert pr.trajectory is not None and pr.trajectory.pose.shape == (120, 7)
    assert pr.cov is not None and pr.cov.shape == (120, 10, 10) and pr.mean.shape == (120, 10)
    assert pr.trajectory.position_cov.shape == (120, 3, 3)
    assert np.allclose(pr.trajectory.pose[:, :3], pr.mean[:, :3])

    compat = bus.get(
        bus.keys.skills_check_compat,
        CompatRequest(
            sources=[("SkillGraspAndPlace", "self.object_to_grasp"), ("SkillInsertRing", "self.object_1")]
        ),
        DataReply,
    )
    assert compat.data["verdict"] == "compatible"
    comb = bus.get(
        bus.keys.skills_combine,
        CombineRequest(
            sources=[("SkillGraspAndPlace", "self.object_to_grasp"), ("SkillInsertRing", "self.object_1")],
            name="SkillGraspAndInsert",
        ),
        DataReply,
        timeout=60,
    )
    assert comb.data["name"] == "SkillGraspAndInsert" and comb.data["manipulated"] is False

    with pytest.raises(RemoteError, match="has 2 frame"):
        bus.get(
            bus.keys.skills_predict,
            PredictRequest(skill="SkillGraspAndPlace", objects=frames[:1]),
            PredictReply,
        )
    with pytest.raises(RemoteError, match="cannot be combined") as err:
        bus.get(
            bus.keys.skills_combine,
            CombineRequest(
                sources=[
                    ("SkillGraspAndPlace", "self.object_to_grasp"),
                    ("SkillGraspAndPlace", "self.object_to_grasp"),
                ],
                name="SkillTwice",
            ),
            DataReply,
        )
    assert (
        isinstance(err.value.reply, DataReply) and err.value.reply.data["report"]["verdict"] == "incompatible"
    )

    bus.get(bus.keys.skills_delete, NameRequest(name="SkillGraspAndInsert"), Reply)
    assert not (lib / "SkillGraspAndInsert").exists()
    deadline = 50
    while deadline and len(events) < 4:
        threading.Event().wait(0.1)
        deadline -= 1
    kinds = [type(e).__name__ for e in events]
    assert kinds.count("SkillTrained") == 2 and "SkillCombined" in kinds and "SkillDeleted" in kinds, kinds


def test_errors_come_back_as_errors(service):
    bus, _ = service
    frames = [RoleObject(role="object_to_grasp", pose=np.array([0.5, 0, 0, 0, 0, 0, 1.0]))]
    with pytest.raises(RemoteError, match="no skill named 'SkillFly'"):
        bus.get(bus.keys.skills_predict, PredictRequest(skill="SkillFly", objects=frames), PredictReply)
    with pytest.raises(RemoteError, match="CamelCase"):
        bus.get(bus.keys.skills_train, TrainRequest(name="bad name", demos=[]), DataReply)
    with pytest.raises(RemoteError, match="needs demonstrations or episodes"):
        bus.get(bus.keys.skills_train, TrainRequest(name="SkillEmpty"), DataReply)
    with pytest.raises(RemoteError, match="no skill named 'SkillNope'"):
        bus.get(bus.keys.skills_delete, NameRequest(name="SkillNope"), Reply)
    with pytest.raises(RemoteError, match="invalid request"):  # a request of the wrong type
        bus.get(bus.keys.skills_predict, Empty(), PredictReply)
