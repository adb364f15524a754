"""The recorder as a real process: nothing lost at 1 kHz, and a SIGKILL recovered by repair."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from shared.bus import Bus
from shared.eventlog import read_messages, summarize
from shared.messages import Empty, EpisodeListReply, RobotState
from tests.shared.procs import spawn_cli, spawn_peer, stop, wait_line


def start_recorder(robot_id: str, directory: Path):  # type: ignore[no-untyped-def]
    proc = spawn_cli("--robot-id", robot_id, "recorder", "--dir", str(directory))
    wait_line(proc, "recorder: recording", timeout=30)
    return proc


@pytest.mark.slow
def test_10000_states_at_1khz_reach_a_subscriber_process_and_the_recorder(
    tmp_path: Path, robot_id: str
) -> None:
    n = 10_000
    recorder = start_recorder(robot_id, tmp_path)
    sub = spawn_peer("subscriber", robot_id, str(n))
    try:
        wait_line(sub, "ready")
        with Bus("cli", robot_id, status_period=None) as bus:
            assert bus.wait_alive("recorder", 10) and bus.wait_alive("agent", 10)
            pub = spawn_peer("publisher", robot_id, str(n), "1000", "ep-1khz")
            sent = wait_line(pub, f"sent {n} in", timeout=90)
            assert float(sent.split()[-1]) < 30.0, sent  # ~10 s at 1 kHz (absolute deadlines)
            assert wait_line(sub, "got", timeout=60) == f"got {n} True"  # none lost, in order
            deadline = time.monotonic() + 30
            episode = None
            while time.monotonic() < deadline:
                reply = bus.get(bus.keys.recorder_episodes, Empty(), EpisodeListReply, timeout=10)
                done = [e for e in reply.episodes if e.episode_id == "ep-1khz" and e.complete]
                if done:
                    episode = done[0]
                    break
                time.sleep(0.5)
            assert episode is not None, "the recorder never closed the episode"
            pub.wait(timeout=20)
    finally:
        stop(recorder)
        stop(sub)
    assert recorder.returncode == 0
    path = Path(episode.path)
    assert episode.kind == "demonstration" and episode.task == "bus_test"
    states = [m.message for m in read_messages(path, types=["RobotState"])]
    assert len(states) == n
    assert [s.t_sim for s in states if isinstance(s, RobotState)] == [float(i) for i in range(n)]
    with open(path, "rb") as f:  # a valid, indexed MCAP that the reference reader accepts
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    channels = {c.topic: c for c in summary.channels.values()}
    state_channel = channels[f"sw/{robot_id}/robot/state"]
    assert summary.statistics.channel_message_counts[state_channel.id] == n
    assert summary.schemas[state_channel.schema_id].encoding == "jsonschema"
    assert all(summary.schemas[c.schema_id].data for c in summary.channels.values())
    assert f"sw/{robot_id}/foxglove/ee_pose" in channels


@pytest.mark.slow
def test_sigkilled_recorder_is_repaired_with_all_but_the_last_second(tmp_path: Path, robot_id: str) -> None:
    n = 6000  # 6 s at 1 kHz; the recorder is killed after ~3 s
    send_log = tmp_path / "sent.json"
    rec_dir = tmp_path / "rec"
    recorder = start_recorder(robot_id, rec_dir)
    try:
        with Bus("cli", robot_id, status_period=None) as bus:
            assert bus.wait_alive("recorder", 10)
        pub = spawn_peer("publisher", robot_id, str(n), "1000", "ep-kill", str(send_log))
        wait_line(pub, "first sent", timeout=60)
        time.sleep(3.0)
        recorder.send_signal(signal.SIGKILL)
        t_kill = time.time()
        recorder.wait()
        wait_line(pub, f"sent {n} in", timeout=60)
        pub.wait(timeout=20)
    finally:
        stop(recorder)
    sent_at = json.loads(send_log.read_text())
    files = [p for p in rec_dir.glob("*.mcap") if "ep-kill" in p.name]
    assert len(files) == 1
    torn = files[0]
    assert summarize(torn)["complete"] is False

    repaired = tmp_path / "repaired.mcap"
    cli = spawn_cli("recordings", "repair", str(torn), "-o", str(repaired))
    assert cli.wait(timeout=60) == 0
    assert "was torn" in (cli.stdout.read() if cli.stdout else "")
    with open(repaired, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None  # valid, indexed file
    t_sims = [m.message.t_sim for m in read_messages(repaired, types=["RobotState"])]  # type: ignore[attr-defined]
    assert t_sims == [float(i) for i in range(len(t_sims))], "recovered messages are a gap-free prefix"
    must_have = [i for i, t in enumerate(sent_at) if t < t_kill - 1.0]
    assert len(must_have) > 1500
    assert len(t_sims) >= len(must_have), (len(t_sims), len(must_have))
    lost_window = t_kill - sent_at[len(t_sims) - 1]
    print(f"recovered {len(t_sims)} of {len(must_have)} required; lost the last {lost_window:.3f} s")
    assert lost_window < 1.0, f"lost the last {lost_window:.2f} s"
    assert summarize(repaired)["episode"]["episode_id"] == "ep-kill"


def test_replay_command_republishes_a_recording_on_the_bus(tmp_path: Path, robot_id: str) -> None:
    from shared.eventlog import EpisodeWriter
    from shared.keys import Keys

    path = tmp_path / "orig.mcap"
    orig = Keys("recorded_arm")
    with EpisodeWriter(path) as w:
        for i in range(100):  # 1 s of states at 100 Hz
            s = RobotState(
                t_sim=float(i),
                q=[0.0] * 7,
                dq=[0.0] * 7,
                tau=[0.0] * 7,
                ee_pose=[0.5, 0, 0.4, 0, 0, 0, 1.0],
                gripper=1.0,
                mode="idle",
            )
            w.write_message(orig.robot_state, s, log_time=1000.0 + 0.01 * i)
    got: list[tuple[float, float]] = []
    with Bus("cli", robot_id, status_period=None) as bus:
        bus.subscribe(bus.keys.robot_state, RobotState, lambda m: got.append((time.monotonic(), m.t_sim)))
        proc = spawn_cli("--robot-id", robot_id, "replay", str(path), "--speed", "2")
        out = wait_line(proc, "replay: published", timeout=60)
        assert proc.wait(timeout=20) == 0
        time.sleep(0.3)
    assert "published 100 messages" in out
    assert [t for _, t in got] == [float(i) for i in range(100)]  # remapped onto our robot id, in order
    span = got[-1][0] - got[0][0]
    assert 0.45 < span < 0.9, span  # 0.99 s of recording at speed 2 (loose: the machine is shared)
