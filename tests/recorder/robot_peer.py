"""A robot-like producer for the recorder's fault tests.

``python tests/recorder/robot_peer.py ROBOT_ID EPISODE_ID RATE [SENT_LOG]``

What the real robot does during an execution episode, without MuJoCo (starts in ~1 s):
opens a bus as service ``robot``, waits for a subscriber of ``robot/state``, emits
``EpisodeStarted(EP, kind="execution")``, then streams ``RobotState`` at RATE Hz naming the
execution and the episode (``t_sim`` = unix time of sending, so a reader can tell how many
seconds of state a fault lost), printing ``streaming`` after the first state.
A line ``stop`` on stdin emits ``EpisodeStopped(EP, completed)``, writes every ``t_sim``
sent as JSON to the path given as 4th argument (if any), prints ``stopped`` and exits.
Tests kill it with SIGKILL mid-episode to play a robot crash.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402

from shared.bus import Bus  # noqa: E402
from shared.messages import EpisodeStarted, EpisodeStopped, RobotState  # noqa: E402


def main(robot_id: str, episode_id: str, rate: float, sent_log: str | None) -> None:
    execution_id = episode_id.removeprefix("exec_")
    stop = threading.Event()

    def read_stdin() -> None:
        for line in sys.stdin:
            if line.strip() == "stop":
                break
        stop.set()

    with Bus("robot", robot_id) as bus:
        if not bus.wait_matching(bus.keys.robot_state, timeout=20.0):
            print("no subscriber", flush=True)
            raise SystemExit(1)
        time.sleep(0.5)  # let the rest of the mesh connect (gossip)
        bus.emit(EpisodeStarted(episode_id=episode_id, kind="execution", skill="peer_skill"))
        threading.Thread(target=read_stdin, daemon=True).start()
        sent: list[float] = []
        t0 = time.monotonic()
        i = 0
        while not stop.is_set():
            delay = t0 + i / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            t = time.time()
            bus.publish(
                bus.keys.robot_state,
                RobotState(
                    t_sim=t,
                    q=np.zeros(7),
                    dq=np.zeros(7),
                    tau=np.zeros(7),
                    ee_pose=np.array([0.5, 0.0, 0.4, 0.0, 0.0, 0.0, 1.0]),
                    gripper=1.0,
                    mode="execute",
                    execution_id=execution_id,
                    episode_id=episode_id,
                ),
            )
            sent.append(t)
            if i == 0:
                print("streaming", flush=True)
            i += 1
        bus.emit(EpisodeStopped(episode_id=episode_id, outcome="completed"))
        if sent_log:
            Path(sent_log).write_text(json.dumps(sent))
        print(f"stopped after {len(sent)} states", flush=True)
        time.sleep(0.3)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4] if len(sys.argv) > 4 else None)
