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
import random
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

import msgpack  # noqa: E402
import numpy as np  # noqa: E402

from shared import codec  # noqa: E402
from shared.bus import Bus, BusError, free_port  # noqa: E402
from shared.messages import (  # noqa: E402
    MESSAGE_TYPES,
    ExecuteReply,
    ExecuteRequest,
    Message,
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
# codec fuzz
# ------------------------------------------------------------------------------------------


def sample_value(annotation: Any, field_info: Any = None, depth: int = 0) -> Any:
    """A plausible valid value for a pydantic field annotation (used to build one message per type)."""
    import types
    import typing

    from pydantic import BaseModel

    from shared.messages import ArraySpec

    def array(m: ArraySpec) -> np.ndarray:
        shape = tuple(3 if s is None else s for s in (m.shape or (3,)))
        if m.shape in ((None, 7), (7,)):  # poses: a unit quaternion
            return np.tile(np.array([0.5, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0]), (*shape[:-1], 1)).astype(m.dtype)
        if m.shape == (None,):  # times: increasing
            return np.linspace(0.0, 1.0, 3).astype(m.dtype)
        if m.shape == (None, 3, 3):  # covariances: positive definite
            return np.tile(np.eye(3) * 1e-4, (3, 1, 1)).astype(m.dtype)
        return np.zeros(shape, dtype=m.dtype)

    # pydantic strips the outer Annotated of a field into field_info.metadata
    for m in getattr(field_info, "metadata", None) or []:
        if isinstance(m, ArraySpec) and annotation is np.ndarray:
            return array(m)
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        base, *meta = args
        for m in meta:
            if isinstance(m, ArraySpec):
                return array(m)
        return sample_value(base, field_info, depth)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        return sample_value(non_none[0], field_info, depth) if non_none else None
    if origin is typing.Literal:
        return args[0]
    if origin in (list, tuple, set):
        if origin is tuple and args and args[-1] is not Ellipsis:
            return [sample_value(a, None, depth + 1) for a in args]
        return []
    if origin is dict:
        return {}
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return sample_model(annotation, depth + 1)
    if annotation is bool:
        return True
    if annotation is int:
        lo = _bound(field_info, "ge", "gt")
        return int(max(1, lo + 1 if lo is not None else 1))
    if annotation is float:
        lo = _bound(field_info, "ge", "gt")
        hi = _bound(field_info, "le", "lt")
        if lo is not None and hi is not None:
            return (lo + hi) / 2
        return float(lo + 1.0) if lo is not None else 0.5
    if annotation is str:
        return "x"
    if annotation is bytes:
        return b"x"
    return None


def _bound(field_info: Any, *names: str) -> float | None:
    for m in getattr(field_info, "metadata", []) or []:
        for n in names:
            v = getattr(m, n, None)
            if v is not None:
                return float(v)
    return None


def sample_model(cls: Any, depth: int = 0) -> dict[str, Any]:
    data: dict[str, Any] = {}
    for name, info in cls.model_fields.items():
        if not info.is_required():
            continue
        data[info.alias or name] = sample_value(info.annotation, info, depth) if depth < 6 else None
    return data


def fuzz_seeds(extra: list[bytes]) -> tuple[list[bytes], list[str]]:
    """One encoded valid message per type (those that could be built), plus ``extra``."""
    seeds: list[bytes] = []
    unbuilt: list[str] = []
    for name, cls in sorted(MESSAGE_TYPES.items()):
        try:
            msg = cls.model_validate(sample_model(cls))
            seeds.append(codec.encode(msg, source="fuzz"))
        except Exception:  # noqa: BLE001 - reported: the fuzz covers what it could build
            unbuilt.append(name)
    return seeds + extra, unbuilt


WRONG_VALUES: list[Any] = [
    None,
    True,
    -1,
    2**64,
    -(2**63) - 1,
    2**63,
    1e308,
    float("nan"),
    float("inf"),
    "",
    "x" * 5000,
    b"\x00\xff",
    [],
    [-1, 300, 2**40],
    {},
    {"type": "RobotState"},
    [[[[[]]]]],
]


def _deep(n: int) -> Any:
    v: Any = 0
    for _ in range(n):
        v = [v]
    return v


def mutate(seed: bytes, rng: random.Random, type_names: list[str]) -> bytes:
    """One mutated envelope (byte level or structure level)."""
    op = rng.randrange(12)
    if op == 0:  # flip bytes
        b = bytearray(seed)
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(b))
            b[i] = rng.randrange(256)
        return bytes(b)
    if op == 1:  # truncate
        return seed[: rng.randrange(len(seed))]
    if op == 2:  # raw deep nesting (msgpack fixarray of one, many times)
        return b"\x91" * rng.choice([100, 1000, 100_000]) + b"\xc0"
    obj = msgpack.unpackb(seed, raw=False, strict_map_key=False)
    payload = obj.get("payload", {})
    keys = list(payload) if isinstance(payload, dict) else []
    if op == 3 and keys:  # drop a field
        del payload[rng.choice(keys)]
    elif op == 4 and keys:  # rename a field
        k = rng.choice(keys)
        payload[k + rng.choice(["_", "X", ""]) + "z"] = payload.pop(k)
    elif op == 5 and keys:  # wrong type / out of range
        payload[rng.choice(keys)] = rng.choice(WRONG_VALUES)
    elif op == 6 and keys:  # deep nesting in a field
        payload[rng.choice(keys)] = _deep(rng.choice([40, 200, 400]))
    elif op == 7 and keys:  # an array as a list holding out-of-range values
        k = rng.choice(keys)
        v = payload[k]
        if isinstance(v, msgpack.ExtType):
            payload[k] = rng.choice([[-1, 2, 3], [256.0] * 7, [1e308] * 7, [[1, 2], [3]], ["a"] * 7])
        else:
            payload[k] = [-1] * 7
    elif op == 8 and keys:  # broken array header / body
        for k in keys:
            v = payload[k]
            if isinstance(v, msgpack.ExtType):
                data = bytearray(v.data)
                mode = rng.randrange(4)
                if mode == 0 and data:
                    data = data[: rng.randrange(len(data))]
                elif mode == 1:
                    data = bytearray(msgpack.packb(["float64", [2**40, 2**40]])) + data[10:]
                elif mode == 2:
                    data = bytearray(msgpack.packb(["object", [3]])) + b"\x00" * 24
                else:
                    data = bytearray(msgpack.packb(["uint8", [-3]]))
                payload[k] = msgpack.ExtType(rng.choice([1, 1, 2, 127]), bytes(data))
                break
    elif op == 9:  # another type's name
        obj["type"] = rng.choice(type_names + ["", "NoSuchType", "Message", "__class__"])
    elif op == 10:  # bad version / envelope fields
        field = rng.choice(["version", "id", "created", "source", "type"])
        obj[field] = rng.choice(WRONG_VALUES + [0, 2, 99, "1"])
    else:  # the payload itself replaced
        obj["payload"] = rng.choice(WRONG_VALUES + [_deep(300)])
    try:
        return msgpack.packb(obj, use_bin_type=True)
    except (ValueError, TypeError, OverflowError):
        return seed[::-1]  # not encodable as msgpack: reversed bytes are garbage too


def fuzz(n: int, extra_seeds: list[bytes], seed: int = 0) -> dict[str, Any]:
    seeds, unbuilt = fuzz_seeds(extra_seeds)
    types_seen = sorted({msgpack.unpackb(s, raw=False, strict_map_key=False)["type"] for s in seeds})
    rng = random.Random(seed)
    tried = rejected = accepted = 0
    escapes: dict[str, int] = {}
    examples: dict[str, str] = {}
    t0 = time.perf_counter()
    for i in range(n):
        data = mutate(seeds[i % len(seeds)], rng, types_seen)
        tried += 1
        try:
            codec.decode(data)
            accepted += 1
        except codec.DecodeError:
            rejected += 1
        except Exception as exc:  # noqa: BLE001 - this is what the fuzz counts
            name = type(exc).__name__
            escapes[name] = escapes.get(name, 0) + 1
            examples.setdefault(name, f"{str(exc)[:120]} (input {data[:60]!r})")
    return {
        "tried": tried,
        "rejected": rejected,
        "accepted": accepted,
        "escapes": sum(escapes.values()),
        "escape_types": escapes,
        "escape_examples": examples,
        "types": len(types_seen),
        "types_registered": len(MESSAGE_TYPES),
        "types_unbuilt": unbuilt,
        "seconds": time.perf_counter() - t0,
    }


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
        real = [] if obs is None else _real_seeds(obs)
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


def _real_seeds(obs: Any, per_type: int = 3) -> list[bytes]:
    """Real envelopes the stack published (re-encoded from what the observer decoded)."""
    by_type: dict[str, list[bytes]] = {}
    for s in obs.items:
        got = by_type.setdefault(s.type, [])
        if len(got) < per_type and isinstance(s.message, Message):
            try:
                got.append(codec.encode(s.message, source="real"))
            except Exception:  # noqa: BLE001 - a message that no longer encodes is skipped
                continue
    return [b for v in by_type.values() for b in v]


if __name__ == "__main__":
    raise SystemExit(main())
