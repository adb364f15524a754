"""Faults the recorder must survive (issue 11): a producer that dies mid-episode, a recorder
restarted mid-execution, and messages that break while being recorded.

The first two run real processes (the ``skillweave recorder`` CLI and
``tests/recorder/robot_peer.py``, a robot-like producer) on real Zenoh, and print what the
fault lost in seconds of state.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
from mcap.reader import make_reader

from services.recorder.recorder import RECORDER_SOURCE
from services.recorder.service import RecorderService
from shared import codec
from shared.bus import Bus
from shared.eventlog import read_envelopes, summarize
from shared.messages import (
    Empty,
    EpisodeInfo,
    EpisodeListReply,
    EpisodeStarted,
    EpisodeStopped,
    ReadEpisodeReply,
    ReadEpisodeRequest,
    RobotState,
)
from tests.shared.procs import REPO, spawn_cli, stop, wait_line

PEER = Path(__file__).with_name("robot_peer.py")


def state(t: float, episode_id: str | None = None) -> RobotState:
    return RobotState(
        t_sim=t,
        q=np.zeros(7),
        dq=np.zeros(7),
        tau=np.zeros(7),
        ee_pose=np.array([0.5, 0.0, 0.4, 0.0, 0.0, 0.0, 1.0]),
        gripper=1.0,
        mode="idle",
        episode_id=episode_id,
    )


def start_recorder(robot_id: str, directory: Path) -> subprocess.Popen[str]:
    proc = spawn_cli("--robot-id", robot_id, "recorder", "--dir", str(directory))
    wait_line(proc, "recorder: recording", timeout=60)
    return proc


def start_robot_peer(robot_id: str, episode_id: str, rate: float, sent_log: Path | None = None):  # type: ignore[no-untyped-def]
    args = [sys.executable, str(PEER), robot_id, episode_id, str(rate)]
    if sent_log is not None:
        args.append(str(sent_log))
    proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO)
    wait_line(proc, "streaming", timeout=60)
    return proc


def wait_episode(bus: Bus, episode_id: str, timeout: float, *, complete: bool = True) -> EpisodeInfo | None:
    """The recorder's listing of the episode once it is (complete and) there, else None."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            reply = bus.get(bus.keys.recorder_episodes, Empty(), EpisodeListReply, timeout=5)
        except Exception:  # noqa: BLE001 - a recorder starting up: ask again
            time.sleep(0.2)
            continue
        found = [e for e in reply.episodes if e.episode_id == episode_id and (e.complete or not complete)]
        if found:
            return found[-1]
        time.sleep(0.1)
    return None


# -------------------------------------------------------------------------------------------
# a producer killed mid-episode
# -------------------------------------------------------------------------------------------


def test_a_robot_killed_mid_execution_has_its_episode_closed_as_interrupted(
    tmp_path: Path, robot_id: str
) -> None:
    episode = "exec_crash1"
    peer = None
    # the test's session opens first, so it holds the well-known port (as the router does in
    # `skillweave up`): killing a process then never takes the mesh's hub down with it
    with Bus("cli", robot_id, status_period=None) as bus:
        recorder = start_recorder(robot_id, tmp_path)
        try:
            assert bus.wait_alive("recorder", 20)
            peer = start_robot_peer(robot_id, episode, rate=200)
            assert wait_episode(bus, episode, 20, complete=False) is not None
            time.sleep(2.0)
            peer.send_signal(signal.SIGKILL)  # the robot crashes: no ExecutionAborted, no EpisodeStopped
            t_kill = time.time()
            peer.wait(timeout=10)
            info = wait_episode(bus, episode, 20)
            t_closed = time.time()
            assert info is not None, "the recorder never closed the dead producer's episode"
            for i in range(5):  # what comes after the crash is not part of the dead episode
                bus.publish(bus.keys.robot_state, state(10_000.0 + i))
            time.sleep(1.0)
        finally:
            if peer is not None and peer.poll() is None:
                peer.kill()
            assert stop(recorder) == 0
    close_latency = t_closed - t_kill
    path = Path(info.path)
    s = summarize(path)
    assert s["complete"], s["error"]
    assert s["end"]["outcome"] == "interrupted" and s["end"]["closed_by"] == RECORDER_SOURCE
    with open(path, "rb") as f:  # a valid, indexed, closed MCAP for the reference reader
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    logged = list(read_envelopes(path))
    assert logged[0].type == "EpisodeStarted" and logged[0].envelope.source == "robot"
    last = logged[-1]
    assert last.type == "EpisodeStopped" and last.envelope.source == RECORDER_SOURCE
    stopped = last.message
    assert isinstance(stopped, EpisodeStopped)
    assert stopped.episode_id == episode and stopped.outcome == "interrupted" and "robot" in stopped.reason
    t_sims = [m.message.t_sim for m in logged if m.type == "RobotState"]  # type: ignore[attr-defined]
    assert len(t_sims) > 200  # 2 s at 200 Hz, loosely
    assert 10_000.0 not in t_sims, "a state sent after the crash went into the dead episode"
    lost = t_kill - max(t_sims)
    sessions = [p for p in tmp_path.glob("*_session*.mcap")]
    after = [
        m.message.t_sim  # type: ignore[attr-defined]
        for p in sessions
        for m in read_envelopes(p, types=["RobotState"])
    ]
    assert [t for t in after if t >= 10_000.0] == [10_000.0 + i for i in range(5)]
    print(f"episode closed {close_latency:.2f} s after the kill; {lost:.3f} s of state lost before it")
    assert close_latency < 10.0  # measured ~0.1-0.5 s; generous for a loaded CI box
    assert lost < 1.0


def test_an_episode_is_closed_when_its_producer_goes_and_not_when_another_service_does(
    tmp_path: Path, robot_id: str
) -> None:
    with Bus("recorder", robot_id, status_period=None) as rbus:
        service = RecorderService(rbus, tmp_path)
        try:
            robot = Bus("robot", robot_id, status_period=None)
            other = Bus("perception", robot_id, status_period=None)
            assert robot.wait_matching(robot.keys.robot_state, 10)
            robot.emit(EpisodeStarted(episode_id="ep1", kind="execution"))
            for i in range(20):
                robot.publish(robot.keys.robot_state, state(float(i), "ep1"))
            other.close()  # perception goes: not the producer, the episode stays open
            time.sleep(1.5)
            assert service.recorder.episode_id == "ep1" and not service.interrupted
            robot.close()  # the producer goes
            deadline = time.monotonic() + 10
            while service.recorder.episode is not None and time.monotonic() < deadline:
                time.sleep(0.05)
            assert service.recorder.episode is None, "the producer's episode stayed open"
            assert [(e, p) for e, p, _ in service.interrupted] == [("ep1", "robot")]
            # a late state naming the closed episode goes to the session file, never resumes it
            service.recorder.record(
                rbus.keys.robot_state, codec.encode(state(99.0, "ep1"), source="robot"), log_time=time.time()
            )
            assert service.recorder.episode is None
        finally:
            service.close()
    files = {e.episode_id: e for e in service.recorder.episodes()}
    s = summarize(files["ep1"].path)
    assert s["complete"] and s["end"]["outcome"] == "interrupted"
    types = [m.type for m in read_envelopes(files["ep1"].path)]
    assert types == ["EpisodeStarted"] + ["RobotState"] * 20 + ["EpisodeStopped"]


# -------------------------------------------------------------------------------------------
# a recorder restarted mid-execution
# -------------------------------------------------------------------------------------------


def test_a_recorder_restarted_mid_execution_resumes_the_episode_and_read_merges(
    tmp_path: Path, robot_id: str
) -> None:
    episode = "exec_resume1"
    rate = 200.0
    sent_log = tmp_path / "sent.json"
    rec_dir = tmp_path / "rec"
    second = None
    peer = None
    with Bus("cli", robot_id, status_period=None) as bus:  # first: it holds the well-known port
        first = start_recorder(robot_id, rec_dir)
        try:
            assert bus.wait_alive("recorder", 20)
            peer = start_robot_peer(robot_id, episode, rate, sent_log)
            assert wait_episode(bus, episode, 20, complete=False) is not None
            time.sleep(1.5)
            first.send_signal(signal.SIGKILL)  # the recorder crashes mid-execution
            t_kill = time.time()
            first.wait(timeout=10)
            second = start_recorder(robot_id, rec_dir)
            t_back = time.time()
            assert bus.wait_alive("recorder", 20)
            time.sleep(1.5)
            assert peer.stdin is not None
            peer.stdin.write("stop\n")
            peer.stdin.flush()
            wait_line(peer, "stopped after", timeout=30)
            deadline = time.monotonic() + 20
            reply = None
            while time.monotonic() < deadline:
                reply = bus.get(
                    bus.keys.recorder_read,
                    ReadEpisodeRequest(episode_id=episode, limit=100_000),
                    ReadEpisodeReply,
                    timeout=10,
                )
                if reply.messages and reply.messages[-1]["type"] == "EpisodeStopped":
                    break
                time.sleep(0.2)
            assert reply is not None
        finally:
            if peer is not None and peer.poll() is None:
                peer.kill()
            if first.poll() is None:
                first.kill()
            if second is not None:
                assert stop(second) == 0
    sent: list[float] = json.loads(sent_log.read_text())
    files = sorted(p for p in rec_dir.glob("*.mcap") if episode in p.name)
    assert len(files) == 2 and "_resumed_" in files[1].name, files
    assert summarize(files[0])["complete"] is False  # the killed recorder's file: torn, still read
    resumed = summarize(files[1])
    assert resumed["complete"] and resumed["end"]["outcome"] == "completed"
    assert resumed["episode"]["kind"] == "execution" and resumed["episode"]["resumed"] == "true"
    assert resumed["episode"]["execution_id"] == "resume1"

    types = [m["type"] for m in reply.messages]
    assert types[0] == "EpisodeStarted" and types[-1] == "EpisodeStopped"
    t_sims = [m["payload"]["t_sim"] for m in reply.messages if m["type"] == "RobotState"]
    assert t_sims == sorted(t_sims) and len(set(t_sims)) == len(t_sims)  # merged in order, no duplicate
    assert set(t_sims) <= set(sent)
    got = set(t_sims)
    # before the crash everything but the last flush period is on disk; after the restart all of it
    assert all(t in got for t in sent if t < t_kill - 1.0)
    assert all(t in got for t in sent if t > t_back + 0.5)
    missing = [t for t in sent if t not in got]
    lost = (max(missing) - min(missing) + 1 / rate) if missing else 0.0
    print(
        f"recorder down {t_back - t_kill:.2f} s (restart); {len(missing)} of {len(sent)} states "
        f"({lost:.2f} s) not recorded; {len(t_sims)} merged from 2 files"
    )
    assert lost < (t_back - t_kill) + 1.5


# -------------------------------------------------------------------------------------------
# messages that break while being recorded
# -------------------------------------------------------------------------------------------


def _raw_envelope(type_name: str, payload: Any) -> bytes:
    return bytes(
        msgpack.packb(
            {
                "type": type_name,
                "version": 1,
                "id": "x" * 8,
                "created": time.time(),
                "source": "attacker",
                "payload": payload,
            },
            use_bin_type=True,
        )
    )


def test_garbage_and_a_failing_message_never_stop_the_recorder(tmp_path: Path, robot_id: str) -> None:
    garbage = [
        b"",
        b"\xff" * 10,
        b"\x81\xa4type",  # truncated msgpack
        _raw_envelope(
            "CameraImage",
            {
                "stamp": 0.0,
                "rgb": [[[-1, 0, 0]]],
                "intrinsics": [[0] * 3] * 3,
                "camera_pose": [0, 0, 0, 0, 0, 0, 1],
            },
        ),  # uint8 list holding -1
        _raw_envelope("RobotState", {"t_sim": "nan", "q": [2**63] * 7}),  # wrong types and ranges
        _raw_envelope("NoSuchType", {"a": [[[[[[[[[[[]]]]]]]]]]]}),
    ]
    with (
        Bus("recorder", robot_id, status_period=None) as rbus,
        Bus("cli", robot_id, status_period=None) as bus,
    ):
        service = RecorderService(rbus, tmp_path)
        try:
            real_record = service.recorder.record
            poisoned: list[float] = []
            recorded: list[float] = []

            def record(key: str, raw: bytes, **kw: Any) -> None:  # the recorder itself fails once
                msg = kw.get("message")
                if isinstance(msg, RobotState) and msg.t_sim == 5.0 and not poisoned:
                    poisoned.append(msg.t_sim)
                    raise RuntimeError("disk on fire")
                real_record(key, raw, **kw)
                if isinstance(msg, RobotState):
                    recorded.append(msg.t_sim)

            service.recorder.record = record  # type: ignore[method-assign]
            assert bus.wait_matching(bus.keys.robot_state, 10)
            for i in range(10):
                for g in garbage:
                    bus.publish_raw(bus.keys.robot_state, g)
                bus.publish(bus.keys.robot_state, state(float(i)))
            deadline = time.monotonic() + 15
            while time.monotonic() < deadline:
                if 9.0 in recorded and service.subscription.invalid >= 10 * len(garbage):
                    break
                time.sleep(0.05)
            assert service.subscription._thread.is_alive()
            assert service.failures == 1 and "disk on fire" in (service.last_failure or "")
            assert service.subscription.invalid == 10 * len(garbage)
        finally:
            service.close()
    session = next(e for e in service.recorder.episodes() if e.kind == "session")
    t_sims = [m.message.t_sim for m in read_envelopes(session.path, types=["RobotState"])]  # type: ignore[attr-defined]
    assert t_sims == [float(i) for i in range(10) if i != 5]  # only the one that failed is missing
