"""Another tool reads the bus: a bare Zenoh session asks the real services with ``?format=json``.

The querying side is a separate ``python -I -c`` process whose code imports ``zenoh``, ``json``,
``sys`` and ``time`` and nothing of this project (it checks that no project module got loaded);
it asks ``skills/list``, ``robot/state`` (twice) and ``perception/capture`` (with the image) of a
real ``skillweave robot``, ``skillweave skills serve`` and ``skillweave perception`` and prints
what it read with ``json`` alone. This process then checks those documents against the committed
wire spec (``spec/wire/v1``, with ``jsonschema``) and against the truth: the skill library on
disk, the state stream, and the simulator's object poses.
"""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest

from shared.bus import ENV_PORT, Bus, free_port
from shared.messages import Empty, RobotState, SimSceneReply
from shared.wire_spec import SPEC_DIR

REPO = Path(__file__).resolve().parents[2]

#: The other tool. Nothing but zenoh and the standard library.
BARE_QUERY = r"""
import json, sys, time, zenoh

port, rid = sys.argv[1], sys.argv[2]
conf = zenoh.Config.from_json5(json.dumps({
    "mode": "peer",
    "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
    "scouting": {"multicast": {"enabled": False}},
}))
session = zenoh.open(conf)

def get(selector, payload=None, timeout=30.0):
    deadline = time.monotonic() + 60.0
    while True:
        replies = list(session.get(selector, payload=payload, timeout=timeout))
        if replies:
            r = replies[0]
            if r.ok is None:
                sys.exit(f"{selector}: error reply {r.err.payload.to_bytes().decode()}")
            return {"encoding": str(r.ok.encoding), "doc": json.loads(r.ok.payload.to_bytes())}
        if time.monotonic() > deadline:
            sys.exit(f"nobody answers {selector}")
        time.sleep(0.2)

out = {
    "skills": get(f"sw/{rid}/skills/list?format=json"),
    "state1": get(f"sw/{rid}/robot/state?format=json"),
}
time.sleep(0.3)
out["state2"] = get(f"sw/{rid}/robot/state?format=json")
out["capture"] = get(f"sw/{rid}/perception/capture?format=json", payload=b'{"include_image": true}')
unknown = list(session.get(f"sw/{rid}/skills/list?format=xml", timeout=10.0))
out["unknown_format"] = unknown[0].err.payload.to_bytes().decode() if unknown and unknown[0].err else None
out["project_modules"] = sorted(m for m in sys.modules if m.split(".")[0] in ("shared", "services"))
session.close()
print(json.dumps(out))
"""


@dataclass
class Stack:
    robot_id: str
    port: int
    library: Path
    bus: Bus


def _start(args: list[str], robot_id: str, env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "shared.cli", "--robot-id", robot_id, *args],
        cwd=log.parent,
        env=env,
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
    )


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    """Robot, skill engine and perception as real processes on a port of their own."""
    from services.skills.library import train_skill
    from services.skills.synthetic import make_skill_demos

    tmp = tmp_path_factory.mktemp("bare")
    library = tmp / "skills"
    train_skill(library, "SkillGraspAndPlace", make_skill_demos("grasp_and_place", 3, seed=1)[0])
    port = free_port()
    robot_id = "bare" + uuid.uuid4().hex[:6]
    env = {
        **os.environ,
        ENV_PORT: str(port),
        "PYTHONPATH": str(REPO),
        "PYTHONUNBUFFERED": "1",
        "MUJOCO_GL": "egl",
    }
    previous = os.environ.get(ENV_PORT)
    os.environ[ENV_PORT] = str(port)
    procs = [
        _start(["robot", "--speed", "1", "--no-perception"], robot_id, env, tmp / "robot.log"),
        _start(["skills", "serve", "--library", str(library)], robot_id, env, tmp / "skills.log"),
        # no calibration yet: it calibrates in simulation first (the slow part, ~30 s)
        _start(
            ["perception", "--calibration", str(tmp / "scene_camera.yaml"), "--period", "0"],
            robot_id,
            env,
            tmp / "perception.log",
        ),
    ]
    bus = Bus("probe", robot_id, liveliness=False, status_period=None)
    try:
        deadline = time.monotonic() + 300
        for service in ("robot", "skills", "perception"):  # perception: ready once a capture works
            left = max(1.0, deadline - time.monotonic())
            if not bus.wait_alive(service, timeout=left):
                logs = "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(tmp.glob("*.log")))
                raise AssertionError(f"{service} did not come up\n{logs}")
        yield Stack(robot_id, port, library, bus)
    finally:
        bus.close()
        for proc in procs:
            proc.send_signal(signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if previous is None:
            os.environ.pop(ENV_PORT, None)
        else:
            os.environ[ENV_PORT] = previous


def schema(type_name: str) -> dict[str, Any]:
    return json.loads((SPEC_DIR / "messages" / f"{type_name}.json").read_text())


def check_array(obj: dict[str, Any], dtype: str, ndim: int) -> np.ndarray:
    """An array as the JSON answer writes it, read back with numpy only to check it."""
    assert set(obj) == {"dtype", "shape", "data"} and obj["dtype"] == dtype
    cells = np.array(obj["data"], dtype=object)
    assert list(cells.shape) == obj["shape"] and cells.ndim == ndim
    if dtype == "float32":
        cells[cells == None] = np.nan  # noqa: E711 - null is NaN (no depth return)
    return cells.astype(dtype)


@pytest.mark.slow
def test_a_bare_zenoh_session_reads_skills_state_and_a_capture_with_json_alone(stack: Stack) -> None:
    states: list[RobotState] = []
    sub = stack.bus.subscribe(stack.bus.keys.robot_state, RobotState, states.append)
    time.sleep(0.5)
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-I", "-c", BARE_QUERY, str(stack.port), stack.robot_id],
        cwd="/",
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
        capture_output=True,
        text=True,
        timeout=240,
    )
    elapsed = time.monotonic() - t0
    sub.close()
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout)
    assert out["project_modules"] == []
    for what in ("skills", "state1", "state2", "capture"):
        assert out[what]["encoding"] == "application/json", what
    assert "unknown format 'xml'" in out["unknown_format"] and "format=json" in out["unknown_format"]

    # skills/list: the library on disk
    skills = out["skills"]["doc"]
    jsonschema.Draft202012Validator(schema("SkillListReply")).validate(skills)
    assert skills["type"] == "SkillListReply" and skills["source"] == "skills" and skills["payload"]["ok"]
    (info,) = skills["payload"]["skills"]
    assert info["name"] == "SkillGraspAndPlace" and info["n_frames"] == 2
    assert (stack.library / "SkillGraspAndPlace").is_dir()

    # robot/state: the latest state of the stream, newer on the second ask
    s1, s2 = out["state1"]["doc"], out["state2"]["doc"]
    for doc in (s1, s2):
        jsonschema.Draft202012Validator(schema("StateReply")).validate(doc)
        assert doc["type"] == "StateReply" and doc["source"] == "robot" and doc["payload"]["ok"]
    st1, st2 = s1["payload"]["state"], s2["payload"]["state"]
    assert st1["mode"] == "hold" and st1["q"]["dtype"] == "float64" and st1["q"]["shape"] == [7]
    assert st2["t_sim"] > st1["t_sim"]  # 0.3 s apart at 100 Hz: a later state
    streamed = {round(s.t_sim, 9): s for s in states}
    assert states and states[0].t_sim <= st1["t_sim"] <= states[-1].t_sim
    match = streamed.get(round(st1["t_sim"], 9))
    assert match is not None, "the state answered is not one that was published"
    assert np.array_equal(np.array(st1["q"]["data"]), match.q)
    assert np.array_equal(np.array(st1["ee_pose"]["data"]), match.ee_pose)

    # perception/capture with the image: the objects where the simulator has them
    cap = out["capture"]["doc"]
    image = cap["payload"]["image"]
    rgb = check_array(image["rgb"], "uint8", 3)
    depth = check_array(image["depth"], "float32", 2)
    assert rgb.shape == (480, 640, 3) and depth.shape == (480, 640)
    assert rgb.std() > 5 and 0.2 < np.nanmedian(depth) < 3.0  # a picture, metres
    light = copy.deepcopy(cap)  # the schema check on the whole document, the image cut to 2 rows
    for name in ("rgb", "depth"):
        light["payload"]["image"][name]["data"] = image[name]["data"][:2]
        light["payload"]["image"][name]["shape"][0] = 2
    jsonschema.Draft202012Validator(schema("SceneReply")).validate(light)
    scene = cap["payload"]["scene"]
    assert cap["payload"]["ok"] and scene["image_id"] == image["image_id"]
    truth = stack.bus.get(stack.bus.keys.robot_scene, Empty(), SimSceneReply)
    where = {o.object_class: o.pose for o in truth.objects}
    on_table = {c for c, p in where.items() if abs(p[2]) < 0.05}  # not parked off the table
    known = [o for o in scene["objects"] if o["source"] == "detected" and o["object_class"] in on_table]
    assert len(known) >= 2, (
        sorted(on_table),
        [(o["object_class"], o["confidence"]) for o in scene["objects"]],
    )
    errors = {}
    for obj in known:
        assert obj["pose"]["dtype"] == "float64" and obj["pose"]["shape"] == [7]
        position = np.array(obj["pose"]["data"])[:3]
        errors[obj["object_class"]] = round(
            float(np.linalg.norm(position - where[obj["object_class"]][:3])), 4
        )
    assert max(errors.values()) < 0.02, errors  # metres
    mb = len(json.dumps(cap)) / 1e6
    print(
        f"bare zenoh: answered in {elapsed:.1f} s, capture {mb:.1f} MB of JSON, position errors (m) {errors}"
    )
