"""The Zenoh configs the stack ships: they load in Zenoh's own (strict) parser and agree with each other."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from shared.bus import free_port

ZENOH_DIR = Path(__file__).resolve().parents[2] / "config" / "zenoh"
USERS = dict(line.split(":", 1) for line in (ZENOH_DIR / "users.txt").read_text().split())


def acl_of(conf: zenoh.Config) -> dict:
    return json.loads(conf.get_json("access_control"))


def acl_source() -> dict:
    conf = zenoh.Config()
    conf.insert_json5(
        "access_control", (ZENOH_DIR / "acl.json5").read_text()
    )  # parsed and validated by zenoh
    return acl_of(conf)


def test_acl_loads_and_is_what_the_routers_enforce() -> None:
    acl = acl_source()
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    for router in ("router.json5", "tls/router.json5"):
        assert acl_of(zenoh.Config.from_file(str(ZENOH_DIR / router))) == acl, (
            f"{router} differs from acl.json5"
        )


def test_acl_names_every_user_and_only_agent_and_cli_command() -> None:
    acl = acl_source()
    subjects = {s["id"]: set(s.get("usernames") or []) for s in acl["subjects"]}
    assert subjects["everyone"] == set(USERS), "a user outside the policy would get nothing (or a typo)"
    assert subjects["commanders"] == {"agent", "cli"}
    rules = {r["id"]: r for r in acl["rules"]}
    motion = set(rules["command-motion"]["key_exprs"])
    assert {f"sw/*/robot/{v}" for v in ("mode", "gripper", "teach", "home")} <= motion
    trajectories = set(rules["execute-trajectories"]["key_exprs"]) | set(rules["stream-targets"]["key_exprs"])
    assert trajectories == {"sw/*/robot/execute", "sw/*/robot/target"}
    granted_to: dict[str, set[str]] = {rid: set() for rid in rules}
    for policy in acl["policies"]:
        for rid in policy["rules"]:
            for sid in policy["subjects"]:
                granted_to[rid] |= subjects[sid]
    assert granted_to["command-motion"] == {"agent", "cli"}
    # trajectories are the agent's alone: `skillweave say` is a thin client of the agent service
    assert granted_to["execute-trajectories"] == granted_to["stream-targets"] == {"agent"}
    for user in USERS:
        assert granted_to[f"own-{user}"] == {user}
    # the page's commands: asking the agent, the robot's mode (releasing an e-stop), combining,
    # and its teach panel (demonstration verbs, jog pushes, training); never a trajectory
    assert set(rules["web-commands"]["key_exprs"]) == {
        "sw/*/agent/say",
        "sw/*/robot/mode",
        "sw/*/robot/teach",
        "sw/*/robot/guide",
        "sw/*/skills/combine",
        "sw/*/skills/train",
    }
    assert not trajectories & set(rules["web-commands"]["key_exprs"])
    assert set(rules["web-commands"]["messages"]) == {"query"} and granted_to["web-commands"] == {"web"}
    # nobody else's rule may reach a motion key
    for rid, rule in rules.items():
        if rid in (
            "command-motion",
            "web-commands",
            "execute-trajectories",
            "stream-targets",
            "own-robot",
            "forward-everything",
        ):
            continue
        if rule["permission"] != "allow":
            continue
        if {"put", "query"} & set(rule["messages"]):
            assert not (motion | trajectories) & set(rule["key_exprs"]), rid
            assert not any(k in ("sw/**", "sw/*/robot/**", "**") for k in rule["key_exprs"]), rid


def test_router_and_clients_use_explicit_tcp_and_no_multicast() -> None:
    router = zenoh.Config.from_file(str(ZENOH_DIR / "router.json5"))
    assert all(e.startswith("tcp/") for e in json.loads(router.get_json("listen/endpoints")))
    for name in ["client.json5", *(f"clients/{u}.json5" for u in USERS)]:
        conf = zenoh.Config.from_file(str(ZENOH_DIR / name))
        assert json.loads(conf.get_json("mode")) == "client", name
        assert all(e.startswith("tcp/") for e in json.loads(conf.get_json("connect/endpoints"))), name
        assert json.loads(conf.get_json("scouting/multicast/enabled")) is False, name
    assert sorted(p.stem for p in (ZENOH_DIR / "clients").glob("*.json5")) == sorted(USERS)


def test_a_typo_in_the_acl_is_caught_by_zenoh() -> None:
    text = (ZENOH_DIR / "acl.json5").read_text().replace('"liveliness_query"', '"liveliness_queries"', 1)
    with pytest.raises(zenoh.ZError, match="unknown variant"):
        zenoh.Config().insert_json5("access_control", text)


def test_tls_example_works_with_mutual_tls(tmp_path: Path) -> None:
    """make-dev-certs.sh + tls/router.json5 + tls/client-agent.json5: a query over mTLS; no cert, no link."""
    subprocess.run(
        [str(ZENOH_DIR / "tls" / "make-dev-certs.sh"), str(tmp_path)], check=True, capture_output=True
    )
    port = free_port()
    router_text = (ZENOH_DIR / "tls" / "router.json5").read_text().replace("/etc/zenoh/tls", str(tmp_path))
    router_text = router_text.replace("/etc/zenoh/users.txt", str(ZENOH_DIR / "users.txt"))
    router_text = router_text.replace("tls/0.0.0.0:7447", f"tls/127.0.0.1:{port}")
    client_text = (
        (ZENOH_DIR / "tls" / "client-agent.json5").read_text().replace("/etc/skillweave/tls", str(tmp_path))
    )
    client_text = client_text.replace("tls/router:7447", f"tls/127.0.0.1:{port}").replace("30000", "3000")
    router = zenoh.open(zenoh.Config.from_json5(router_text))
    try:
        agent = zenoh.open(zenoh.Config.from_json5(client_text))
        robot_text = client_text.replace('"agent"', '"robot"').replace("agent-key.pem", "robot-key.pem")
        robot_text = robot_text.replace("agent.pem", "robot.pem").replace(USERS["agent"], USERS["robot"])
        robot = zenoh.open(zenoh.Config.from_json5(robot_text))
        q = robot.declare_queryable("sw/tls0/robot/execute", lambda query: query.reply(query.key_expr, b"ok"))
        time.sleep(0.3)
        replies = [
            bytes(r.ok.payload) for r in agent.get("sw/tls0/robot/execute", timeout=2.0) if r.ok is not None
        ]
        assert replies == [b"ok"]
        # the same client without its certificate: no link
        text = client_text.replace(f'connect_private_key: "{tmp_path}/agent-key.pem",', "")
        text = text.replace(f'connect_certificate: "{tmp_path}/agent.pem",', "")
        assert "agent.pem" not in text
        with pytest.raises(zenoh.ZError):
            zenoh.open(zenoh.Config.from_json5(text)).close()
        q.undeclare()
        agent.close()
        robot.close()
    finally:
        router.close()
