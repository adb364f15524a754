"""``skillweave up`` keeps the stack running: restarts with back-off, the status table, stopping.

The Supervisor tests use tiny Python children (no bus) so the timing of the back-off is
measured, not the services' start-up; the end-to-end test runs ``skillweave up`` with two
real services, kills each child with SIGKILL and measures how long each takes to be ready
again.
"""

from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from services.stack.supervisor import RestartPolicy, Supervisor, describe_exit
from tests.shared.procs import LineReader, spawn_cli, stop


def child_cmd(code: str) -> list[str]:
    return [sys.executable, "-c", code]


CRASH = child_cmd("import sys; sys.exit(3)")
SLEEP = child_cmd("import time; time.sleep(120)")


def run_for(sup: Supervisor, seconds: float, until: object = None) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        sup.tick()
        if callable(until) and until():
            return
        time.sleep(0.02)


class RecordingSupervisor(Supervisor):
    """A Supervisor that notes the monotonic time of every spawn (what the test measures)."""

    spawned: dict[str, list[float]]

    def _spawn(self, name: str, cmd: list[str]) -> tuple[subprocess.Popen[bytes], threading.Thread]:
        self.__dict__.setdefault("spawned", {}).setdefault(name, []).append(time.monotonic())
        return super()._spawn(name, cmd)


def test_a_crash_loop_backs_off_doubling_to_the_cap_and_the_rest_keeps_running() -> None:
    out = io.StringIO()
    policy = RestartPolicy(backoff_s=0.2, backoff_max_s=0.8, reset_after_s=30.0)
    sup = RecordingSupervisor(out=out, policy=policy)
    try:
        sup.start("sleeper", [], cmd=SLEEP, token=False)
        crasher = sup.start("crasher", [], cmd=CRASH, token=False)
        run_for(sup, 30.0, until=lambda: crasher.restarts >= 5)
        assert crasher.restarts >= 5, out.getvalue()
        assert crasher.restart_delays[:5] == [0.2, 0.4, 0.8, 0.8, 0.8]
        starts = sup.spawned["crasher"]
        gaps = [b - a for a, b in zip(starts, starts[1:], strict=False)]
        # each gap = the crash (python start-up + exit) + the delay: never shorter than the delay
        assert all(g >= d - 0.02 for g, d in zip(gaps, crasher.restart_delays, strict=False)), gaps
        assert gaps[2] > gaps[0] + 0.3  # the intervals grow (0.2 s -> 0.8 s of delay)
        sleeper = sup.children["sleeper"]
        assert sleeper.proc.poll() is None and sleeper.restarts == 0 and sleeper.state == "running"
        text = out.getvalue()
        assert "crasher (pid" in text and "exited with code 3" in text and "restart 1 in 0.2 s" in text
        # the status table is printed on each change and shows the count and the last exit
        rows = [ln for ln in text.splitlines() if ln.startswith("[    status] crasher")]
        assert any(re.search(r"crasher\s+(\d+|-)\s+\w+\s+[1-9]\d*\s+code 3$", r) for r in rows), rows
    finally:
        sup.stop(grace=5)
    assert sup.children["sleeper"].state == "stopped" and sup.children["crasher"].state == "stopped"


def test_a_run_that_stayed_up_resets_the_back_off() -> None:
    sup = Supervisor(out=io.StringIO(), policy=RestartPolicy(backoff_s=0.2, reset_after_s=0.6))
    try:
        flaky = sup.start(
            "flaky", [], cmd=child_cmd("import sys, time; time.sleep(0.8); sys.exit(1)"), token=False
        )
        run_for(sup, 20.0, until=lambda: flaky.restarts >= 3)
    finally:
        sup.stop(grace=5)
    assert flaky.restarts >= 3 and flaky.restart_delays[:3] == [0.2, 0.2, 0.2]  # no doubling


@pytest.mark.parametrize(
    ("policy", "cmd", "restarts", "gave_up"),
    [
        (RestartPolicy(), child_cmd("pass"), 0, False),  # exit 0: finished on purpose
        (RestartPolicy(mode="no"), CRASH, 0, False),
        (RestartPolicy(mode="on-failure", max_restarts=2, backoff_s=0.05), CRASH, 2, True),
        (RestartPolicy(mode="unless-stopped", max_restarts=1, backoff_s=0.05), CRASH, 1, True),
    ],
    ids=["exit-0", "no", "on-failure-2", "unless-stopped-max-1"],
)
def test_what_is_not_restarted(policy: RestartPolicy, cmd: list[str], restarts: int, gave_up: bool) -> None:
    sup = Supervisor(out=io.StringIO(), policy=policy)
    child = sup.start("svc", [], cmd=cmd, token=False)
    run_for(sup, 20.0, until=sup.settled)
    assert sup.settled() and child.state == "stopped"
    assert child.restarts == restarts and child.gave_up == gave_up
    assert (sup.failed() == ["svc"]) == (cmd is CRASH)


def test_stopping_cancels_a_pending_restart() -> None:
    sup = Supervisor(out=io.StringIO(), policy=RestartPolicy(backoff_s=5.0, backoff_max_s=5.0))
    child = sup.start("svc", [], cmd=CRASH, token=False)
    run_for(sup, 10.0, until=lambda: child.state == "restarting")
    assert child.state == "restarting"
    sup.stop(grace=2)
    run_for(sup, 0.5)
    assert child.state == "stopped" and child.restarts == 0


def test_bad_policies_are_refused_and_exits_are_described() -> None:
    for kw in ({"mode": "always"}, {"max_restarts": -1}, {"backoff_s": 0.0}, {"backoff_s": 40.0}):
        with pytest.raises(ValueError):
            RestartPolicy(**kw)  # type: ignore[arg-type]
    assert describe_exit(-9) == "SIGKILL" and describe_exit(1) == "code 1"


def wait_for(reader: LineReader, match: Callable[[str], bool], timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        hits = [ln for ln in list(reader.lines) if match(ln)]
        if hits:
            return hits[0]
        time.sleep(0.05)
    raise AssertionError("no such line; output:\n" + reader.text()[-3000:])


def table(lines: list[str], service: str) -> list[tuple[str, str, int, str]]:
    """(pid, state, restarts, last exit) of each status-table row printed for ``service``."""
    rows = []
    for ln in lines:
        m = re.match(rf"\[    status\] {service}\s+(\d+|-)\s+(\w+)\s+(\d+)\s+(.+)$", ln)
        if m:
            rows.append((m[1], m[2], int(m[3]), m[4].strip()))
    return rows


def test_the_status_table_lists_every_service_with_its_state_in_aligned_columns() -> None:
    """One service in each state; the table (drawn with rich) has one row per service, its pid
    while it runs ("-" once it exited), its state, restarts and last exit, each column at the
    header's offset."""
    out = io.StringIO()
    sup = Supervisor(out=out, policy=RestartPolicy(backoff_s=20.0, backoff_max_s=20.0))
    try:
        router = sup.start("router", [], cmd=SLEEP, token=False)  # no token: running
        recorder = sup.start("recorder", [], cmd=SLEEP)  # its token seen: ready
        robot = sup.start("robot", [], cmd=SLEEP)  # no token yet: starting
        skills = sup.start("skills", [], cmd=CRASH)  # crashed, waiting out its back-off
        agent = sup.start("agent", [], cmd=child_cmd("pass"))  # exit 0: finished, stopped
        sup.on_alive("recorder", True)
        run_for(sup, 20.0, until=lambda: skills.state == "restarting" and agent.state == "stopped")
        start = len(out.getvalue())
        sup.print_table(force=True)
        printed = out.getvalue()[start:].splitlines()
        assert all(ln.startswith("[    status] ") for ln in printed), printed
        head, *rows = (ln.removeprefix("[    status] ") for ln in printed)
        assert head.split() == ["service", "pid", "state", "restarts", "last", "exit"], printed
        want = {
            "router": (str(router.pid), "running", 0, "-"),
            "recorder": (str(recorder.pid), "ready", 0, "-"),
            "robot": (str(robot.pid), "starting", 0, "-"),
            "skills": ("-", "restarting", 0, "code 3"),
            "agent": ("-", "stopped", 0, "code 0"),
        }
        assert {name: table(printed, name) for name in want} == {n: [w] for n, w in want.items()}, printed
        assert [r.split()[0] for r in rows] == list(want)  # one row each, in start order
        state_at, exit_at = head.index("state"), head.index("last exit")
        for row, (_, state, _, last) in zip(rows, want.values(), strict=True):
            assert row[state_at:].split()[0] == state and row[exit_at:] == last, printed
    finally:
        sup.stop(grace=5)


@pytest.mark.slow
def test_up_restarts_each_killed_service_until_ready_and_ctrl_c_stops_in_order(
    tmp_path: Path, robot_id: str
) -> None:
    services = ["recorder", "skills"]
    (tmp_path / "skills").mkdir()
    up = spawn_cli("--robot-id", robot_id, "up", "--services", ",".join(services), cwd=tmp_path)
    reader = LineReader(up)
    ready_again: dict[str, float] = {}
    try:
        pids = {}
        for name in services:
            reader.wait_for(f"{name} is up: ready (pid", timeout=90)
            started = re.search(r"pid (\d+)", reader.wait_for(f"started {name}:"))
            assert started
            pids[name] = int(started[1])
        for name in services:
            t0 = time.monotonic()
            os.kill(pids[name], signal.SIGKILL)
            reader.wait_for(f"{name} (pid {pids[name]}) exited with SIGKILL", timeout=15)
            again = f"{name} is up: ready"
            line = wait_for(reader, lambda ln: again in ln and "restart 1)" in ln, 90)  # noqa: B023
            ready_again[name] = time.monotonic() - t0
            new_pid = re.search(r"pid (\d+)", line)
            assert new_pid and int(new_pid[1]) != pids[name]
        time.sleep(0.5)
    finally:
        code = stop(up, signal.SIGINT, timeout=30)
    lines = reader.lines
    text = "\n".join(lines)
    assert code == 0, text[-3000:]
    print("time to ready after SIGKILL:", {k: round(v, 2) for k, v in ready_again.items()})
    for name in services:
        rows = table(lines, name)
        assert "ready" in [r[1] for r in rows if r[2] == 1], rows  # ready again after its restart
        assert rows[-1][1:] == ("stopped", 1, "code 0"), rows  # the restarted process stopped cleanly
        assert any(r[3] == "SIGKILL" for r in rows)
        assert ready_again[name] < 60.0
    # Ctrl-C: SIGINT in reverse start order, nothing restarted after it
    assert "stopping skills, recorder (SIGINT, reverse start order)" in text
    after = text[text.index("stopping skills, recorder") :]
    assert "restarted" not in after and "restart 2" not in text


def test_the_demo_mode_logs_to_files_removes_variables_and_stops_one_by_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What the demo needs of the supervisor: a log file per child, a variable removed from the
    children's environment, and a stop that signals the next child only once the last one ended
    (each child here takes 0.4 s to end after SIGINT and writes when it got the signal)."""
    monkeypatch.setenv("ZENOH_CONFIG", "/somewhere/else.json5")
    code = (
        "import os, signal, sys, time\n"
        "env = os.environ.get\n"
        "print('zenoh', env('ZENOH_CONFIG'), 'port', env('SKILLWEAVE_BUS_PORT'), flush=True)\n"
        "def bye(*_):\n"
        "    print('sigint', time.time(), flush=True); time.sleep(0.4)\n"
        "    print('ended', time.time(), flush=True)\n"
        "    sys.exit(0)\n"
        "signal.signal(signal.SIGINT, bye)\n"
        "time.sleep(60)\n"
    )
    out = io.StringIO()
    sup = Supervisor(
        out=out,
        policy=RestartPolicy(mode="no"),
        env={"ZENOH_CONFIG": None, "SKILLWEAVE_BUS_PORT": "17447"},
        log_dir=tmp_path / "logs",
    )
    for name in ("first", "second", "third"):
        sup.start(name, [], cmd=child_cmd(code), token=False)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not all(sup.log_tail(n) for n in sup.children):
        time.sleep(0.05)
    assert sup.exited() == []
    sup.stop(grace=10, one_by_one=True)
    assert sup.exit_codes() == {"first": 0, "second": 0, "third": 0}
    times = {}
    for name in ("first", "second", "third"):
        lines = sup.log_tail(name).splitlines()
        assert lines[0] == "zenoh None port 17447"  # removed, and set
        got = dict(ln.split() for ln in lines[1:])
        times[name] = (float(got["sigint"]), float(got["ended"]))
    # reverse start order, and each SIGINT after the previous child ended
    assert times["third"][1] <= times["second"][0] and times["second"][1] <= times["first"][0]
    assert sup.exited() == ["first", "second", "third"]
    assert "[    status] first" in out.getvalue()  # its own lines and the table stay in `out`
