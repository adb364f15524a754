"""The fault matrix: kill -9 each service during an execution and during a demonstration.

Against one real ``skillweave up`` stack (module fixture, ``conftest.py``), each scenario
starts an activity over the bus, SIGKILLs one service's process in the middle of it and then
measures, as the issue asks (issue 11, "What it must show"):

- **the rest keeps working** — every other service still answers its verb, and the robot's
  state stream has no gap over 1 s (unless the robot is the one killed);
- **the robot holds** — when the commander dies (the agent here: the execution names it as
  its commander, as ``agent/say`` does) the execution is aborted and the hand drifts at most
  5 mm in the 1 s that follows; after any other fault the motion ends (finished, or stopped
  by us) and the hand drifts at most 2 mm over the next 1 s; a restarted robot holds still and
  does not resume the execution it was killed in;
- **what is lost** — envelopes the observer saw but no recording holds, by envelope id: at
  most 1 s of ``RobotState`` before a recorder kill (what was not yet flushed), none for any
  other kill; no event is lost outside the recorder's own outage;
- **the episode is closed or resumed** — per ``skillweave recordings list --json``: closed
  with the outcome its ``EpisodeStopped`` gave; closed as ``interrupted`` when the robot (its
  producer) died; resumed into a file that is then closed when the recorder died; the files of
  episodes that finished before the fault are unchanged;
- **the skill library verifies** — same bytes as before, every skill loads;
- **the supervisor restarts the service** within 20 s and it answers its verb again within
  120 s (``ready_s``: kill to first answer), and ``up``'s log says it restarted it.

Every check runs and all failures are reported together; a scenario whose service was not
restarted hands the next one a fresh stack.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from typing import Any

import pytest

from shared.messages import ExecuteReply, ExecuteRequest, Reply, StopRequest, TeachRequest
from tests.faults.conftest import FIGURES
from tests.faults.harness import (
    SERVICES,
    STATE_PERIOD,
    FaultStack,
    HealthWatch,
    Kill,
    drift_mm,
    library_digest,
    max_gap_s,
    there_and_back,
    verify_library,
)

pytestmark = pytest.mark.slow

#: seconds the supervisor may take to start a new process after a crash (back-off included)
RESTART_WITHIN = 20.0
#: seconds from the kill until the restarted service answers its verb (perception is ~20 s idle)
READY_WITHIN = 120.0
#: mm the hand may move in the 1 s after the commander died (it was moving at ~5 cm/s)
COMMANDER_LOST_DRIFT_MM = 5.0
#: mm the hand may move in 1 s once a motion has ended
HOLD_DRIFT_MM = 2.0
#: seconds of RobotState a recorder kill may lose before the kill (the writer flushes every 0.5 s)
STATE_LOSS_S = 1.0
#: seconds before a robot kill whose states may be in flight when it dies (reach the observer, not
#: the recorder)
IN_FLIGHT_S = 0.5
#: seconds an execution lasts (the recorder case runs longer and is stopped once it is back)
EXECUTION_S = 4.0
LONG_EXECUTION_S = 30.0

SCENARIOS = [(a, s) for a in ("execution", "teaching") for s in SERVICES]


@dataclass
class Scenario:
    """What one kill scenario saw, and what went wrong (all checks run before the verdict)."""

    activity: str
    service: str
    stack: FaultStack
    problems: list[str] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)

    def check(self, ok: bool, text: str) -> bool:
        if not ok:
            self.problems.append(text)
        return ok


def ensure_ready(stack: FaultStack) -> None:
    """Every service has a live process that answers; otherwise a fresh stack (a previous
    scenario's service was not restarted: that scenario already failed for it)."""
    pids = stack.pids()
    if all(s in pids for s in stack.services):
        # only processes that have not answered since they started need asking (saves ~3 s a
        # scenario); one that is still coming up from the last scenario gets a minute
        if all(stack.wait_ready(s, timeout=60.0) is not None for s in stack.unconfirmed()):
            return
    stack.restart_stack()
    startup = stack.wait_all_ready(timeout=180)
    missing = [s for s, t in startup.items() if t is None]
    assert not missing, f"a fresh stack is not ready in 180 s: {missing}\n{stack.log_text(tail=60)}"


def wait_restart(sc: Scenario, kill: Kill) -> float | None:
    """Kill → restarted and answering; the seconds it took (None: it did not come back)."""
    stack = sc.stack
    new_pid = stack.wait_new_pid(kill.service, kill.pid, RESTART_WITHIN)
    sc.figures["restarted"] = new_pid is not None
    if not sc.check(
        new_pid is not None,
        f"the supervisor did not restart {kill.service} within {RESTART_WITHIN:.0f} s of kill -9 "
        f"(up's log:\n{stack.log_text(tail=15)})",
    ):
        return None
    left = READY_WITHIN - (time.time() - kill.at)
    watch = HealthWatch()
    waited = stack.wait_ready(kill.service, timeout=max(1.0, left), watch=watch)
    if not sc.check(
        waited is not None, f"{kill.service} restarted but did not answer within {READY_WITHIN} s"
    ):
        return None
    ready_s = time.time() - kill.at
    sc.figures["ready_s"] = round(ready_s, 2)
    health = stack.health(kill.service)
    if health is not None:  # the bus has a health verb: it must agree with the service's verbs
        sc.check(
            all(health), f"{kill.service} answers its verb but its health says (ready, healthy) = {health}"
        )
        early = watch.failures_after_health
        sc.figures["health_early"] = len(early)
        sc.check(
            not early,
            f"{kill.service}'s health said ready, then {len(early)} probe(s) of its verb failed: {early[:3]}",
        )
    log_tail = stack.log_text()
    restart_lines = [
        ln for ln in log_tail.splitlines() if kill.service in ln and re.search(r"restart", ln, re.IGNORECASE)
    ]
    sc.check(bool(restart_lines), f"up's log does not say that it restarted {kill.service}")
    return ready_s


def others_keep_working(sc: Scenario, kill: Kill) -> None:
    stack = sc.stack
    answers = {s: stack.probe(s) for s in stack.services if s != kill.service}
    failed = {
        s: p.error or "ok=False"
        for s, p in answers.items()
        # robot, recorder, skills must answer ok; perception and the agent must answer (their
        # reply may be an error that names the dead peer, e.g. "I cannot see the table")
        if not p.answered or (not p.ok and s in ("robot", "recorder", "skills"))
    }
    sc.figures["others_ok"] = not failed
    sc.check(not failed, f"after kill -9 of {kill.service}, these stopped answering: {failed}")


def measure_hold(sc: Scenario, t0: float, limit_mm: float, what: str) -> None:
    """The hand's drift over the 1 s of states created after ``t0``."""
    obs = sc.stack.observer
    assert obs is not None
    time.sleep(max(0.0, t0 + 1.3 - time.time()))
    states = obs.states_between(t0, t0 + 1.0)
    drift = drift_mm(states)
    sc.figures["drift_mm"] = round(drift, 2)
    sc.check(len(states) >= 20, f"{what}: only {len(states)} states in the 1 s after it (expected ~100)")
    sc.check(drift <= limit_mm, f"{what}: the hand moved {drift:.1f} mm in 1 s (limit {limit_mm} mm)")


def check_robot_restarted_holding(sc: Scenario, since: float, execution_id: str | None) -> None:
    """A restarted robot holds still and does not pick up the motion it was killed in."""
    obs = sc.stack.observer
    assert obs is not None
    # created after the kill: the new process's (the old one's last states may still be arriving)
    first = obs.wait_for(lambda s: s.type == "RobotState" and s.created > since, timeout=10.0, since=since)
    if not sc.check(first is not None, "no RobotState from the restarted robot"):
        return
    assert first is not None
    time.sleep(1.3)
    states = obs.states_between(first.created, first.created + 1.0)
    modes = {s.message.mode for s in states}  # type: ignore[attr-defined]
    ex_ids = {s.message.execution_id for s in states}  # type: ignore[attr-defined]
    drift = drift_mm(states)
    sc.figures["drift_mm"] = round(drift, 2)
    sc.check(modes <= {"hold"}, f"the restarted robot is in mode(s) {modes}, not hold")
    sc.check(ex_ids <= {None}, f"the restarted robot runs execution(s) {ex_ids} (killed in {execution_id})")
    sc.check(drift <= HOLD_DRIFT_MM, f"the restarted robot moved {drift:.1f} mm in its first 1 s")


def check_recordings(
    sc: Scenario,
    kill: Kill,
    t_begin: float,
    episode_id: str | None,
    closed_before: dict[str, dict[str, Any]],
    outage_end: float | None,
) -> None:
    """What the recordings hold after the fault: losses, the episode's files, older files."""
    stack = sc.stack
    obs = stack.observer
    assert obs is not None
    time.sleep(1.5)  # the recorder flushes every 0.5 s: what it got is on disk by now
    t_end = time.time() - 1.0
    recorded = stack.recorded_ids(since=t_begin - 5.0)
    seen = [s for s in obs.between(t_begin, t_end) if s.key.startswith(f"sw/{stack.robot_id}/")]
    lost = [s for s in seen if s.id not in recorded]
    lost_states = [s for s in lost if s.type == "RobotState"]
    lost_events = [s for s in lost if "/events/" in s.key]
    if kill.service == "recorder":
        before = [s for s in lost_states if s.received < kill.at]
        loss_s = kill.at - min(s.received for s in before) if before else 0.0
        sc.figures["states_lost_s"] = round(loss_s, 3)
        sc.check(
            loss_s <= STATE_LOSS_S,
            f"the recorder kill lost {loss_s:.2f} s of RobotState sent before it (limit {STATE_LOSS_S} s)",
        )
        after = [s for s in seen if s.type == "RobotState" and s.received >= kill.at and s.id in recorded]
        outage = (min(s.received for s in after) - kill.at) if after else float("inf")
        sc.figures["outage_s"] = round(outage, 2)
        sc.check(after != [], "no RobotState after the recorder kill was recorded (nothing resumed)")
        # events the observer got while no recorder ran are the outage's; every other one counts
        window_end = outage_end if outage_end is not None else t_end
        counted = [s for s in lost_events if not (kill.at - STATE_LOSS_S <= s.received < window_end)]
        sc.figures["events_lost_in_outage"] = len(lost_events) - len(counted)
    else:
        loss_s = len(lost_states) * STATE_PERIOD
        sc.figures["states_lost_s"] = round(loss_s, 3)
        if kill.service == "robot":
            # what the robot was sending as it died may reach one peer and not another (each
            # has its own socket): in flight, not lost by the recorder; the bound applies
            in_flight = [s for s in lost_states if s.created >= kill.at - IN_FLIGHT_S]
            sc.figures["states_in_flight"] = len(in_flight)
            lost_states = [s for s in lost_states if s.created < kill.at - IN_FLIGHT_S]
            sc.check(
                loss_s <= STATE_LOSS_S,
                f"{loss_s:.2f} s of the dying robot's states are in no recording (limit {STATE_LOSS_S} s)",
            )
        sc.check(
            not lost_states,
            f"{len(lost_states)} RobotState seen on the bus are in no recording ({loss_s:.2f} s of state)",
        )
        counted = lost_events
    sc.figures["events_lost"] = len(counted)
    sc.figures["messages_lost"] = len(lost)
    sc.check(
        not counted,
        f"{len(counted)} event(s) on the bus are in no recording: "
        + ", ".join(sorted({s.type for s in counted})),
    )

    listing = stack.recordings_list()
    by_path = {e["path"]: e for e in listing}
    changed = [
        p
        for p, e in closed_before.items()
        if p not in by_path or not by_path[p]["complete"] or by_path[p]["messages"] != e["messages"]
    ]
    sc.check(not changed, f"files of episodes closed before the fault changed: {changed}")
    if episode_id is None:
        return
    files = [e for e in listing if e["episode_id"] == episode_id]
    closed = [e for e in files if e["complete"]]
    sc.figures["episode"] = (
        "closed" if closed and len(files) == 1 else ("resumed" if closed else "open")
    ) + f" ({len(files)} file{'s' if len(files) != 1 else ''})"
    if not sc.check(bool(closed), f"episode {episode_id} has no closed file: {files}"):
        return
    from shared.eventlog import summarize

    outcomes = [summarize(e["path"]).get("end", {}).get("outcome") for e in closed]
    if kill.service == "robot":
        sc.check(
            "interrupted" in outcomes,
            f"the robot died in episode {episode_id}: its file must be closed as interrupted, got {outcomes}",
        )
    else:
        stopped = obs.event("EpisodeStopped", timeout=0.0, since=t_begin, episode_id=episode_id)
        want = stopped.message.outcome if stopped is not None else None  # type: ignore[attr-defined]
        sc.check(want in outcomes, f"episode {episode_id} closed as {outcomes}, EpisodeStopped said {want}")
    if kill.service == "recorder":
        sc.check(len(files) >= 2, f"the recorder restarted mid-episode but did not resume {episode_id}")


def run_execution(sc: Scenario) -> None:
    stack, service = sc.stack, sc.service
    bus, obs = stack.bus, stack.observer
    assert bus is not None and obs is not None
    start = obs.latest_state().ee_pose
    duration = LONG_EXECUTION_S if service == "recorder" else EXECUTION_S
    # the agent is the commander of what it executes (agent/say): killing it is losing the commander
    commander = "agent" if service == "agent" else bus.service
    req = ExecuteRequest(trajectory=there_and_back(start, duration), commander=commander, skill=None)
    closed_before = {e["path"]: e for e in stack.recordings_list() if e["complete"]}
    t_begin = time.time()
    reply = bus.get(bus.keys.robot_execute, req, ExecuteReply, timeout=15.0, raise_on_error=False)
    assert reply.ok, f"the robot refused the test's execution: {reply.error} {reply.reasons}"
    ex_id = reply.execution_id or req.execution_id
    started = obs.event("ExecutionStarted", timeout=10.0, since=t_begin, execution_id=ex_id)
    assert started is not None, "no ExecutionStarted for an accepted execution"
    episode_id = f"exec_{ex_id}"
    time.sleep(1.0)
    kill = stack.kill(service)
    others_keep_working(sc, kill)
    if service != "robot":
        gap = max_gap_s(obs.states_between(kill.at - 0.5, kill.at + 1.5))
        sc.figures["state_gap_s"] = round(gap, 3)
        sc.check(gap <= 1.0, f"the robot's state stream stopped for {gap:.2f} s after kill -9 of {service}")

    outage_end = None
    if service == "agent":
        aborted = obs.event("ExecutionAborted", timeout=10.0, since=kill.at, execution_id=ex_id)
        if sc.check(aborted is not None, "the commander (agent) died but the execution was not aborted"):
            assert aborted is not None
            sc.figures["abort_after_s"] = round(aborted.created - kill.at, 2)
            measure_hold(sc, aborted.created, COMMANDER_LOST_DRIFT_MM, "commander lost")
        ready = wait_restart(sc, kill)
    elif service == "robot":
        ready = wait_restart(sc, kill)
        if ready is not None:
            check_robot_restarted_holding(sc, kill.at, ex_id)
        # the recorder closes the episode of a producer that is gone
        deadline = time.time() + 15.0
        while time.time() < deadline:
            if any(e["complete"] for e in stack.recordings_list() if e["episode_id"] == episode_id):
                break
            time.sleep(0.5)
    else:
        if service == "recorder":
            ready = wait_restart(sc, kill)
            outage_end = time.time()
            time.sleep(1.0)
            bus.get(bus.keys.robot_stop, StopRequest(source=bus.service), Reply, timeout=5.0)
        else:
            ready = wait_restart(sc, kill)
        end = obs.wait_for(
            lambda s: (
                s.type in ("ExecutionFinished", "ExecutionAborted")
                and getattr(s.message, "execution_id", None) == ex_id
            ),
            timeout=duration + 15.0,
            since=t_begin,
        )
        if sc.check(end is not None, f"execution {ex_id} never ended after kill -9 of {service}"):
            assert end is not None
            if service != "recorder":
                sc.check(
                    end.type == "ExecutionFinished",
                    f"the execution did not finish after kill -9 of {service} (a peer, not its commander): "
                    f"{end.type} {getattr(end.message, 'reason', '')}",
                )
            measure_hold(sc, end.created + 0.2, HOLD_DRIFT_MM, f"after {end.type}")
        obs.event("EpisodeStopped", timeout=5.0, since=t_begin, episode_id=episode_id)
    del ready
    check_recordings(sc, kill, t_begin, episode_id, closed_before, outage_end)


def run_teaching(sc: Scenario, seed: int) -> None:
    stack, service = sc.stack, sc.service
    bus, obs = stack.bus, stack.observer
    assert bus is not None and obs is not None
    closed_before = {e["path"]: e for e in stack.recordings_list() if e["complete"]}
    t_begin = time.time()
    req = TeachRequest(verb="run", task="grasp_and_place", demos=1, seed=seed)
    reply = bus.get(bus.keys.robot_teach, req, Reply, timeout=15.0, raise_on_error=False)
    assert reply.ok, f"the robot refused the demonstration: {reply.error}"
    started = obs.wait_for(
        lambda s: s.type == "EpisodeStarted" and getattr(s.message, "kind", "") == "demonstration",
        timeout=40.0,
        since=t_begin,
    )
    assert started is not None, "no demonstration episode started"
    episode_id = str(started.message.episode_id)  # type: ignore[attr-defined]
    time.sleep(2.0)  # the teacher is moving the arm
    kill = stack.kill(service)
    others_keep_working(sc, kill)
    if service != "robot":
        gap = max_gap_s(obs.states_between(kill.at - 0.5, kill.at + 1.5))
        sc.figures["state_gap_s"] = round(gap, 3)
        sc.check(gap <= 1.0, f"the robot's state stream stopped for {gap:.2f} s after kill -9 of {service}")
    outage_end = None
    if service == "robot":
        ready = wait_restart(sc, kill)
        if ready is not None:
            check_robot_restarted_holding(sc, kill.at, None)
        deadline = time.time() + 15.0
        while time.time() < deadline:
            if any(e["complete"] for e in stack.recordings_list() if e["episode_id"] == episode_id):
                break
            time.sleep(0.5)
    else:
        ready = wait_restart(sc, kill)
        if service == "recorder":
            outage_end = time.time() if ready is not None else None
        stopped = obs.event("EpisodeStopped", timeout=60.0, since=t_begin, episode_id=episode_id)
        if sc.check(
            stopped is not None, f"demonstration {episode_id} never ended after kill -9 of {service}"
        ):
            assert stopped is not None
            demo = obs.event("DemonstrationRecorded", timeout=2.0, since=t_begin, episode_id=episode_id)
            sc.check(
                demo is not None, f"no DemonstrationRecorded for {episode_id} after kill -9 of {service}"
            )
            measure_hold(sc, stopped.created + 0.2, HOLD_DRIFT_MM, "after the demonstration")
    del ready
    check_recordings(sc, kill, t_begin, episode_id, closed_before, outage_end)
    if service != "robot":
        from shared.eventlog import load_demonstrations

        demos = load_demonstrations(stack.workdir / "recordings", task="grasp_and_place")
        sc.check(
            any(d.episode_id == episode_id for d in demos),
            f"the demonstration {episode_id} cannot be loaded from the recordings (retrain would miss it)",
        )


@pytest.mark.parametrize(("activity", "service"), SCENARIOS, ids=[f"{a}-{s}" for a, s in SCENARIOS])
def test_kill_9_during(stack: FaultStack, activity: str, service: str) -> None:
    ensure_ready(stack)
    sc = Scenario(activity, service, stack)
    library = stack.workdir / "skills"
    digest = library_digest(library)
    try:
        if activity == "execution":
            run_execution(sc)
        else:
            run_teaching(sc, seed=SCENARIOS.index((activity, service)))
    finally:
        FIGURES[f"{activity}-{service}"] = sc.figures
    problems = verify_library(library)
    sc.check(not problems, f"the skill library does not verify: {problems}")
    sc.check(library_digest(library) == digest, "the skill library's files changed")
    assert not sc.problems, f"kill -9 {service} during {activity}:\n- " + "\n- ".join(sc.problems)
