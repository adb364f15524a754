"""Safety and reliability figures on a real ``skillweave up`` stack: e-stop latency, recovery, fuzz.

Prints, then ends with one JSON line:

- **e-stop latency** (median, max) — from the moment the ``robot/estop`` request is sent to the
  robot's ``EStopTriggered`` event (made in the control thread when the e-stop acts; same
  clock, same machine) and to the reply, in three regimes: idle (holding), **under load**
  (executing, while another session floods the bus: garbage on ``robot/target`` that the robot
  must decode and refuse, and RobotState-sized messages the recorder must write), and
  **during a worst-case request being prepared** (the largest trajectory the robot accepts —
  ``services.robot.safety.MAX_POINTS`` points over ``MAX_DURATION_S`` seconds, named as a
  skill so it is retimed — sent from another thread just before the e-stop);
- **time to ready after kill -9**, per service: kill to a new process (the supervisor's
  restart) and to its verb answering (``tests/faults/harness.PROBES``), each during an execution;
- **messages lost per fault**: envelopes an observer session saw on ``sw/<id>/**`` that no
  recording holds (a recorder kill loses its outage; the figure before the kill is separate);
- **codec fuzz**: mutated envelopes of every type in ``shared.messages.MESSAGE_TYPES`` (flipped
  bytes, truncation, dropped/renamed fields, wrong types, out-of-range ints, deep nesting,
  arrays as lists with out-of-range values, broken array headers, foreign type names, bad
  versions) through ``shared.codec.decode``: inputs tried, rejected, accepted, and **escapes**
  (exceptions other than ``DecodeError``).

    .venv/bin/python benchmarks/faults.py [--estops 15] [--worst 3] [--fuzz 20000] [--skip-kills]

Runs on a private port, robot id and work folder (a running stack is not disturbed). The first
start of perception calibrates the simulated camera (~30 s on 2 cores); ``--workdir DIR`` keeps
the calibration for the next run. Defaults take about 2.5 minutes on the shared 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import tempfile
import threading
import time
import uuid
from functools import partial
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from benchmarks.codec_fuzz import fuzz, real_seeds  # noqa: E402
from shared import codec  # noqa: E402
from shared.bus import Bus, BusError, free_port  # noqa: E402
from shared.messages import (  # noqa: E402
    ExecuteReply,
    ExecuteRequest,
    ModeRequest,
    Reply,
    RobotState,
    StopRequest,
    Trajectory,
)
from tests.faults.harness import SERVICES, FaultStack, Seen, there_and_back  # noqa: E402

# ------------------------------------------------------------------------------------------
# e-stop latency
# ------------------------------------------------------------------------------------------


def robot_limits() -> dict[str, float]:
    """The largest request the robot accepts (issue 11 limits; defaults where not defined yet)."""
    try:
        from services.robot import safety
    except ImportError:  # pragma: no cover - the robot package is part of the repo
        safety = None  # type: ignore[assignment]
    return {
        "points": float(getattr(safety, "MAX_POINTS", 10_000)),
        "duration_s": float(getattr(safety, "MAX_DURATION_S", 120.0)),
        "bytes": float(getattr(safety, "MAX_TRAJECTORY_BYTES", 2_000_000)),
    }


def worst_case_trajectory(start: np.ndarray, limits: dict[str, float]) -> Trajectory:
    """As many points as allowed over the longest allowed time: small circles from ``start``,
    each point a new direction, so every pass of the preparation (checks, IK, retiming) works."""
    n = int(limits["points"])
    per_point = 8 * 9  # t, 7 pose values, gripper (float64)
    n = min(n, int(limits["bytes"] // per_point) - 16)
    duration = limits["duration_s"] * 0.999
    t = np.linspace(0.0, duration, n)
    poses = np.repeat(np.asarray(start, float)[None, :7], n, axis=0)
    phase = 2 * np.pi * t / 6.0  # one 3 cm circle every 6 s: ~3 cm/s
    ramp = np.clip(t / 2.0, 0, 1) * np.clip((duration - t) / 2.0, 0, 1)  # at rest at both ends
    poses[:, 0] += 0.015 * (np.cos(phase) - 1) * ramp
    poses[:, 1] += 0.015 * np.sin(phase) * ramp
    return Trajectory(t=t, pose=poses, gripper=np.ones(n))


class Flood:
    """Another session keeping the bus busy at ``rate`` messages/s: half garbage on robot/target
    (the robot decodes and refuses each), half RobotState-sized messages on a bench key (the
    recorder writes each)."""

    def __init__(self, robot_id: str, rate: float) -> None:
        self.robot_id = robot_id
        self.rate = rate
        self.stop = threading.Event()
        self.sent = 0
        self.thread = threading.Thread(target=self._run, name="flood", daemon=True)

    def _run(self) -> None:
        state = RobotState(
            t_sim=0.0,
            q=np.zeros(7),
            dq=np.zeros(7),
            tau=np.zeros(7),
            ee_pose=np.array([0.5, 0.0, 0.4, 0.0, 0.0, 0.0, 1.0]),
            gripper=1.0,
            mode="hold",
        )
        raw = codec.encode(state, source="flood")
        with Bus("flood", self.robot_id, status_period=None) as bus:
            target = bus.keys.robot_target
            bench = bus.keys.key("flood", "load")
            t0 = time.monotonic()
            while not self.stop.is_set():
                for _ in range(10):
                    bus.publish_raw(target, b"\x81\xa4type\xc1garbage")
                    bus.publish_raw(bench, raw)
                    self.sent += 2
                ahead = self.sent / self.rate - (time.monotonic() - t0)
                if ahead > 0:
                    time.sleep(ahead)

    def __enter__(self) -> Flood:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=10)


def estop_once(stack: FaultStack, source: str) -> dict[str, float]:
    """One e-stop: seconds to the reply and to the robot's EStopTriggered; then released."""
    bus, obs = stack.bus, stack.observer
    assert bus is not None and obs is not None
    t0 = time.time()
    try:
        bus.get(bus.keys.robot_estop, StopRequest(source=source, reason="benchmark"), Reply, timeout=5.0)
        reply_s = time.time() - t0
    except BusError:
        reply_s = float("nan")
    ev = obs.event("EStopTriggered", timeout=5.0, since=t0 - 0.05, source=source)
    act_s = ev.created - t0 if ev is not None else float("nan")
    bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"), Reply, timeout=10.0)  # releases it
    return {"reply_s": reply_s, "act_s": act_s}


def start_motion(stack: FaultStack, duration: float = 6.0) -> str | None:
    bus, obs = stack.bus, stack.observer
    assert bus is not None and obs is not None
    start = obs.latest_state().ee_pose
    req = ExecuteRequest(trajectory=there_and_back(start, duration, amplitude=0.04), commander=bus.service)
    reply = bus.get(bus.keys.robot_execute, req, ExecuteReply, timeout=15.0, raise_on_error=False)
    return reply.execution_id if reply.ok else None


def estop_regimes(stack: FaultStack, n: int, n_worst: int, flood_rate: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    idle = [estop_once(stack, f"bench-idle-{i}") for i in range(n)]
    out["idle"] = idle
    loaded: list[dict[str, float]] = []
    with Flood(stack.robot_id, flood_rate) as flood:
        time.sleep(1.0)
        t0, sent0 = time.monotonic(), flood.sent
        for i in range(n):
            start_motion(stack)
            time.sleep(0.3 + 0.2 * (i % 3))  # moving
            loaded.append(estop_once(stack, f"bench-load-{i}"))
        out["flood_messages"] = flood.sent
        out["flood_rate"] = (flood.sent - sent0) / (time.monotonic() - t0)
    out["load"] = loaded
    out["worst"] = worst_case_estops(stack, n_worst)
    return out


def worst_case_estops(stack: FaultStack, n: int) -> list[dict[str, Any]]:
    """E-stop while the largest accepted trajectory is being prepared in the robot."""
    bus, obs = stack.bus, stack.observer
    assert bus is not None and obs is not None
    limits = robot_limits()
    rows: list[dict[str, Any]] = []
    # the largest request the robot accepts: the limits bound the request and, for a skill's
    # prediction, what preparing it makes (resampled at 10 ms), so shrink until accepted
    for _attempt in range(4):
        traj = worst_case_trajectory(obs.latest_state().ee_pose, limits)
        req = ExecuteRequest(trajectory=traj, skill="BenchWorstCase", commander=bus.service, retime=True)
        t0 = time.time()
        reply = bus.get(bus.keys.robot_execute, req, ExecuteReply, timeout=60.0, raise_on_error=False)
        prepare_s = time.time() - t0  # how long it takes when nothing interrupts it
        bus.get(bus.keys.robot_stop, StopRequest(source="bench"), Reply, timeout=5.0)
        time.sleep(0.5)
        if reply.ok:
            break
        found = re.search(r"(\d+) points exceed the limit of (\d+)", reply.error or "")
        shrink = int(found.group(2)) / int(found.group(1)) if found else 0.8
        limits = {**limits, "duration_s": limits["duration_s"] * shrink * 0.98}
    base = {
        "points": len(traj.t),
        "duration_s": float(traj.t[-1]),
        "bytes": len(codec.encode(req)),
        "accepted": bool(reply.ok),
        "prepare_s": prepare_s,
        "reply_error": (reply.error or "")[:200],
    }
    for i in range(n):
        req = ExecuteRequest(trajectory=traj, skill="BenchWorstCase", commander=bus.service, retime=True)
        result: dict[str, Any] = {}

        def send(req: ExecuteRequest = req, result: dict[str, Any] = result) -> None:
            try:
                r = bus.get(bus.keys.robot_execute, req, ExecuteReply, timeout=60.0, raise_on_error=False)
                result["ok"] = bool(r.ok)
                result["error"] = (r.error or "")[:120]
            except BusError as exc:
                result["ok"] = False
                result["error"] = f"{type(exc).__name__}: {exc}"[:120]
            result["at"] = time.time()

        th = threading.Thread(target=send, daemon=True)
        t_sent = time.time()
        th.start()
        # e-stop while it is being prepared: a quarter into the time an uninterrupted one takes
        time.sleep(min(0.05 + 0.25 * prepare_s, 2.0))
        row: dict[str, Any] = dict(estop_once(stack, f"bench-worst-{i}"))
        th.join(timeout=60)
        started = obs.event("ExecutionStarted", timeout=1.0, since=t_sent, execution_id=req.execution_id)
        row.update(
            {
                "request_ok": result.get("ok"),
                "request_error": result.get("error", ""),
                "request_reply_s": result.get("at", float("nan")) - t_sent,
                "ran_after_estop": started is not None,
            }
        )
        if started is not None:
            bus.get(bus.keys.robot_stop, StopRequest(source="bench"), Reply, timeout=5.0)
        rows.append(row)
        time.sleep(0.3)
    return [base, *rows]


# ------------------------------------------------------------------------------------------
# kill -9 each service
# ------------------------------------------------------------------------------------------


def _ended(types: set[str], execution_id: str | None, s: Seen) -> bool:
    return s.type in types and getattr(s.message, "execution_id", None) == execution_id


def kill_each(stack: FaultStack, services: list[str]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    obs = stack.observer
    assert obs is not None
    for service in services:
        if not all(s in stack.pids() for s in stack.services):
            stack.restart_stack()
            stack.wait_all_ready(timeout=180)
        ex_id = start_motion(stack, duration=6.0)
        time.sleep(1.0)
        t_begin = time.time() - 1.0
        kill = stack.kill(service)
        new_pid = stack.wait_new_pid(service, kill.pid, timeout=20.0)
        row: dict[str, Any] = {"restarted_s": None, "ready_s": None}
        if new_pid is not None:
            row["restarted_s"] = round(time.time() - kill.at, 2)
            waited = stack.wait_ready(service, timeout=120.0)
            if waited is not None:
                row["ready_s"] = round(time.time() - kill.at, 2)
        if service != "robot":  # let the motion end, then count what the recordings miss
            ended = {"ExecutionFinished", "ExecutionAborted"}
            obs.wait_for(partial(_ended, ended, ex_id), timeout=10.0, since=t_begin)
        time.sleep(2.0)
        t_end = time.time() - 1.0
        recorded = stack.recorded_ids(since=t_begin - 5.0)
        seen = obs.between(t_begin, t_end)
        lost = [s for s in seen if s.id not in recorded]
        row["messages_seen"] = len(seen)
        row["messages_lost"] = len(lost)
        row["states_lost"] = sum(s.type == "RobotState" for s in lost)
        row["events_lost"] = sum("/events/" in s.key for s in lost)
        before = [s for s in lost if s.type == "RobotState" and s.received < kill.at]
        row["state_lost_before_kill_s"] = (
            round(kill.at - min(s.received for s in before), 3) if before else 0.0
        )
        out[service] = row
    return out


# ------------------------------------------------------------------------------------------


def _ms(values: list[float]) -> dict[str, float | None]:
    vals = [v for v in values if v == v]  # drop NaN (no answer)
    if not vals:
        return {"median_ms": None, "max_ms": None, "n": 0}
    return {
        "median_ms": round(statistics.median(vals) * 1000, 2),
        "max_ms": round(max(vals) * 1000, 2),
        "n": len(vals),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estops", type=int, default=15, help="e-stops idle and under load (15 each)")
    ap.add_argument("--worst", type=int, default=3, help="e-stops during a worst-case request (3)")
    ap.add_argument("--fuzz", type=int, default=20_000, help="mutated envelopes through the codec (20,000)")
    ap.add_argument(
        "--flood-rate",
        type=float,
        default=4000.0,
        help="messages/s of the flood (4000)",
    )
    ap.add_argument("--skip-kills", action="store_true", help="no kill -9 round (e-stop and fuzz only)")
    ap.add_argument("--services", default=",".join(SERVICES), help="services to kill, in order")
    ap.add_argument("--workdir", help="work folder (kept: perception's calibration is reused next time)")
    args = ap.parse_args()
    t_start = time.monotonic()
    result: dict[str, Any] = {"benchmark": "faults", "cpu_count": os.cpu_count() or 0}

    # the stack first; the fuzz runs after it, seeded also with the real messages it published
    workdir = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="sw-faults-"))
    stack = FaultStack(workdir=workdir, robot_id="bf" + uuid.uuid4().hex[:8], port=free_port())
    try:
        stack.start()
        startup = stack.wait_all_ready(timeout=240)
        result["startup_ready_s"] = {k: None if v is None else round(v, 2) for k, v in startup.items()}
        ready_line = ", ".join(f"{k} {v}" for k, v in result["startup_ready_s"].items())
        print(f"stack ready (s after `skillweave up`): {ready_line}")
        if startup.get("robot") is None:
            print("the robot never answered: no e-stop figures")
            print(stack.log_text(tail=40))
            return 1
        stack.keep_calibration()
        regimes = estop_regimes(stack, args.estops, args.worst, args.flood_rate)
        worst_base, *worst = regimes["worst"]
        for name in ("idle", "load"):
            result[f"estop_{name}_act"] = _ms([r["act_s"] for r in regimes[name]])
            result[f"estop_{name}_reply"] = _ms([r["reply_s"] for r in regimes[name]])
        result["estop_worst_act"] = _ms([r["act_s"] for r in worst])
        result["estop_worst_reply"] = _ms([r["reply_s"] for r in worst])
        result["worst_case_request"] = worst_base
        result["worst_case_ran_after_estop"] = sum(bool(r["ran_after_estop"]) for r in worst)
        result["flood_messages"] = regimes["flood_messages"]
        print("e-stop latency, request sent -> EStopTriggered made by the robot (reply in brackets):")
        for name, label in (
            ("idle", "holding"),
            ("load", "executing, bus flooded"),
            ("worst", "worst-case prep"),
        ):
            a, r = result[f"estop_{name}_act"], result[f"estop_{name}_reply"]
            print(
                f"  {label:24} median {a['median_ms']} ms, max {a['max_ms']} ms (n {a['n']}) "
                f"[reply median {r['median_ms']} ms, max {r['max_ms']} ms]"
            )
        print(
            f"  worst case: {worst_base['points']} points over {worst_base['duration_s']:.0f} s "
            f"({worst_base['bytes']} bytes): accepted {worst_base['accepted']} after "
            f"{worst_base['prepare_s']:.2f} s uninterrupted; ran after an e-stop: "
            f"{result['worst_case_ran_after_estop']} of {len(worst)}"
        )
        result["flood_rate_msgs_per_s"] = round(regimes["flood_rate"])
        print(
            f"  flood: {regimes['flood_messages']} messages ({regimes['flood_rate']:.0f}/s) while under load"
        )

        if not args.skip_kills:
            services = [s.strip() for s in args.services.split(",") if s.strip()]
            kills = kill_each(stack, services)
            result["kills"] = kills
            print("kill -9 during an execution: s to a new process / to its verb answering; messages lost")
            for s, row in kills.items():
                print(
                    f"  {s:10} restarted {row['restarted_s']} s, ready {row['ready_s']} s; lost "
                    f"{row['messages_lost']} of {row['messages_seen']} (states {row['states_lost']}, "
                    f"events {row['events_lost']}; state before the kill {row['state_lost_before_kill_s']} s)"
                )
        obs = stack.observer
        real = [] if obs is None else real_seeds(obs)
    finally:
        stack.close()
    fz = fuzz(args.fuzz, real)
    result["fuzz"] = {k: v for k, v in fz.items() if k != "escape_examples"}
    print(
        f"codec fuzz: {fz['tried']} mutated envelopes of {fz['types']} message types "
        f"({fz['types_registered']} registered; not built: {fz['types_unbuilt'] or 'none'}): "
        f"{fz['rejected']} DecodeError, {fz['accepted']} accepted, {fz['escapes']} escapes "
        f"{fz['escape_types'] or ''} in {fz['seconds']:.1f} s"
    )
    for name, ex in fz["escape_examples"].items():
        print(f"  escape {name}: {ex}")
    result["wall_s"] = round(time.monotonic() - t_start, 1)
    print(f"wall time {result['wall_s']} s")
    print(json.dumps(result, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
