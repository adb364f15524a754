"""A separate bus process for the tests: ``python tests/shared/bus_peer.py ROLE ROBOT_ID [ARGS]``.

Roles:
- ``server``: queryables on robot/mode (raises for mode=idle, sleeps 3 s for mode=zero_gravity)
  and a subscriber on robot/state whose counters it answers on robot/home as a DataReply.
- ``publisher N RATE``: waits for a subscriber, publishes N RobotState at RATE Hz with
  absolute deadlines, t_sim = sequence number, then prints "sent N".
- ``subscriber N``: counts RobotState on robot/state, prints "ready", then "got K ORDERED"
  once N arrived (or after 30 s).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402

from shared.bus import Bus  # noqa: E402
from shared.messages import DataReply, Empty, ModeRequest, Reply, RobotState  # noqa: E402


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


def publisher(robot_id: str, n: int, rate: float) -> None:
    with Bus("cli", robot_id) as bus:
        key = bus.keys.robot_state
        if not bus.wait_matching(key, timeout=20.0):
            print("no subscriber", flush=True)
            raise SystemExit(1)
        time.sleep(0.5)  # let every subscriber of the mesh connect (gossip), not just the first
        states = [robot_state(i) for i in range(n)]
        t0 = time.monotonic()
        for i, s in enumerate(states):
            deadline = t0 + i / rate
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            bus.publish(key, s)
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
        publisher(rid, int(sys.argv[3]), float(sys.argv[4]))
    elif role == "subscriber":
        subscriber(rid, int(sys.argv[3]))
    else:
        raise SystemExit(f"unknown role {role}")
