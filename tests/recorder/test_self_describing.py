"""Recordings any tool can read (issue 17): every channel decodes and validates with a generic
reader from what the file holds; older msgpack files still read; an execution's file holds its
plan; Foxglove views with camera calibration, meshes and times that never go back."""

from __future__ import annotations

import json
import time
from pathlib import Path

import jsonschema
import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from services.recorder.recorder import Recorder
from services.recorder.replay import replay
from shared import codec, wire_schema
from shared.eventlog import (
    EpisodeWriter,
    decode_view,
    load_demonstrations,
    read_merged,
    read_messages,
    summarize,
)
from shared.keys import Keys
from shared.messages import (
    MESSAGE_TYPES,
    AgentMessage,
    CameraImage,
    CommandReceived,
    DemonstrationRecorded,
    EpisodeStarted,
    EpisodeStopped,
    ErrorEvent,
    ExecutionFinished,
    ExecutionProgress,
    ExecutionStarted,
    GroundTruthScene,
    NamedFrame,
    PlanComputed,
    RobotState,
    Scene,
    SceneObject,
    ServiceStatus,
    SkillTrained,
    ToolCall,
    ToolCallMade,
    Trajectory,
)
from tests.recorder.generic_mcap import monotonic_violations, validate_file

K = Keys("arm0")
RNG = np.random.default_rng(7)


def state(i: int, episode_id: str | None = None, execution_id: str | None = None) -> RobotState:
    return RobotState(
        t_sim=i * 0.01,
        q=RNG.normal(size=7),
        dq=RNG.normal(size=7),
        tau=RNG.normal(size=7),
        ee_pose=np.array([0.5 + i * 1e-4, 0.1, 0.4, 0.0, 0.0, 0.0, 1.0]),
        gripper=0.5,
        mode="execute" if execution_id else "idle",
        execution_id=execution_id,
        episode_id=episode_id,
    )


def objects() -> list[SceneObject]:
    yaw = np.array([0, 0, np.sin(0.4), np.cos(0.4)])
    return [
        SceneObject(
            name="cracker_box",
            object_class="cracker_box",
            pose=np.r_[0.6, -0.1, 0.0, yaw],
            size=np.array([0.06, 0.16, 0.21]),
            confidence=0.9,
        ),
        SceneObject(
            name="thing",
            object_class="unknown",
            pose=np.r_[0.4, 0.2, 0.0, yaw],
            size=np.array([0.1, 0.1, 0.2]),
            confidence=0.5,
        ),
    ]


def image(h: int = 480, w: int = 640) -> CameraImage:
    depth = RNG.uniform(0.3, 2.0, size=(h, w)).astype(np.float32)
    depth[:10] = np.nan  # no return
    return CameraImage(
        stamp=1.0,
        rgb=RNG.integers(0, 255, size=(h, w, 3), dtype=np.uint8),
        depth=depth,
        intrinsics=np.array([[600.0, 0, 320], [0, 610.0, 240], [0, 0, 1]]),
        camera_pose=np.array([1.0, 0, 1, 0.0, 0.7071068, 0.0, 0.7071068]),
    )


def plan(n: int = 50) -> PlanComputed:
    t = np.linspace(0, 3, n)
    pose = np.tile([0.5, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0], (n, 1))
    pose[:, 1] = t * 0.05
    return PlanComputed(
        skill="grasp_and_place",
        frames=[NamedFrame(name="cracker_box", pose=np.array([0.6, -0.1, 0, 0, 0, 0, 1.0]))],
        trajectory=Trajectory(
            t=t, pose=pose, gripper=np.ones(n), position_cov=np.tile(np.eye(3) * 1e-4, (n, 1, 1))
        ),
    )


def demonstration(episode_id: str, n: int = 200) -> DemonstrationRecorded:
    t = np.linspace(0, 2, n)
    pose = np.tile([0.5, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0], (n, 1))
    return DemonstrationRecorded(
        episode_id=episode_id,
        task="grasp_and_place",
        t=t,
        pose=pose,
        gripper=np.ones(n),
        q=RNG.normal(size=(n, 7)),
        frames=[NamedFrame(name="cracker_box", pose=np.array([0.6, -0.1, 0, 0, 0, 0, 1.0]))],
        scene=Scene(stamp=1.0, objects=objects()),
    )


def feed(rec: Recorder, key: str, msg, t: float, source: str = "test") -> None:  # type: ignore[no-untyped-def]
    rec.record(key, codec.encode(msg, source=source), log_time=t)


def demo_like_run(directory: Path) -> Recorder:
    """What a demo turn puts on the bus, in the robot's order: a demonstration, then a command,
    its tool call and plan, the execution (its start a few ms before its episode), the result."""
    rec = Recorder(directory)
    t = 100.0
    feed(rec, K.status("robot"), ServiceStatus(service="robot", uptime=1.0), t)
    feed(rec, K.perception_image, image(), t + 0.01, source="perception")
    feed(
        rec,
        K.perception_scene,
        Scene(stamp=t, objects=objects(), camera_pose=image(4, 4).camera_pose),
        t + 0.02,
    )
    feed(rec, K.event("GroundTruthScene"), GroundTruthScene(reason="layout", objects=objects()), t + 0.03)
    feed(
        rec,
        K.event("EpisodeStarted"),
        EpisodeStarted(
            episode_id="d1",
            kind="demonstration",
            task="grasp_and_place",
            scene=Scene(stamp=t, objects=objects()),
            scene_source="ground_truth",
        ),
        t + 0.1,
        "robot",
    )
    for i in range(100):  # 100 Hz
        feed(rec, K.robot_state, state(i, episode_id="d1"), t + 0.11 + 0.01 * i, "robot")
    feed(rec, K.event("DemonstrationRecorded"), demonstration("d1"), t + 1.2, "robot")
    feed(
        rec,
        K.event("EpisodeStopped"),
        EpisodeStopped(episode_id="d1", outcome="completed"),
        t + 1.21,
        "robot",
    )
    feed(
        rec, K.event("SkillTrained"), SkillTrained(name="grasp_and_place", n_demos=1, episodes=["d1"]), t + 2
    )
    t = 110.0
    feed(rec, K.event("CommandReceived"), CommandReceived(text="put the box down"), t, "agent")
    feed(rec, K.agent_messages, AgentMessage(role="user", text="put the box down"), t + 0.001, "agent")
    call = ToolCall(name="execute_skill", arguments={"skill": "grasp_and_place", "objects": ["cracker_box"]})
    feed(rec, K.event("ToolCallMade"), ToolCallMade(call=call), t + 0.2, "agent")
    feed(rec, K.event("PlanComputed"), plan(), t + 0.25, "skills")
    feed(rec, K.robot_state, state(0, episode_id="exec_x1", execution_id="x1"), t + 0.3, "robot")
    feed(
        rec,
        K.event("ExecutionStarted"),
        ExecutionStarted(execution_id="x1", skill="grasp_and_place", duration=3.0, n_points=50),
        t + 0.302,
        "robot",
    )
    feed(
        rec,
        K.event("EpisodeStarted"),
        EpisodeStarted(
            episode_id="exec_x1",
            kind="execution",
            skill="grasp_and_place",
            scene=Scene(stamp=t, objects=objects()),
        ),
        t + 0.305,
        "robot",
    )
    for i in range(1, 60):
        feed(
            rec,
            K.robot_state,
            state(i, episode_id="exec_x1", execution_id="x1"),
            t + 0.31 + 0.01 * i,
            "robot",
        )
        if i % 20 == 0:
            feed(
                rec,
                K.robot_progress,
                ExecutionProgress(execution_id="x1", fraction=i / 60, tracking_error_mm=1.5, t_sim=i * 0.01),
                t + 0.315 + 0.01 * i,
                "robot",
            )
    feed(
        rec,
        K.event("ExecutionFinished"),
        ExecutionFinished(execution_id="x1", rms_error_mm=1.2, max_error_mm=3.0, duration=3.0),
        t + 1.0,
        "robot",
    )
    feed(
        rec,
        K.event("EpisodeStopped"),
        EpisodeStopped(episode_id="exec_x1", outcome="completed"),
        t + 1.01,
        "robot",
    )
    feed(
        rec,
        K.event("ErrorEvent"),
        ErrorEvent(source="perception", key="k", kind="decode", error="garbage"),
        t + 1.1,
    )
    rec.close()
    return rec


# ---------------------------------------------------------------------------------------
# Self-describing channels
# ---------------------------------------------------------------------------------------


def test_a_generic_reader_validates_every_message_of_a_demo_like_run(tmp_path: Path) -> None:
    rec = demo_like_run(tmp_path)
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 3  # session, demonstration, execution
    seen: set[str] = set()
    for path in files:
        result = validate_file(path)
        assert result.messages > 0 and result.valid == result.messages, (path.name, result.errors)
        seen |= {label.split(" (")[1].rstrip(")") for label in result.by_channel}
    # every kind of record of the run was among those validated
    for name in (
        "RobotState",
        "CameraImage",
        "Scene",
        "GroundTruthScene",
        "EpisodeStarted",
        "ToolCallMade",
        "PlanComputed",
        "DemonstrationRecorded",
        "foxglove.RawImage",
        "foxglove.CameraCalibration",
        "foxglove.SceneUpdate",
        "foxglove.FrameTransforms",
        "foxglove.PosesInFrame",
    ):
        assert name in seen, (name, sorted(seen))
    assert rec.written > 170


def test_the_json_records_hold_the_exact_values_and_read_back_as_the_bus_bytes(tmp_path: Path) -> None:
    img, st, pl = image(48, 64), state(3), plan()
    path = tmp_path / "x.mcap"
    sent = {
        "img": codec.encode(img, source="perception"),
        "state": codec.encode(st, source="robot"),
        "plan": codec.encode(pl, source="skills"),
    }
    with EpisodeWriter(path) as w:
        w.write_raw(K.perception_image, sent["img"], log_time=1.0)
        w.write_raw(K.robot_state, sent["state"], log_time=2.0)
        w.write_raw(K.event("PlanComputed"), sent["plan"], log_time=3.0)
    with open(path, "rb") as f:  # what a generic tool sees: plain JSON, arrays described in place
        records = {
            ch.topic: (ch, json.loads(m.data))
            for _s, ch, m in make_reader(f).iter_messages()
            if ch.message_encoding == "json"
        }
    ch, doc = records[K.robot_state]
    assert ch.message_encoding == "json" and ch.metadata["profile"] == wire_schema.PROFILE
    assert doc["payload"]["q"] == {"dtype": "float64", "shape": [7], "data": st.q.tolist()}
    rgb = records[K.perception_image][1]["payload"]["rgb"]
    assert rgb["dtype"] == "uint8" and rgb["shape"] == [48, 64, 3]
    assert np.array_equal(
        np.frombuffer(__import__("base64").b64decode(rgb["data"]), np.uint8).reshape(48, 64, 3), img.rgb
    )
    back = {m.type: m for m in read_messages(path)}
    assert back["CameraImage"].raw == sent["img"] and back["RobotState"].raw == sent["state"]
    assert back["PlanComputed"].raw == sent["plan"]  # replay republishes what travelled
    got = back["CameraImage"].message
    assert isinstance(got, CameraImage) and got.depth is not None and img.depth is not None
    np.testing.assert_array_equal(got.depth, img.depth)  # NaN where there was no return
    assert back["RobotState"].envelope.created == codec.decode_envelope(sent["state"]).created


def test_every_message_type_has_a_self_contained_schema_in_both_array_forms() -> None:
    """The schemas are reusable (``?format=json`` answers use arrays='lists'): each one is a
    valid draft 2020-12 schema whose refs resolve, and a real instance of the type validates."""
    modes: tuple[wire_schema.ArrayMode, ...] = ("compact", "lists")
    instances = {
        "RobotState": state(1),
        "CameraImage": image(8, 8),
        "PlanComputed": plan(),
        "DemonstrationRecorded": demonstration("d", 5),
        "EpisodeStarted": EpisodeStarted(
            episode_id="e", kind="execution", scene=Scene(stamp=0.0, objects=objects())
        ),
        "GroundTruthScene": GroundTruthScene(reason="layout", objects=objects()),
        "ToolCallMade": ToolCallMade(call=ToolCall(name="x", arguments={"a": [1, 2]})),
    }
    for name in MESSAGE_TYPES:
        for arrays in modes:
            schema = wire_schema.envelope_json_schema(name, arrays=arrays)
            jsonschema.Draft202012Validator.check_schema(schema)
            assert "ndarray dtype=" not in json.dumps(schema)  # every array field got its layout
    for name, msg in instances.items():
        for arrays in modes:
            env = codec.decode_envelope(codec.encode(msg)).model_dump()
            env["payload"] = msg.model_dump(mode="python", by_alias=True)
            doc = json.loads(wire_schema.envelope_to_json(env, arrays=arrays))
            jsonschema.Draft202012Validator(wire_schema.envelope_json_schema(name, arrays=arrays)).validate(
                doc
            )
    lists = wire_schema.to_json_value({"d": image(2, 2).depth}, arrays="lists")["d"]
    assert lists["data"][0] == [None, None]  # NaN as null when every array is lists


def test_the_old_schemas_refs_resolve_now() -> None:
    """The embedded schema of EpisodeStarted used to point ``#/$defs/Scene`` at a ``$defs``
    nested under ``properties.payload``."""
    from shared.eventlog import envelope_schema

    for name in ("Scene", "GroundTruthScene", "ToolCallMade", "PlanComputed", "EpisodeStarted"):
        schema = json.loads(envelope_schema(name))
        refs = {r.split("/")[-1] for r in _refs(schema)}
        assert refs and refs <= set(schema.get("$defs", {})), (name, refs)
        assert "$defs" not in schema["properties"]["payload"]


def _refs(node):  # type: ignore[no-untyped-def]
    if isinstance(node, dict):
        if "$ref" in node:
            yield node["$ref"]
        for v in node.values():
            yield from _refs(v)
    elif isinstance(node, list):
        for v in node:
            yield from _refs(v)


def test_old_msgpack_recordings_still_read_replay_and_train(tmp_path: Path) -> None:
    """Files written before (envelopes as msgpack on ``msgpack`` channels) read as before."""
    path = tmp_path / "old.mcap"
    raws = [codec.encode(state(i), source="robot") for i in range(5)] + [
        codec.encode(demonstration("old"), source="robot")
    ]
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="skillweave", library="skillweave")
        w.add_metadata("skillweave.episode", {"episode_id": "old", "kind": "demonstration"})
        ids = {}
        for name in ("RobotState", "DemonstrationRecorded"):
            sid = w.register_schema(name=name, encoding="jsonschema", data=b'{"type": "object"}')
            ids[name] = w.register_channel(
                topic=K.robot_state if name == "RobotState" else K.event(name),
                message_encoding="msgpack",
                schema_id=sid,
                metadata={"type": name, "version": "1"},
            )
        for i, raw in enumerate(raws):
            name = "RobotState" if i < 5 else "DemonstrationRecorded"
            w.add_message(channel_id=ids[name], log_time=int((10 + i) * 1e9), data=raw, publish_time=0)
        w.finish()
    assert [m.raw for m in read_messages(path)] == raws
    assert summarize(path)["messages"] == 6
    (demo,) = load_demonstrations(tmp_path)
    assert demo.episode_id == "old" and demo.q is not None and demo.q.shape == (200, 7)
    published: list[bytes] = []
    replay(path, lambda _k, raw: published.append(raw), speed=1000)
    assert published == raws


def test_a_message_that_does_not_validate_is_kept_byte_for_byte(tmp_path: Path) -> None:
    """A future version (or unknown type) is not written as JSON it cannot be: it stays msgpack
    on a channel marked ``valid: false`` with no schema, and reads back unchanged."""
    env = codec.decode_envelope(codec.encode(state(1))).model_dump()
    env["version"] = 99
    raw = msgpack.packb(env, default=codec._default, use_bin_type=True)
    path = tmp_path / "f.mcap"
    with EpisodeWriter(path) as w:
        w.write_raw(K.robot_state, raw, log_time=1.0)
        w.write_message(K.robot_state, state(2), log_time=2.0)
    s = summarize(path)
    assert {(c["encoding"], c["messages"]) for c in s["channels"] if c["envelopes"]} == {
        ("msgpack", 1),
        ("json", 1),
    }
    from shared.eventlog import read_envelopes

    assert [m.raw for m in read_envelopes(path)][0] == raw


# ---------------------------------------------------------------------------------------
# An execution's file holds the execution
# ---------------------------------------------------------------------------------------


def test_an_execution_file_holds_its_plan_and_the_session_keeps_it_too(tmp_path: Path) -> None:
    """The execution's file alone holds its plan (copied in when it opens); the session file got
    the same events the moment they arrived (a recorder killed in between loses none): each
    envelope once per file, so readers that merge files by envelope id see it once."""
    rec = demo_like_run(tmp_path)
    (path,) = rec.find("exec_x1")
    types = [m.type for m in read_messages(path)]
    assert types[:4] == ["CommandReceived", "ToolCallMade", "PlanComputed", "ExecutionStarted"], types[:6]
    assert types[4] == "EpisodeStarted" and types[-1] == "EpisodeStopped"
    assert summarize(path)["episode"]["carried"] == "4"
    with open(path, "rb") as f:
        topics = [ch.topic for _s, ch, _m in make_reader(f).iter_messages()]
    assert K.foxglove("trajectory") in topics  # the plan's view too
    session = next(e for e in rec.episodes() if e.kind == "session")
    session_types = [m.type for m in read_messages(session.path)]
    for kind in ("ToolCallMade", "PlanComputed", "ExecutionStarted", "CommandReceived"):
        assert session_types.count(kind) == 1, (kind, session_types)
    # nothing lost, and in each file once; one envelope id across the two files
    for f in sorted(tmp_path.glob("*.mcap")):
        ids = [m.envelope.id for m in read_messages(f)]
        assert len(ids) == len(set(ids)), f
    plan_ids = {
        m.envelope.id for f in tmp_path.glob("*.mcap") for m in read_messages(f) if m.type == "PlanComputed"
    }
    assert len(plan_ids) == 1
    # a reader merging the directory sees each event once, in order
    merged = [m.type for m in read_merged(tmp_path)]
    assert merged.count("ExecutionStarted") == 1 and merged.count("PlanComputed") == 1, merged
    assert merged.count("CommandReceived") == 1


def test_a_plan_that_no_execution_follows_goes_to_the_session(tmp_path: Path) -> None:
    """A dry run (no execution), an execution without an episode, or a demonstration starting
    next: the plan is in the session file from the moment it arrives, and in no episode."""
    rec = Recorder(tmp_path, carry_window=2.0)
    feed(rec, K.event("ToolCallMade"), ToolCallMade(call=ToolCall(name="dry")), 10.0)
    feed(rec, K.event("PlanComputed"), plan(), 10.1)
    feed(rec, K.robot_state, state(0), 11.0)
    assert rec.session is not None and rec.session.count == 3  # written at once, not held back
    feed(rec, K.robot_state, state(1), 12.2)  # the window passed
    assert rec.session.count == 4
    feed(rec, K.event("PlanComputed"), plan(), 13.0)
    feed(
        rec,
        K.event("ExecutionStarted"),
        ExecutionStarted(execution_id="other", duration=1.0, n_points=5),
        13.1,
    )
    feed(rec, K.event("EpisodeStarted"), EpisodeStarted(episode_id="demo", kind="demonstration"), 13.2)
    feed(rec, K.event("EpisodeStopped"), EpisodeStopped(episode_id="demo", outcome="completed"), 13.3)
    rec.close()
    (demo_file,) = rec.find("demo")
    assert [m.type for m in read_messages(demo_file)] == ["EpisodeStarted", "EpisodeStopped"]
    session = next(e for e in rec.episodes() if e.kind == "session")
    assert [m.type for m in read_messages(session.path)] == [
        "ToolCallMade",
        "PlanComputed",
        "RobotState",
        "RobotState",
        "PlanComputed",
        "ExecutionStarted",
    ]


# ---------------------------------------------------------------------------------------
# Foxglove-ready
# ---------------------------------------------------------------------------------------


def _views(path: Path) -> dict[str, list[dict]]:  # type: ignore[type-arg]
    views: dict[str, list[dict]] = {}  # type: ignore[type-arg]
    with open(path, "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages():
            if ch.metadata.get("view") == "foxglove" and schema is not None:
                views.setdefault(ch.topic, []).append(decode_view(schema.name, msg.data))
    return views


def test_camera_calibration_mesh_entities_and_box_fallback(tmp_path: Path) -> None:
    path = tmp_path / "v.mcap"
    img = image(48, 64)
    with EpisodeWriter(path) as w:
        w.write_message(K.perception_image, img, log_time=1.0)
        w.write_message(K.perception_scene, Scene(stamp=1.0, objects=objects()), log_time=1.1)
    views = _views(path)
    (cal,) = views[K.foxglove("camera/calibration")]
    assert cal["frame_id"] == "camera" and (cal["width"], cal["height"]) == (64, 48)
    assert cal["K"] == [600.0, 0, 320, 0, 610.0, 240, 0, 0, 1]
    assert cal["P"] == [600.0, 0, 320, 0, 0, 610.0, 240, 0, 0, 0, 1, 0]
    (update,) = views[K.foxglove("objects")]
    box, thing = update["entities"]
    from shared.objects import get

    mesh = box["triangles"][0]
    pts = np.array([[p.get("x", 0.0), p.get("y", 0.0), p.get("z", 0.0)] for p in mesh["points"]])
    size = np.ptp(pts, axis=0)
    np.testing.assert_allclose(
        np.sort(size), np.sort(get("cracker_box").size), rtol=0.1
    )  # the scan, decimated
    assert abs(pts[:, 2].min()) < 0.01  # object frame: origin at the bottom face
    assert 300 <= len(mesh["indices"]) // 3 <= 1500 and max(mesh["indices"]) < len(pts)
    cube = thing["cubes"][0]  # no mesh for an unknown class: its box, standing on the frame origin
    assert cube["pose"]["position"]["z"] == pytest.approx(0.1) and "triangles" not in thing


def test_view_times_never_go_back_per_channel(tmp_path: Path) -> None:
    """The tf channel gathers views of the robot's states and of scenes created earlier by
    another process: publish times used to interleave backwards (rerun's ``mcap check``)."""
    rec = Recorder(tmp_path)
    now = time.time()
    for i in range(40):
        feed(rec, K.robot_state, state(i), now + 0.01 * i)
        if i % 10 == 5:  # a scene created 80 ms before it arrives
            env = codec.decode_envelope(codec.encode(Scene(stamp=0.0, objects=objects()))).model_dump()
            env["created"] = now + 0.01 * i - 0.08
            raw = msgpack.packb(env, default=codec._default, use_bin_type=True)
            rec.record(K.perception_scene, raw, log_time=now + 0.01 * i)
    rec.close()
    (path,) = tmp_path.glob("*.mcap")
    assert monotonic_violations(path) == {}
    assert validate_file(path).errors == []


def test_a_merged_read_leaves_out_an_unreadable_file_only_when_asked(tmp_path: Path) -> None:
    """``read_merged(skipped=...)`` lists a corrupt file and still returns the others' events
    (what retrain needs); without ``skipped`` the error is raised, not silently swallowed."""
    demo_like_run(tmp_path)
    whole = read_merged(tmp_path)
    (tmp_path / "zz_corrupt.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)
    skipped: list[tuple[str, str]] = []
    kept = read_merged(tmp_path, skipped=skipped)
    assert [m.envelope.id for m in kept] == [m.envelope.id for m in whole]
    assert [p for p, _ in skipped] == [str(tmp_path / "zz_corrupt.mcap")]
    assert "cannot be read" in skipped[0][1]
    with pytest.raises(Exception):  # noqa: B017, PT011 - mcap raises its own types
        read_merged(tmp_path)
