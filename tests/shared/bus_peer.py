"""A separate bus process for the tests: ``python tests/shared/bus_peer.py ROLE ROBOT_ID [ARGS]``.

Roles:
- ``server``: queryables on robot/mode (raises for mode=idle, sleeps 3 s for mode=zero_gravity)
  and a subscriber on robot/state whose counters it answers on robot/home as a DataReply.
- ``publisher N RATE [EPISODE_ID [SEND_LOG]]``: waits for a subscriber, publishes N RobotState
  at RATE Hz with absolute deadlines, t_sim = sequence number, then prints "sent N". With an
  episode id the states are framed by EpisodeStarted/EpisodeStopped events; with a send log
  it writes the unix time each state was sent (JSON list) there.
- ``subscriber N``: counts RobotState on robot/state, prints "ready", then "got K ORDERED"
  once N arrived (or after 30 s).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402

from shared.bus import Bus  # noqa: E402
from shared.messages import (  # noqa: E402
    DataReply,
    Empty,
    EpisodeStarted,
    EpisodeStopped,
    ModeRequest,
    Reply,
    RobotState,
)


def robot_state(i: int) -> RobotState:
    return RobotState(
        t_sim=float(i), q=np.full(7, 0.1 * (i % 10)), dq=np.zeros(7), tau=np.zeros(7),
        ee_pose=np.array([0.5, 0.0, 0.4, 0.0, 0.0, 0.0, 1.0]), gripper=1.0, mode="idle",
    )


def server(robot_id: str) -> None:
    with Bus("robot", robot_id) as bus:
        seen: list[float] = []
        sub = bus.subscribe(bus.keys.robot_state, RobotState, lambda m: seen.append(m.t_sim))

        def mode(req: ModeRequest) -> Reply:
            if req.mode == "idle":
                raise ValueError("idle is refused by this test server")
            if req.mode == "zero_gravity":
                time.sleep(3.0)
            return Reply()

        def counts(_req: Empty) -> DataReply:
            return DataReply(data={"valid": len(seen), "received": sub.received, "invalid": sub.invalid,
                                   "last": seen[-1] if seen else None})

        bus.queryable(bus.keys.robot_mode, ModeRequest, mode, workers=2)
        bus.queryable(bus.keys.robot_home, Empty, counts)
        print("ready", flush=True)
        sys.stdin.read()  # until the test closes our stdin


def publisher(robot_id: str, n: int, rate: float, episode_id: str | None, send_log: str | None) -> None:
    with Bus("cli", robot_id) as bus:
        key = bus.keys.robot_state
        if not bus.wait_matching(key, timeout=20.0):
            print("no subscriber", flush=True)
            raise SystemExit(1)
        time.sleep(1.0)  # let every subscriber of the mesh connect (gossip), not just the first
        if episode_id:
            bus.emit(EpisodeStarted(episode_id=episode_id, kind="demonstration", task="bus_test"))
        states = [robot_state(i) for i in range(n)]
        sent_at: list[float] = []
        t0 = time.monotonic()
        for i, s in enumerate(states):
            deadline = t0 + i / rate
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            sent_at.append(time.time())
            bus.publish(key, s)
            if i == 0:
                print("first sent", flush=True)
        if episode_id:
            bus.emit(EpisodeStopped(episode_id=episode_id, outcome="completed"))
        if send_log:
            Path(send_log).write_text(json.dumps(sent_at))
        print(f"sent {n} in {time.monotonic() - t0:.2f}", flush=True)
        time.sleep(0.5)


def subscriber(robot_id: str, n: int) -> None:
    with Bus("agent", robot_id) as bus:
        seen: list[float] = []
        bus.subscribe(bus.keys.robot_state, RobotState, lambda m: seen.append(m.t_sim))
        print("ready", flush=True)
        deadline = time.monotonic() + 60.0
        while len(seen) < n and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        ordered = all(a < b for a, b in zip(seen, seen[1:], strict=False))
        print(f"got {len(seen)} {ordered}", flush=True)


if __name__ == "__main__":
    role, rid = sys.argv[1], sys.argv[2]
    if role == "server":
        server(rid)
    elif role == "publisher":
        publisher(rid, int(sys.argv[3]), float(sys.argv[4]), sys.argv[5] if len(sys.argv) > 5 else None,
                  sys.argv[6] if len(sys.argv) > 6 else None)
    elif role == "subscriber":
        subscriber(rid, int(sys.argv[3]))
    else:
        raise SystemExit(f"unknown role {role}")
