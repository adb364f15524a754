"""Real-time factor of the simulated arm: simulated seconds per wall second, without rendering.

Runs the robot service's control loop as fast as it goes (``speed=0``) with its 100 Hz
``RobotState`` stream published over a real Zenoh session to a subscriber in another session,
in three regimes: holding (impedance control only), executing a 0.5 m trajectory, and a
simulated-teacher grasp-and-place demonstration (zero gravity + hand wrench + recording).
Also reports the bare physics rate for reference. Ends with one JSON line.

    .venv/bin/python benchmarks/robot.py [--seconds 10] [--quick]

Figures depend on what else the machine runs (the project is built on 2 shared cores).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from services.robot.service import RobotService  # noqa: E402
from services.robot.trajectory import straight_line  # noqa: E402
from services.sim.world import World, top_down_quat  # noqa: E402
from shared.bus import ENV_PORT, Bus, free_port  # noqa: E402
from shared.messages import RobotState  # noqa: E402


def bare_physics(seconds: float) -> float:
    w = World(("cracker_box", "master_chef_can"))
    n = int(seconds / w.timestep)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(w.model, w.data)
    return seconds / (time.perf_counter() - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per regime")
    ap.add_argument("--quick", action="store_true", help="3 simulated seconds per regime")
    args = ap.parse_args()
    sim_s = 3.0 if args.quick else args.seconds
    os.environ.setdefault(ENV_PORT, str(free_port()))
    robot_id = f"bench{os.getpid()}"
    results: dict[str, float] = {}
    received = [0]
    with Bus("robot", robot_id) as rbus, Bus("bench", robot_id) as probe:
        probe.subscribe(
            probe.keys.robot_state, RobotState, lambda _m: received.__setitem__(0, received[0] + 1)
        )
        svc = RobotService(rbus, objects=("cracker_box", "master_chef_can"), speed=0.0)
        robot, drv = svc.robot, svc.driver
        time.sleep(0.5)

        def run_steps(seconds: float) -> float:
            n = int(round(seconds / drv.dt))
            t0 = time.perf_counter()
            for _ in range(n):
                robot.step()
            return seconds / (time.perf_counter() - t0)

        # the service's loop is not started: this thread is the control thread
        svc._thread = threading.current_thread()  # noqa: SLF001 - commands run inline here
        robot.on_cycle = svc.on_cycle
        published0 = svc.states_published
        results["hold_rtf"] = run_steps(sim_s)
        hold_states = svc.states_published - published0

        start = drv.state().ee_pose
        tr = straight_line(start, np.r_[start[0], start[1] + 0.25, start[2] - 0.1, top_down_quat()], 0.1)
        robot.execute(tr.t, tr.poses)
        t_sim0, t0 = drv.time, time.perf_counter()
        while robot.mode == "executing":
            robot.step()
        results["execute_rtf"] = (drv.time - t_sim0) / (time.perf_counter() - t0)
        assert robot.last_result is not None
        results["execute_rms_mm"] = robot.last_result.rms_error * 1000

        from services.sim.teacher import run_simulated_demonstration

        rng = np.random.default_rng(0)
        t_sim0, t0 = drv.time, time.perf_counter()
        run = run_simulated_demonstration(
            svc.backend.world, drv, robot, "grasp_and_place", rng, on_cycle=svc.on_cycle
        )  # noqa: SLF001
        results["teach_rtf"] = (drv.time - t_sim0) / (time.perf_counter() - t0)
        results["teach_success"] = float(run.success)
        time.sleep(0.5)
        results["state_rate_hz_sim"] = hold_states / sim_s
        results["states_published"] = float(svc.states_published)
        results["states_received"] = float(received[0])
    results["physics_only_rtf"] = bare_physics(sim_s)
    print("real-time factor (simulated s per wall s), 500 Hz control, 100 Hz state over Zenoh, no rendering:")
    print(f"  holding (impedance)          {results['hold_rtf']:6.2f}x")
    print(
        f"  executing a trajectory       {results['execute_rtf']:6.2f}x  "
        f"(tracking RMS {results['execute_rms_mm']:.2f} mm)"
    )
    ok = bool(results["teach_success"])
    print(f"  teacher demonstration        {results['teach_rtf']:6.2f}x  (success {ok})")
    print(f"  bare physics (no control)    {results['physics_only_rtf']:6.2f}x")
    print(
        f"  state messages: {results['state_rate_hz_sim']:.0f} per simulated s; "
        f"{int(results['states_received'])}/{int(results['states_published'])} received by a subscriber"
    )
    print(
        json.dumps({"benchmark": "robot", **{k: round(v, 3) for k, v in results.items()}, "target_rtf": 3.0})
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
