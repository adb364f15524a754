"""Bus and recorder figures between real processes on this machine.

Prints: ``get`` round-trip latency (median, p99) between two processes; publish throughput
of RobotState from one process to a subscriber process (messages/s sent and received);
the recorder process's write rate for the same stream; messages lost on the way; and the
in-process MCAP writer rate. Ends with one JSON line.

    .venv/bin/python benchmarks/bus.py [--gets 2000] [--messages 20000]

Runs on a private port and robot id, so a running stack is not disturbed (nor disturbs it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from shared.bus import ENV_PORT, Bus, free_port  # noqa: E402
from shared.messages import (  # noqa: E402
    DataReply,
    Empty,
    EpisodeListReply,
    EpisodeStarted,
    EpisodeStopped,
    ModeRequest,
    Reply,
    RobotState,
)


def robot_state(i: int) -> RobotState:
    return RobotState(
        t_sim=float(i),
        q=np.full(7, 0.1),
        dq=np.zeros(7),
        tau=np.zeros(7),
        ee_pose=np.array([0.5, 0.0, 0.4, 0.0, 0.0, 0.0, 1.0]),
        gripper=1.0,
        mode="execute",
    )


# -- child roles ------------------------------------------------------------------------------
def role_server(robot_id: str) -> None:
    """Answers robot/mode, counts robot/state, reports counts on robot/home."""
    with Bus("robot", robot_id) as bus:
        seen = {"n": 0, "first": 0.0, "last": 0.0, "ordered": True, "prev": -1.0}

        def on_state(m: RobotState) -> None:
            now = time.monotonic()
            if seen["n"] == 0:
                seen["first"] = now
            seen["last"] = now
            seen["ordered"] = bool(seen["ordered"]) and m.t_sim > seen["prev"]
            seen["prev"] = m.t_sim
            seen["n"] += 1

        bus.subscribe(bus.keys.robot_state, RobotState, on_state, queue_size=1_000_000)
        bus.queryable(bus.keys.robot_mode, ModeRequest, lambda _r: Reply())
        bus.queryable(bus.keys.robot_home, Empty, lambda _r: DataReply(data=dict(seen)))
        print("ready", flush=True)
        sys.stdin.read()


# -- measurements -----------------------------------------------------------------------------
def wait_for(proc: subprocess.Popen[str], text: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"child exited before printing {text!r}")
        if text in line:
            return
    raise RuntimeError(f"child never printed {text!r}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gets", type=int, default=2000)
    ap.add_argument("--messages", type=int, default=20000)
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--robot-id", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "server":
        role_server(args.robot_id)
        return 0

    robot_id = "bench" + uuid.uuid4().hex[:6]
    os.environ[ENV_PORT] = str(free_port())
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    tmp = Path(tempfile.mkdtemp(prefix="skillweave-bench-"))
    server = subprocess.Popen(
        [sys.executable, __file__, "--role", "server", "--robot-id", robot_id],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    recorder = subprocess.Popen(
        [sys.executable, "-m", "shared.cli", "--robot-id", robot_id, "recorder", "--dir", str(tmp)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    result: dict[str, float | int | str] = {}
    try:
        wait_for(server, "ready")
        wait_for(recorder, "recorder: recording")
        with Bus("cli", robot_id, status_period=None) as bus:
            assert bus.wait_alive("robot", 20) and bus.wait_alive("recorder", 20)
            # 1. get round trips
            req = ModeRequest(mode="hold")
            for _ in range(50):
                bus.get(bus.keys.robot_mode, req, Reply, timeout=5)
            lat = []
            for _ in range(args.gets):
                t0 = time.perf_counter()
                bus.get(bus.keys.robot_mode, req, Reply, timeout=5)
                lat.append(time.perf_counter() - t0)
            lat_ms = np.array(lat) * 1000
            result["get_rtt_median_ms"] = round(float(np.median(lat_ms)), 3)
            result["get_rtt_p99_ms"] = round(float(np.percentile(lat_ms, 99)), 3)
            print(
                f"get round trip ({args.gets}x, two processes): median {result['get_rtt_median_ms']} ms, "
                f"p99 {result['get_rtt_p99_ms']} ms"
            )

            # 2. publish throughput to a subscriber process and the recorder
            n = args.messages
            states = [robot_state(i) for i in range(n)]
            assert bus.wait_matching(bus.keys.robot_state, 10)
            time.sleep(1.0)
            bus.emit(EpisodeStarted(episode_id="bench", kind="evaluation", task="bus benchmark"))
            t0 = time.monotonic()
            for s in states:
                bus.publish(bus.keys.robot_state, s)
            t_sent = time.monotonic() - t0
            bus.emit(EpisodeStopped(episode_id="bench", outcome="completed"))
            result["publish_rate_msgs_per_s"] = round(n / t_sent)
            deadline = time.monotonic() + 120
            seen: dict = {}
            while time.monotonic() < deadline:
                seen = bus.get(bus.keys.robot_home, Empty(), DataReply, timeout=5).data
                if seen["n"] >= n:
                    break
                time.sleep(0.2)
            result["subscriber_received"] = int(seen["n"])
            recv_span = seen["last"] - seen["first"]
            result["subscriber_rate_msgs_per_s"] = round(seen["n"] / recv_span) if recv_span > 0 else 0
            episode = None
            while time.monotonic() < deadline:
                eps = bus.get(bus.keys.recorder_episodes, Empty(), EpisodeListReply, timeout=10).episodes
                done = [e for e in eps if e.episode_id == "bench" and e.complete]
                if done:
                    episode = done[0]
                    break
                time.sleep(0.2)
            t_recorded = time.monotonic() - t0
            from shared.eventlog import read_envelopes

            # the episode also holds the events and every process's 1 Hz status: count the states
            recorded = sum(1 for _ in read_envelopes(episode.path, types=["RobotState"])) if episode else 0
            result["recorder_recorded"] = recorded
            result["recorder_write_rate_msgs_per_s"] = round(recorded / t_recorded) if recorded else 0
            lost_sub, lost_rec = n - int(seen["n"]), n - recorded
            result["messages_lost_subscriber"] = lost_sub
            result["messages_lost_recorder"] = lost_rec
            result["messages_lost"] = lost_sub + lost_rec
            result["in_order_subscriber"] = str(bool(seen["ordered"]))
            print(
                f"publish RobotState ({n}x, blocking congestion control): "
                f"{result['publish_rate_msgs_per_s']} msg/s sent, "
                f"{result['subscriber_rate_msgs_per_s']} msg/s received by the subscriber process"
            )
            print(
                f"recorder process: {recorded} recorded, {result['recorder_write_rate_msgs_per_s']} msg/s "
                "end to end (publish start to episode file closed)"
            )
            print(f"lost: subscriber {lost_sub}, recorder {lost_rec}")
    finally:
        if server.stdin:
            server.stdin.close()
        recorder.send_signal(2)
        for p in (server, recorder):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()

    # 3. the MCAP writer alone, in this process
    from shared import codec
    from shared.eventlog import EpisodeWriter
    from shared.keys import Keys

    raws = [codec.encode(s) for s in states]
    key = Keys(robot_id).robot_state
    with EpisodeWriter(tmp / "writer.mcap") as w:
        t0 = time.perf_counter()
        for r in raws:
            w.write_raw(key, r)
        w.flush()
        dt = time.perf_counter() - t0
    result["eventlog_write_rate_msgs_per_s"] = round(len(raws) / dt)
    print(
        f"EpisodeWriter in-process (decode + MCAP + Foxglove views at 100 Hz): "
        f"{result['eventlog_write_rate_msgs_per_s']} msg/s"
    )
    result["cpu_count"] = os.cpu_count() or 0
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
