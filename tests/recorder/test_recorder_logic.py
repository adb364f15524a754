"""Episode routing, schemas, Foxglove views, queryables, replay timing and demonstration loading."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2
from mcap.reader import make_reader

from services.recorder.recorder import Recorder
from services.recorder.replay import remap_key, replay
from services.recorder.service import RecorderService
from shared import codec
from shared.bus import Bus, RemoteError
from shared.eventlog import EpisodeWriter, decode_view, load_demonstrations, read_envelopes, summarize
from shared.keys import Keys
from shared.messages import (
    CameraImage,
    DemonstrationRecorded,
    Empty,
    EpisodeListReply,
    EpisodeStarted,
    EpisodeStopped,
    ErrorEvent,
    NamedFrame,
    ReadEpisodeReply,
    ReadEpisodeRequest,
    RobotState,
    Scene,
    SceneObject,
)

K = Keys("arm0")


def state(i: int, x: float = 0.5) -> RobotState:
    return RobotState(
        t_sim=float(i),
        q=np.zeros(7),
        dq=np.zeros(7),
        tau=np.zeros(7),
        ee_pose=np.array([x, 0.1, 0.4, 0.0, 0.0, 0.0, 1.0]),
        gripper=1.0,
        mode="idle",
    )


def feed(rec: Recorder, key: str, msg, t: float) -> None:  # type: ignore[no-untyped-def]
    rec.record(key, codec.encode(msg, source="test"), log_time=t)


def demo(episode_id: str, task: str = "grasp_and_place", n: int = 20) -> DemonstrationRecorded:
    t = np.linspace(0, 2, n)
    pose = np.tile([0.5, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0], (n, 1))
    pose[:, 0] += t * 0.1
    return DemonstrationRecorded(
        episode_id=episode_id,
        task=task,
        t=t,
        pose=pose,
        gripper=np.ones(n),
        frames=[NamedFrame(name="box", pose=np.array([0.6, 0, 0, 0, 0, 0, 1.0]))],
    )


def test_episodes_are_bounded_by_start_and_stop_events(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    t = 1000.0
    feed(rec, K.robot_state, state(0), t)  # before any episode -> session file
    feed(
        rec,
        K.event("EpisodeStarted"),
        EpisodeStarted(episode_id="a", kind="demonstration", task="pour"),
        t + 1,
    )
    for i in range(1, 6):
        feed(rec, K.robot_state, state(i), t + 1 + i * 0.01)
    feed(rec, K.event("EpisodeStopped"), EpisodeStopped(episode_id="a", outcome="completed"), t + 2)
    feed(rec, K.robot_state, state(6), t + 3)  # between episodes -> session file
    feed(rec, K.event("EpisodeStarted"), EpisodeStarted(episode_id="b", kind="execution"), t + 4)
    feed(rec, K.robot_state, state(7), t + 4.5)
    feed(
        rec, K.event("EpisodeStarted"), EpisodeStarted(episode_id="c", kind="execution"), t + 5
    )  # b interrupted
    feed(
        rec, K.event("EpisodeStopped"), EpisodeStopped(episode_id="zzz", outcome="failed"), t + 5.5
    )  # unknown id
    rec.close()

    infos = {e.episode_id: e for e in rec.episodes()}
    assert set(infos) == {"a", "b", "c", next(i for i in infos if i.startswith("session_"))}
    a = summarize(infos["a"].path)
    assert a["complete"] and a["episode"]["kind"] == "demonstration" and a["episode"]["task"] == "pour"
    assert a["end"]["outcome"] == "completed"
    assert [m.type for m in read_envelopes(infos["a"].path)] == ["EpisodeStarted"] + ["RobotState"] * 5 + [
        "EpisodeStopped"
    ]
    assert summarize(infos["b"].path)["end"]["outcome"] == "interrupted"
    c_types = [m.type for m in read_envelopes(infos["c"].path)]
    assert c_types == [
        "EpisodeStarted",
        "EpisodeStopped",
    ]  # the stray stop of "zzz" went with the open episode
    session = next(e for e in infos.values() if e.kind == "session")
    assert [m.message.t_sim for m in read_envelopes(session.path)] == [0.0, 6.0]  # type: ignore[attr-defined]


def test_every_channel_has_a_schema_and_foxglove_views_carry_the_poses(tmp_path: Path) -> None:
    path = tmp_path / "e.mcap"
    scene = Scene(
        stamp=1.0,
        objects=[
            SceneObject(
                name="cracker_box",
                object_class="cracker_box",
                pose=np.array([0.6, -0.1, 0.1, 0, 0, 0.3826834, 0.9238795]),
                size=np.array([0.07, 0.16, 0.21]),
                confidence=0.9,
            )
        ],
    )
    with EpisodeWriter(path, episode={"episode_id": "e", "kind": "demonstration"}) as w:
        for i in range(50):
            w.write_message(K.robot_state, state(i, x=0.5 + i * 1e-3), log_time=100.0 + i * 0.001)  # 1 kHz
        w.write_message(K.perception_scene, scene, log_time=100.2)
        w.write_message(K.event("DemonstrationRecorded"), demo("e"), log_time=100.3)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            assert schema.data
            if ch.message_encoding == "json":  # envelopes: JSON schema of envelope + model
                assert schema.encoding == "jsonschema" and json.loads(schema.data)["title"] == schema.name
            else:  # Foxglove views: protobuf with a FileDescriptorSet
                assert (ch.message_encoding, schema.encoding) == ("protobuf", "protobuf")
                fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                assert any(schema.name.split(".")[1] == m.name for fd in fds.file for m in fd.message_type)
        by_topic = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert by_topic["sw/arm0/foxglove/ee_pose"] == "foxglove.PoseInFrame"
        assert by_topic["sw/arm0/foxglove/tf"] == "foxglove.FrameTransforms"
        assert by_topic["sw/arm0/foxglove/objects"] == "foxglove.SceneUpdate"
        assert by_topic["sw/arm0/foxglove/demonstration"] == "foxglove.PosesInFrame"
        views: dict[str, list[dict]] = {}
        for schema_rec, ch, msg in reader.iter_messages():
            if ch.message_encoding == "protobuf":
                assert schema_rec is not None
                views.setdefault(ch.topic, []).append(decode_view(schema_rec.name, msg.data))
    ee = views["sw/arm0/foxglove/ee_pose"]
    assert len(ee) == 5  # 1 kHz thinned to 100 Hz for the views (the 50 envelopes are all kept)
    assert ee[0]["pose"]["position"] == {"x": 0.5, "y": 0.1, "z": 0.4} and ee[0]["frame_id"] == "base"
    assert ee[0]["timestamp"] == "1970-01-01T00:01:40Z" and ee[1]["timestamp"] == "1970-01-01T00:01:40.010Z"
    obj_tf = [
        t
        for v in views["sw/arm0/foxglove/tf"]
        for t in v["transforms"]
        if t["child_frame_id"] == "cracker_box"
    ]
    assert len(obj_tf) == 1 and obj_tf[0]["rotation"]["z"] == pytest.approx(0.3826834)
    entity = views["sw/arm0/foxglove/objects"][0]["entities"][0]
    assert entity["texts"][0]["text"] == "cracker_box"
    mesh = entity["triangles"][0]  # the catalogue's scan, decimated, posed like the object
    assert 200 <= len(mesh["indices"]) // 3 <= 1500 and "cubes" not in entity
    assert mesh["pose"]["orientation"]["z"] == pytest.approx(0.3826834)
    assert len(views["sw/arm0/foxglove/demonstration"][0]["poses"]) == 20
    assert sum(1 for m in read_envelopes(path) if m.type == "RobotState") == 50


def test_reader_yields_log_time_order_even_for_a_torn_file(tmp_path: Path) -> None:
    path = tmp_path / "torn.mcap"
    w = EpisodeWriter(path, flush_period=0.01)
    for i, t in enumerate([5.0, 1.0, 3.0, 2.0, 4.0]):
        w.write_message(K.robot_state, state(i), log_time=t)
        w.flush()
    w._file.close()  # simulate a crash: no summary, no footer  # noqa: SLF001
    assert [m.log_time for m in read_envelopes(path)] == [1.0, 2.0, 3.0, 4.0, 5.0]


def test_load_demonstrations_from_files_and_directories(tmp_path: Path) -> None:
    with EpisodeWriter(tmp_path / "a" / "one.mcap") as w:
        w.write_message(K.event("DemonstrationRecorded"), demo("d1"), log_time=10.0)
        w.write_message(K.robot_state, state(0), log_time=11.0)
        w.write_message(K.event("DemonstrationRecorded"), demo("d3", task="pour"), log_time=30.0)
    torn = EpisodeWriter(tmp_path / "b" / "two.mcap")
    torn.write_message(K.event("DemonstrationRecorded"), demo("d2"), log_time=20.0)
    torn.flush()
    torn._file.close()  # noqa: SLF001 - crashed writer
    demos = load_demonstrations(tmp_path)
    assert [d.episode_id for d in demos] == ["d1", "d2", "d3"]
    assert [
        d.episode_id for d in load_demonstrations([tmp_path / "a", tmp_path / "b"], task="grasp_and_place")
    ] == ["d1", "d2"]
    np.testing.assert_allclose(demos[0].pose, demo("d1").pose)
    with pytest.raises(FileNotFoundError):
        load_demonstrations(tmp_path / "missing")


def test_repair_rejects_what_is_not_mcap(tmp_path: Path) -> None:
    from shared.eventlog import repair

    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    with pytest.raises(ValueError, match="not an MCAP file"):
        repair(junk, tmp_path / "out.mcap")
    with pytest.raises(FileNotFoundError):
        repair(tmp_path / "nope.mcap", tmp_path / "out.mcap")


def test_replay_keeps_the_original_timing_with_absolute_deadlines(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    with EpisodeWriter(path) as w:
        for i in range(40):
            w.write_message(K.robot_state, state(i), log_time=50.0 + 0.02 * i)  # 20 ms apart, 0.78 s
    now = [100.0]  # a simulated clock: deterministic whatever the machine's load

    def wait(seconds: float) -> bool:
        now[0] += seconds
        return False

    got: list[tuple[float, str, float]] = []

    def publish(key: str, raw: bytes) -> None:
        got.append((now[0], key, codec.decode(raw).t_sim))  # type: ignore[attr-defined]
        now[0] += 0.005  # each publish costs 5 ms: relative sleeps would drift 39 x 5 ms = 195 ms

    stats = replay(path, publish, speed=2.0, robot_id="other", clock=lambda: now[0], wait=wait)
    assert stats.published == 40 and not stats.stopped and stats.max_lateness == 0.0
    assert [g[2] for g in got] == [float(i) for i in range(40)]
    assert all(g[1] == "sw/other/robot/state" for g in got)
    np.testing.assert_allclose(
        [g[0] - got[0][0] for g in got], 0.01 * np.arange(40), atol=1e-9
    )  # on deadline

    # slower than the recording allows (30 ms per publish at 10 ms spacing): late messages go at once
    got.clear()

    def slow_publish(key: str, raw: bytes) -> None:
        got.append((now[0], key, 0.0))
        now[0] += 0.03

    stats = replay(path, slow_publish, speed=2.0, clock=lambda: now[0], wait=wait)
    assert stats.published == 40 and stats.max_lateness == pytest.approx(39 * 0.02, abs=1e-6)
    assert np.allclose(np.diff([g[0] for g in got]), 0.03)

    # real time: a stop event ends it early
    stop_event = threading.Event()
    threading.Timer(0.2, stop_event.set).start()
    stats = replay(path, lambda _k, _r: None, speed=1.0, stop=stop_event)
    assert stats.stopped and 3 <= stats.published <= 25


def test_remap_key() -> None:
    assert remap_key("sw/arm0/robot/state", "arm7") == "sw/arm7/robot/state"
    assert remap_key("sw/arm0/robot/state", None) == "sw/arm0/robot/state"


def test_recorder_queryables_list_and_read_episodes(tmp_path: Path, robot_id: str) -> None:
    with (
        Bus("recorder", robot_id, status_period=None) as rbus,
        Bus("cli", robot_id, status_period=None) as bus,
    ):
        service = RecorderService(rbus, tmp_path)
        assert bus.wait_matching(bus.keys.robot_state, 5)
        bus.emit(EpisodeStarted(episode_id="q1", kind="execution", skill="pour"))
        for i in range(30):
            bus.publish(bus.keys.robot_state, state(i))
        bus.emit(EpisodeStopped(episode_id="q1", outcome="completed"))
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            episodes = bus.get(bus.keys.recorder_episodes, Empty(), EpisodeListReply, timeout=5).episodes
            if any(e.episode_id == "q1" and e.complete for e in episodes):
                break
            time.sleep(0.1)
        info = next(e for e in episodes if e.episode_id == "q1")
        assert info.messages == 32 and info.kind == "execution"
        reply = bus.get(
            bus.keys.recorder_read,
            ReadEpisodeRequest(episode_id="q1", types=["RobotState"], limit=10),
            ReadEpisodeReply,
            timeout=10,
        )
        assert reply.truncated and len(reply.messages) == 10
        assert [m["payload"]["t_sim"] for m in reply.messages] == [float(i) for i in range(10)]
        assert reply.messages[0]["key"] == f"sw/{robot_id}/robot/state"
        np.testing.assert_array_equal(reply.messages[0]["payload"]["q"], np.zeros(7))
        with pytest.raises(RemoteError, match="no recording of episode"):
            bus.get(
                bus.keys.recorder_read, ReadEpisodeRequest(episode_id="nope"), ReadEpisodeReply, timeout=5
            )
        service.close()


def test_rerun_decodes_the_foxglove_views_into_poses_and_transforms(tmp_path: Path) -> None:
    """`rerun mcap convert` turns the views into rerun archetypes, not raw bytes."""
    import shutil
    import subprocess
    import sys

    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    path, rrd = tmp_path / "v.mcap", tmp_path / "v.rrd"
    with EpisodeWriter(path) as w:
        for i in range(20):
            w.write_message(K.robot_state, state(i), log_time=10.0 + 0.01 * i)
        w.write_message(K.event("DemonstrationRecorded"), demo("v"), log_time=10.5)
        rgb = np.random.default_rng(0).integers(0, 255, size=(48, 64, 3), dtype=np.uint8)
        w.write_message(
            K.perception_image,
            CameraImage(
                stamp=10.6,
                rgb=rgb,
                depth=np.ones((48, 64), np.float32),
                intrinsics=np.eye(3),
                camera_pose=np.array([0, 0, 1, 1, 0, 0, 0.0]),
            ),
            log_time=10.6,
        )
        w.write_message(
            K.event("ErrorEvent"),
            ErrorEvent(source="robot", key="k", kind="decode", error="garbage"),
            log_time=10.7,
        )
    subprocess.run(
        [rerun, "mcap", "convert", str(path), "-o", str(rrd)], check=True, capture_output=True, timeout=60
    )
    printed = subprocess.run(
        [rerun, "rrd", "print", str(rrd)], check=True, capture_output=True, text=True, timeout=60
    ).stdout
    columns = {
        ln.split(" - ")[1]: ln.split("data columns: ")[1]
        for ln in printed.splitlines()
        if " - data columns: " in ln and "McapChannel" not in ln
    }
    assert "Transform3D:translation" in columns["/sw/arm0/foxglove/tf"]
    assert "InstancePoses3D:translations" in columns["/sw/arm0/foxglove/ee_pose"]
    assert "InstancePoses3D:translations" in columns["/sw/arm0/foxglove/demonstration"]
    assert "Image:buffer" in columns["/sw/arm0/foxglove/camera/rgb"]
    assert "Image:buffer" in columns["/sw/arm0/foxglove/camera/depth"]
    assert "Pinhole:image_from_camera" in columns["/sw/arm0/foxglove/camera/calibration"]  # the frustum
    assert "TextLog:text" in columns["/sw/arm0/foxglove/log"]


def test_a_recorder_restarted_mid_episode_resumes_it_from_the_robot_state(tmp_path: Path) -> None:
    first = Recorder(tmp_path)
    feed(first, K.event("EpisodeStarted"), EpisodeStarted(episode_id="r1", kind="demonstration"), 10.0)
    for i in range(5):
        feed(first, K.robot_state, state(i).model_copy(update={"episode_id": "r1"}), 10.1 + 0.01 * i)
    first.flush()  # ... and then the recorder process dies (its writer never closes the file)

    second = Recorder(tmp_path)  # restarted: never saw EpisodeStarted r1
    for i in range(5, 10):
        feed(second, K.robot_state, state(i).model_copy(update={"episode_id": "r1"}), 10.1 + 0.01 * i)
    feed(second, K.event("EpisodeStopped"), EpisodeStopped(episode_id="r1", outcome="completed"), 11.0)
    feed(
        second, K.robot_state, state(10).model_copy(update={"episode_id": "r1"}), 11.1
    )  # stale id after stop
    second.close()

    files = second.find("r1")
    assert len(files) == 2 and "_resumed_r1" in files[1].name
    assert summarize(files[1])["end"]["outcome"] == "completed"
    reply = second.read(ReadEpisodeRequest(episode_id="r1", types=["RobotState"]))
    assert [m["payload"]["t_sim"] for m in reply.messages] == [float(i) for i in range(10)]  # merged, ordered
    session = next(e for e in second.episodes() if e.kind == "session")
    assert [m.message.t_sim for m in read_envelopes(session.path)] == [10.0]  # type: ignore[attr-defined]


def test_a_writer_left_open_is_finished_when_its_process_exits(tmp_path: Path) -> None:
    import subprocess
    import sys

    path = tmp_path / "left_open.mcap"
    code = (
        "from shared.eventlog import EpisodeWriter\n"
        "from shared.messages import Empty\n"
        f"w = EpisodeWriter({str(path)!r}, episode={{'episode_id': 'x', 'kind': 'demonstration'}})\n"
        "w.write_message('sw/arm0/cli/ping', Empty())\n"  # no close(): the process just ends
    )
    subprocess.run(
        [sys.executable, "-c", code], check=True, timeout=60, cwd=Path(__file__).resolve().parents[2]
    )
    s = summarize(path)
    assert s["complete"] and s["messages"] == 1 and s["end"]["outcome"] == "interrupted"


def test_a_state_naming_an_episode_just_before_its_start_resumes_nothing(tmp_path: Path) -> None:
    """The robot may publish a state naming a new execution's episode a moment before its
    ``EpisodeStarted`` is out: that must not open a spurious resumed file (nor stop anything)."""
    rec = Recorder(tmp_path)
    feed(rec, K.robot_state, state(0).model_copy(update={"episode_id": "e1"}), 10.00)
    feed(rec, K.robot_state, state(1).model_copy(update={"episode_id": "e1"}), 10.01)
    feed(rec, K.event("EpisodeStarted"), EpisodeStarted(episode_id="e1", kind="execution"), 10.02)
    for i in range(2, 40):  # 0.38 s of states: longer than the resume window
        feed(rec, K.robot_state, state(i).model_copy(update={"episode_id": "e1"}), 10.02 + 0.01 * i)
    feed(rec, K.event("EpisodeStopped"), EpisodeStopped(episode_id="e1", outcome="completed"), 10.5)
    rec.close()
    files = rec.find("e1")
    assert len(files) == 1 and "_execution_e1" in files[0].name, files
    types = [m.type for m in read_envelopes(files[0])]
    assert types == ["EpisodeStarted"] + ["RobotState"] * 38 + ["EpisodeStopped"]
    session = next(e for e in rec.episodes() if e.kind == "session")
    assert [m.message.t_sim for m in read_envelopes(session.path)] == [0.0, 1.0]  # type: ignore[attr-defined]


def test_a_restarted_recorder_resumes_after_the_window_with_every_state_held_back(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    for i in range(50):  # a running execution; this recorder never saw it start
        s = state(i).model_copy(update={"episode_id": "e2", "execution_id": "x2", "mode": "execute"})
        feed(rec, K.robot_state, s, 20.0 + 0.01 * i)
    assert rec.episode_id == "e2"  # resumed once 0.3 s of states named it
    rec.close()
    (path,) = rec.find("e2")
    summary = summarize(path)
    assert summary["episode"]["kind"] == "execution" and summary["episode"]["execution_id"] == "x2"
    assert [m.message.t_sim for m in read_envelopes(path)] == [float(i) for i in range(50)]  # type: ignore[attr-defined]
