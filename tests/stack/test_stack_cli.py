"""``skillweave router`` with client-mode sessions, ``bus echo``, ``up``, and the peer mesh surviving
the loss of the process that held the well-known port."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from shared.bus import ENV_CONFIG, ENV_PORT, Bus, free_port
from shared.eventlog import summarize
from shared.messages import RobotState
from tests.shared.procs import spawn_cli, spawn_peer, stop, wait_line


def state(i: int) -> RobotState:
    return RobotState(
        t_sim=float(i),
        q=np.arange(7.0),
        dq=np.zeros(7),
        tau=np.zeros(7),
        ee_pose=np.array([0.5, 0, 0.4, 0, 0, 0, 1.0]),
        gripper=0.5,
        mode="hold",
    )


def test_router_serves_client_mode_sessions_and_bus_echo_prints_them(tmp_path: Path, robot_id: str) -> None:
    port = free_port()
    conf = tmp_path / "client.json5"
    conf.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:' + str(port) + '"] },'
        " scouting: { multicast: { enabled: false } } }"
    )
    router = spawn_cli("router", "--listen", f"tcp/127.0.0.1:{port}")
    echo = None
    try:
        wait_line(router, "router", timeout=30)
        echo = spawn_cli(
            "--robot-id",
            robot_id,
            "bus",
            "echo",
            "robot/state",
            "--json",
            "--count",
            "4",
            env={ENV_CONFIG: str(conf)},
        )
        with Bus("cli", robot_id, config_file=str(conf), status_period=None) as bus:
            assert bus.session.info.routers_zid(), "client is not connected to the router"
            assert bus.wait_matching(bus.keys.robot_state, timeout=20)
            time.sleep(0.3)
            for i in range(3):
                bus.publish(bus.keys.robot_state, state(i))
            bus.publish_raw(bus.keys.robot_state, b"\x01garbage")
            assert echo.wait(timeout=20) == 0
        lines = [json.loads(ln) for ln in (echo.stdout.read() if echo.stdout else "").splitlines() if ln]
    finally:
        stop(router)
        if echo is not None:
            stop(echo)
    assert [ln["payload"]["t_sim"] for ln in lines[:3]] == [0.0, 1.0, 2.0]
    assert lines[0]["type"] == "RobotState" and lines[0]["key"] == f"sw/{robot_id}/robot/state"
    assert lines[0]["payload"]["q"] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert lines[3]["invalid"] == "decode" and "not a msgpack message" in lines[3]["error"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_up_starts_the_recorder_and_stops_it_cleanly(tmp_path: Path, robot_id: str, sig: int) -> None:
    up = spawn_cli("--robot-id", robot_id, "up", "--services", "recorder", cwd=tmp_path)
    try:
        wait_line(up, "recorder is up", timeout=40)
        wait_line(up, "[  recorder] recorder: recording", timeout=10)
        time.sleep(1.5)  # the recorder records its own 1 Hz status into a session file
    finally:
        code = stop(up, sig, timeout=20)
    out = up.stdout.read() if up.stdout else ""
    assert code == 0, out
    files = list((tmp_path / "recordings").glob("*_session.mcap"))
    assert len(files) == 1
    s = summarize(files[0])
    assert s["complete"], "the recorder did not close its file on shutdown"
    assert any(c["schema"] == "ServiceStatus" and c["messages"] >= 1 for c in s["channels"])


def test_up_rejects_unknown_services_and_dry_run_lists_commands(tmp_path: Path) -> None:
    bad = spawn_cli("up", "--services", "recorder,teleporter", cwd=tmp_path)
    assert bad.wait(timeout=30) == 2
    assert "unknown service(s) teleporter" in (bad.stdout.read() if bad.stdout else "")
    dry = spawn_cli("--robot-id", "x1", "up", "--dry-run", cwd=tmp_path)
    assert dry.wait(timeout=30) == 0
    assert "recorder: skillweave --robot-id x1 recorder" in (dry.stdout.read() if dry.stdout else "")


def test_mesh_survives_the_exit_of_the_well_known_port_holder(robot_id: str) -> None:
    env = {ENV_PORT: str(free_port())}  # a port no other process of this test session uses
    holder = spawn_peer("server", robot_id, env=env)  # first: takes the well-known port
    wait_line(holder, "ready")
    n = 300
    sub = spawn_peer("subscriber", robot_id, str(n), env=env)  # connects to the holder, listens elsewhere
    wait_line(sub, "ready")
    time.sleep(0.5)
    holder.kill()
    holder.wait()
    pub = spawn_peer("publisher", robot_id, str(n), "500", env=env)  # takes the port over; sub reconnects
    try:
        assert wait_line(pub, f"sent {n} in", timeout=60)
        assert wait_line(sub, "got", timeout=60) == f"got {n} True"
    finally:
        stop(pub)
        stop(sub)


def test_a_service_started_with_sigint_ignored_still_stops_on_ctrl_c(tmp_path: Path, robot_id: str) -> None:
    """A shell starts background jobs (``skillweave up &`` in a script, a CI runner) with SIGINT
    ignored and children inherit it: ``up``'s ordered stop (SIGINT) then reached no one and the
    services were killed after the grace period, files unclosed. Every command re-arms Ctrl-C."""
    import os
    import subprocess
    import sys

    from tests.shared.procs import REPO

    proc = subprocess.Popen(
        [sys.executable, "-m", "shared.cli", "--robot-id", robot_id, "recorder", "--dir", str(tmp_path)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=REPO,
        env={**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(REPO)},
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),  # as a background job
    )
    try:
        wait_line(proc, "recorder: recording", timeout=40)
        t0 = time.monotonic()
        code = stop(proc, signal.SIGINT, timeout=10)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 0, f"exit {code}: SIGINT did not stop a service started with SIGINT ignored"
    assert took < 5.0, f"stopped {took:.1f} s after SIGINT"
