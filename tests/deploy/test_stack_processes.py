"""compose.yaml without Docker: every service's command as a local process, through the ACL router.

Each process gets what its container would get — its own client config (endpoint moved to this
test's router), ``SKILLWEAVE_ROBOT_ID``, ``MUJOCO_GL=egl``, a working directory with ``skills/``
and ``recordings/`` — and must become healthy by the compose healthcheck's own command.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import pytest
import yaml
import zenoh

from services.stack.up import command_available
from shared.bus import Bus, NoResponder, free_port
from shared.messages import Reply, StopRequest

REPO = Path(__file__).resolve().parents[2]
ZENOH_DIR = REPO / "config" / "zenoh"


@pytest.mark.slow
def test_every_compose_service_runs_and_turns_healthy_under_the_acl(tmp_path: Path) -> None:
    compose: dict[str, Any] = yaml.safe_load((REPO / "compose.yaml").read_text())
    # the processes, not the router nor the one-shot volume-init (a chown, run as root)
    apps = {
        name: svc
        for name, svc in compose["services"].items()
        if name != "router" and svc.get("restart") != "no"
    }
    port = free_port()
    conf = zenoh.Config.from_file(str(ZENOH_DIR / "router.json5"))
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(ZENOH_DIR / "users.txt")))
    router = zenoh.open(conf)
    rid = "stack" + uuid.uuid4().hex[:6]
    workdir = tmp_path / "app"
    (workdir / "skills").mkdir(parents=True)
    (workdir / "recordings").mkdir()
    configs: dict[str, Path] = {}
    for name in [*apps, "cli"]:
        text = (ZENOH_DIR / "clients" / f"{name}.json5").read_text()
        text = text.replace('["tcp/router:7447", "tcp/127.0.0.1:7447"]', f'["tcp/127.0.0.1:{port}"]')
        configs[name] = tmp_path / f"{name}.json5"
        configs[name].write_text(text)

    def env_for(name: str) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("SKILLWEAVE_")}
        env.update({str(k): str(v) for k, v in apps[name]["environment"].items() if k != "ZENOH_CONFIG"})
        env.update(SKILLWEAVE_ROBOT_ID=rid, ZENOH_CONFIG=str(configs[name]), PYTHONPATH=str(REPO))
        return env

    # the viewer's fixed ports could be taken on a shared machine: same command, free ports
    if "viewer" in apps:
        cmd = list(apps["viewer"]["command"])
        for flag in ("--web-port", "--grpc-port"):
            if flag in cmd:
                cmd[cmd.index(flag) + 1] = str(free_port())
        apps["viewer"] = {**apps["viewer"], "command": cmd}
    missing = [name for name, svc in apps.items() if not command_available(svc["command"])]
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, Path] = {}
    healthy: set[str] = set()
    try:
        for name, svc in apps.items():
            if name in missing:
                continue
            logs[name] = tmp_path / f"{name}.log"
            procs[name] = subprocess.Popen(
                [sys.executable, "-m", "shared.cli", *svc["command"]],
                cwd=workdir,
                env=env_for(name),
                stdout=logs[name].open("wb"),
                stderr=subprocess.STDOUT,
            )
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and len(healthy) < len(procs):
            for name in procs:
                if name in healthy:
                    continue
                assert procs[name].poll() is None, f"{name} exited:\n{logs[name].read_text()[-3000:]}"
                probe = apps[name]["healthcheck"]["test"][1:]  # ["skillweave", "health", name, ...]
                r = subprocess.run(
                    [sys.executable, "-m", "shared.cli", *probe[1:]],
                    env=env_for(name),
                    cwd=workdir,
                    capture_output=True,
                    timeout=60,
                )
                if r.returncode == 0:
                    healthy.add(name)
            time.sleep(1.0)
        not_healthy = set(procs) - healthy
        assert not not_healthy, "not healthy in 240 s: " + ", ".join(
            f"{n}:\n{logs[n].read_text()[-2000:]}" for n in sorted(not_healthy)
        )
        # the command line, as the person's `cli` user, reaches the verbs it may use
        with Bus("cli", rid, config_file=str(configs["cli"])) as cli:
            if "skills" in procs:
                reply = cli.get(cli.keys.skills_list, None, Reply, timeout=10.0)
                assert reply.ok
            assert set(procs) <= cli.alive_services(timeout=2.0)
            if "robot" in procs:
                # the real robot: the person may move it; the viewer's user may stop it, not move it
                assert cli.get(cli.keys.robot_home, None, Reply, timeout=30.0).ok
                with Bus("viewer", rid, config_file=str(configs["viewer"]), liveliness=False) as viewer:
                    with pytest.raises(NoResponder):
                        viewer.get(viewer.keys.robot_home, None, Reply, timeout=5.0)
                    assert viewer.get(
                        viewer.keys.robot_stop, StopRequest(source="viewer"), Reply, timeout=5.0
                    ).ok
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
        for p in procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        router.close()
    assert not missing, f"compose commands not registered in the skillweave CLI yet: {missing}"
    stopped_badly = {n: p.returncode for n, p in procs.items() if p.returncode not in (0, 130, -15)}
    assert not stopped_badly, f"did not stop cleanly on SIGTERM: {stopped_badly}"
