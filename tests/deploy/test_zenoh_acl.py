"""The shipped router config enforces the access control of docs/deploy.md, on real Zenoh sessions.

A Zenoh session in router mode loaded from config/zenoh/router.json5 (listen endpoint and the
credentials path moved to this test's port and checkout), and one real session per user, each
from its own config/zenoh/clients/<user>.json5.

The table in docs/deploy.md (between ``<!-- acl-table:begin -->`` and ``<!-- acl-table:end -->``)
is parsed here and every cell is checked for every user, so the document and the policy cannot
drift apart. The router's own session is the observer: it is not subject to the access control
(checked only on what a remote session sends), so it sees exactly what got through.
"""

from __future__ import annotations

import json
import re
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

from shared.bus import Bus, BusError, NoResponder, free_port
from shared.cli import main
from shared.keys import SERVICES, Keys
from shared.messages import MESSAGE_TYPES, Empty, ErrorEvent, Event, Reply

ROOT_DIR = Path(__file__).resolve().parents[2]
ZENOH_DIR = ROOT_DIR / "config" / "zenoh"
DEPLOY_DOC = ROOT_DIR / "docs" / "deploy.md"
USERS = [line.split(":", 1)[0] for line in (ZENOH_DIR / "users.txt").read_text().split()]
KINDS = ("put", "declare_queryable", "reply", "query", "liveliness_token")
SETTLE_S = 0.6  # declarations and puts to reach the router (measured: < 50 ms on loopback)


def parse_acl_table(text: str) -> dict[str, dict[str, frozenset[str]]]:
    """``{key: {kind: users allowed}}`` from the markdown table of docs/deploy.md."""
    m = re.search(r"<!-- acl-table:begin -->\n(.*?)<!-- acl-table:end -->", text, re.S)
    assert m, "docs/deploy.md lacks the acl table markers"
    lines = [ln.strip() for ln in m.group(1).strip().splitlines()]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header == ["key", *KINDS], header
    table: dict[str, dict[str, frozenset[str]]] = {}
    for ln in lines[2:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        assert len(cells) == len(header), ln
        key = cells[0].strip("`")
        assert key not in table, f"{key} listed twice"
        row: dict[str, frozenset[str]] = {}
        for kind, cell in zip(KINDS, cells[1:], strict=True):
            if cell == "—":
                row[kind] = frozenset()
            elif cell == "everyone":
                row[kind] = frozenset(USERS)
            else:
                names = frozenset(n.strip() for n in cell.split(","))
                assert names <= set(USERS), f"{key} {kind}: unknown user(s) {names - set(USERS)}"
                row[kind] = names
        table[key] = row
    return table


TABLE = parse_acl_table(DEPLOY_DOC.read_text())
CONCRETE = [k for k in TABLE if "*" not in k]


@dataclass
class Stack:
    port: int
    folder: Path  # the client configs, rewritten to reach this router
    router: zenoh.Session  # the router's own session: not subject to the access control


def motion_keys(keys: Keys) -> list[str]:
    return [keys.robot_execute, keys.robot_mode, keys.robot_gripper, keys.robot_teach, keys.robot_home]


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    """The router on a free port, and the client configs rewritten to reach it."""
    port = free_port()
    conf = zenoh.Config.from_file(str(ZENOH_DIR / "router.json5"))
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(ZENOH_DIR / "users.txt")))
    router = zenoh.open(conf)
    folder = tmp_path_factory.mktemp("zenoh-clients")
    for src in [*(ZENOH_DIR / "clients").glob("*.json5"), ZENOH_DIR / "client.json5"]:
        text = src.read_text().replace(
            '["tcp/router:7447", "tcp/127.0.0.1:7447"]', f'["tcp/127.0.0.1:{port}"]'
        )
        text = text.replace('"tcp/127.0.0.1:7447"', f'"tcp/127.0.0.1:{port}"').replace("30000", "3000")
        (folder / src.name).write_text(text)
    try:
        yield Stack(port, folder, router)
    finally:
        router.close()


@pytest.fixture(scope="module")
def sessions(stack: Stack) -> Iterator[dict[str, zenoh.Session]]:
    """One plain Zenoh session per user (no Bus: nothing declared behind the test's back)."""
    out = {u: zenoh.open(zenoh.Config.from_file(str(stack.folder / f"{u}.json5"))) for u in USERS}
    try:
        yield out
    finally:
        for s in out.values():
            s.close()


def bus(service: str, robot_id: str, folder: Path, **kw: object) -> Bus:
    return Bus(service, robot_id, config_file=str(folder / f"{service}.json5"), **kw)  # type: ignore[arg-type]


def ok(_request: Empty) -> Reply:
    return Reply()


def answered(b: Bus, key: str) -> bool:
    try:
        b.get(key, None, Reply, timeout=2.0)
        return True
    except NoResponder:
        return False


def expected(kind: str, keys: list[str] | None = None) -> set[tuple[str, str]]:
    return {(k, u) for k in (keys or CONCRETE) for u in TABLE[k][kind]}


def diff(got: set[tuple[str, str]], want: set[tuple[str, str]]) -> str:
    return (
        f"allowed but the table refuses: {sorted(got - want)}; "
        f"refused but the table allows: {sorted(want - got)}"
    )


def wait_stable(items: list[Any], seconds: float = SETTLE_S) -> None:
    """Until no new item arrived for ``seconds`` (at most 10 s)."""
    deadline = time.monotonic() + 10
    n = -1
    while len(items) != n and time.monotonic() < deadline:
        n = len(items)
        time.sleep(seconds)


def rel(key: str, rid: str) -> str:
    prefix = f"sw/{rid}/"
    assert key.startswith(prefix), key
    return key[len(prefix) :]


# -- the table ------------------------------------------------------------------------------


def test_the_table_covers_every_key_event_and_service() -> None:
    """A key added to shared.keys, an event type or a service without a row fails here."""
    keys = Keys("x")
    props = [
        getattr(keys, n)
        for n, v in vars(Keys).items()
        if isinstance(v, property) and n not in ("all", "alive_all", "events_all")
    ]
    wanted = {rel(k, "x") for k in props}
    wanted |= {rel(keys.event(t), "x") for t, cls in MESSAGE_TYPES.items() if issubclass(cls, Event)}
    wanted |= {rel(keys.status(s), "x") for s in (*SERVICES, "replay")}
    wanted |= {rel(keys.alive(s), "x") for s in (*SERVICES, "replay")}
    health = getattr(keys, "health", None)  # each Bus serves its readiness
    if health is not None:
        wanted |= {rel(health(s), "x") for s in (*SERVICES, "replay")}
    assert wanted - set(TABLE) == set(), "keys without a row in docs/deploy.md"
    assert set(TABLE) - wanted <= {"robot/*", "skills/*", "events/*", "**"}
    assert set(USERS) == set(SERVICES) and len(USERS) == 8
    # one writer per key: only ErrorEvent (everyone's) and SchemaGenerated (the agent service's
    # and the demo's, run as cli) have more than one; `say` is a thin client, so the conversation
    # events and streamed targets are the agent's alone
    multi = {k for k in CONCRETE if len(TABLE[k]["put"]) > 1}
    assert multi == {"events/ErrorEvent", "events/SchemaGenerated"}, multi
    assert TABLE["robot/estop"]["query"] == frozenset(USERS) == TABLE["robot/stop"]["query"]
    assert TABLE["skills/delete"]["query"] == {"cli"}
    # training: the person's, from the command line or the page's teach panel (docs/web.md)
    assert TABLE["skills/train"]["query"] == {"cli", "web"}


#: Which user runs the code of each services/<dir> on the bus (the agent's code runs only as
#: `agent`: `skillweave say` is a thin client of the agent service; the demo runs as `cli`).
EMITTERS = {"robot": {"robot"}, "skills": {"skills"}, "agent": {"agent"}, "demo": {"cli"}}
EMITTERS |= {d: {d} for d in ("perception", "recorder", "viewer")}
EMITTERS["sim"] = {"robot"}  # the simulation backend runs in the robot's process


def emitted_events() -> dict[str, set[str]]:
    """``{event type: users whose code emits it}`` from every ``.emit(X(`` in services/."""
    out: dict[str, set[str]] = {}
    for folder, users in EMITTERS.items():
        for path in (ROOT_DIR / "services" / folder).glob("*.py"):
            text = path.read_text()
            aliases = dict((b, a) for a, b in re.findall(r"\b(\w+) as (\w+)\b", text))
            for m in re.finditer(r"\.emit\(\s*([A-Za-z_][\w.]*)\(", text):
                name = aliases.get(m.group(1), m.group(1))
                if name in MESSAGE_TYPES:
                    out.setdefault(name, set()).update(users)
            if "truth_event(" in text and "GroundTruthScene(" in text:  # emit(self.truth_event(...))
                out.setdefault("GroundTruthScene", set()).update(users)
    return out


def test_each_event_type_is_granted_to_the_code_that_emits_it_and_no_one_else() -> None:
    emitted = emitted_events()
    assert {"EStopTriggered", "EpisodeStarted", "DemonstrationRecorded", "SkillTrained"} <= set(emitted)
    for event, users in emitted.items():
        assert TABLE[f"events/{event}"]["put"] == users, (event, users)
    for key, row in TABLE.items():
        if key.startswith("events/") and "*" not in key and key != "events/ErrorEvent":
            assert row["put"] == emitted.get(key[len("events/") :], set()), key


# -- every cell, for every user, on real sessions --------------------------------------------


def test_put_is_allowed_exactly_as_the_table_says(stack: Stack, sessions: dict[str, zenoh.Session]) -> None:
    rid = "acl" + uuid.uuid4().hex[:6]
    got: list[tuple[str, str]] = []
    sub = stack.router.declare_subscriber(
        f"sw/{rid}/**", lambda s: got.append((rel(str(s.key_expr), rid), s.payload.to_bytes().decode()))
    )
    time.sleep(0.2)
    for user, s in sessions.items():
        for key in CONCRETE:
            s.put(f"sw/{rid}/{key}", user.encode())
    wait_stable(got)
    sub.undeclare()
    assert set(got) == expected("put"), diff(set(got), expected("put"))


def test_declare_queryable_and_reply_are_allowed_exactly_as_the_table_says(
    stack: Stack, sessions: dict[str, zenoh.Session]
) -> None:
    """Every user serves every key; the router asks each key of all of them: who answers?"""
    rid = "acl" + uuid.uuid4().hex[:6]
    queryables = []
    for user, s in sessions.items():
        for key in CONCRETE:
            full = f"sw/{rid}/{key}"

            def answer(q: zenoh.Query, full: str = full, user: str = user) -> None:
                q.reply(full, user.encode())

            queryables.append(s.declare_queryable(full, answer))
    time.sleep(SETTLE_S)
    got: set[tuple[str, str]] = set()
    for key in CONCRETE:
        for r in stack.router.get(
            f"sw/{rid}/{key}",
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=2.0,
        ):
            if r.ok is not None:
                got.add((key, r.ok.payload.to_bytes().decode()))
    for q in queryables:
        q.undeclare()
    want = {(k, u) for k in CONCRETE for u in TABLE[k]["declare_queryable"] & TABLE[k]["reply"]}
    assert got == want, diff(got, want)
    for k in CONCRETE:  # a served verb can always answer (or its callers would time out)
        assert TABLE[k]["declare_queryable"] == TABLE[k]["reply"], k


def test_a_reply_on_a_key_not_ones_own_is_refused(stack: Stack, sessions: dict[str, zenoh.Session]) -> None:
    """Each user answers a query on a verb of its own (a query that accepts any key) with every
    key of the table; only those the table lets it reply on get through."""
    rid = "acl" + uuid.uuid4().hex[:6]
    servers = {
        u: next(k for k in CONCRETE if u in TABLE[k]["declare_queryable"])
        for u in USERS
        if any(u in TABLE[k]["declare_queryable"] for k in CONCRETE)
    }
    assert set(servers) == set(USERS)  # each serves at least its health
    queryables = []
    for user, own in servers.items():

        def answer(q: zenoh.Query, user: str = user) -> None:
            for key in CONCRETE:
                q.reply(f"sw/{rid}/{key}", user.encode())

        queryables.append(sessions[user].declare_queryable(f"sw/{rid}/{own}", answer))
    time.sleep(SETTLE_S)
    got: set[tuple[str, str]] = set()
    for own in servers.values():
        for r in stack.router.get(f"sw/{rid}/{own}", accept_replies=zenoh.ReplyKeyExpr.ANY, timeout=2.0):
            if r.ok is not None:
                got.add((rel(str(r.ok.key_expr), rid), r.ok.payload.to_bytes().decode()))
    for q in queryables:
        q.undeclare()
    want = {(k, u) for k in CONCRETE for u in TABLE[k]["reply"] if u in servers}
    assert got == want, diff(got, want)


def test_query_is_allowed_exactly_as_the_table_says(stack: Stack, sessions: dict[str, zenoh.Session]) -> None:
    """The router serves every key; every user asks every key of the table, wildcards included."""
    rid = "acl" + uuid.uuid4().hex[:6]

    def answer(q: zenoh.Query) -> None:
        q.reply(q.key_expr, b"router")

    queryables = [stack.router.declare_queryable(f"sw/{rid}/{key}", answer) for key in CONCRETE]
    time.sleep(0.2)
    pending = [
        (key, user, s.get(f"sw/{rid}/{key}", timeout=2.0)) for user, s in sessions.items() for key in TABLE
    ]
    got = {(key, user) for key, user, replies in pending if any(r.ok is not None for r in replies)}
    for q in queryables:
        q.undeclare()
    want = expected("query", list(TABLE))
    assert got == want, diff(got, want)


def test_liveliness_tokens_are_allowed_exactly_as_the_table_says(
    stack: Stack, sessions: dict[str, zenoh.Session]
) -> None:
    """Each user declares a token on every key, under a robot id of its own."""
    base = "acl" + uuid.uuid4().hex[:6]
    rids = {u: f"{base}{u}" for u in USERS}
    tokens = [
        s.liveliness().declare_token(f"sw/{rids[u]}/{key}") for u, s in sessions.items() for key in CONCRETE
    ]
    time.sleep(SETTLE_S)
    by_rid = {v: k for k, v in rids.items()}
    got: set[tuple[str, str]] = set()
    for r in stack.router.liveliness().get(f"sw/{base}$*/**", timeout=2.0):
        if r.ok is not None:
            _, rid, key = str(r.ok.key_expr).split("/", 2)
            got.add((key, by_rid[rid]))
    for t in tokens:
        t.undeclare()
    assert got == expected("liveliness_token"), diff(got, expected("liveliness_token"))


# -- the same policy through shared.bus, as the services use it ------------------------------


def test_only_commanders_move_only_cli_asks_the_agent_everyone_may_stop(stack: Stack) -> None:
    rid = "acl" + uuid.uuid4().hex[:6]
    with bus("robot", rid, stack.folder) as robot, bus("agent", rid, stack.folder) as agent:
        keys = robot.keys
        for key in [*motion_keys(keys), keys.robot_stop, keys.robot_estop]:
            robot.queryable(key, None, ok)
        agent.queryable(keys.agent_say, None, ok)
        time.sleep(0.3)
        results: dict[str, dict[str, bool]] = {}
        for user in USERS:
            # a second session for the agent: its own queryable would answer it locally
            with bus(user, rid, stack.folder) as b:
                results[user] = {
                    key.rsplit("/", 1)[1]: answered(b, key)
                    for key in [*motion_keys(keys), keys.agent_say, keys.robot_stop, keys.robot_estop]
                }
    for user, row in results.items():
        assert row["execute"] == (user == "agent"), (user, row)  # trajectories: the agent's only
        motion = {k: row[k] for k in ("gripper", "home")}
        assert motion == dict.fromkeys(motion, user in {"agent", "cli"}), (user, row)
        # demonstrations are also taught from the page's teach panel
        assert row["teach"] == (user in {"agent", "cli", "web"}), (user, row)
        # the page (`web`) is a person's interface: it asks the agent and may release an e-stop
        assert row["mode"] == (user in {"agent", "cli", "web"}), (user, row)
        assert row["say"] == (user in {"cli", "web"}), (user, row)
        assert row["stop"] and row["estop"], (user, row)
    assert set(results) == set(USERS)


def test_skill_writes_and_forged_robot_keys_are_refused(stack: Stack) -> None:
    """The attacks of issue 11 (7): skills/delete and skills/train by anyone, robot/state and the
    robot's events forged by another process."""
    rid = "acl" + uuid.uuid4().hex[:6]
    seen: list[tuple[str, str]] = []
    with (
        bus("skills", rid, stack.folder) as skills,
        bus("recorder", rid, stack.folder) as recorder,
        bus("perception", rid, stack.folder) as perception,
        bus("cli", rid, stack.folder) as cli,
    ):
        keys = skills.keys
        for key in (keys.skills_delete, keys.skills_train):
            skills.queryable(key, None, ok)
        recorder.session.declare_subscriber(
            f"sw/{rid}/**", lambda s: seen.append((str(s.key_expr), s.payload.to_bytes().decode()))
        )
        time.sleep(0.3)
        assert not answered(perception, keys.skills_delete)
        assert not answered(perception, keys.skills_train)
        assert answered(cli, keys.skills_delete) and answered(cli, keys.skills_train)
        forged = [keys.robot_state, *(keys.event(t) for t in ("EStopTriggered", "EpisodeStarted"))]
        forged.append(keys.event("DemonstrationRecorded"))
        for key in forged:
            perception.session.put(key, b"forged")
            cli.session.put(key, b"forged")
        time.sleep(0.5)
    assert [s for s in seen if s[1] == "forged"] == []


def test_replay_publishes_only_under_a_replay_robot_id(stack: Stack) -> None:
    """`skillweave replay` runs as the cli user under the name `replay`: onto `replay*` ids it
    reaches the viewer; onto a live robot id its robot state and events are refused."""
    live = "acl" + uuid.uuid4().hex[:6]
    rid = "replay" + uuid.uuid4().hex[:6]
    got: list[str] = []
    with (
        bus("viewer", rid, stack.folder) as viewer,
        Bus("replay", rid, config_file=str(stack.folder / "cli.json5")) as replay,
        Bus("replay", live, config_file=str(stack.folder / "cli.json5")) as onto_live,
    ):
        viewer.session.declare_subscriber("sw/**", lambda s: got.append(str(s.key_expr)))
        time.sleep(0.3)
        for b in (replay, onto_live):
            for key in (b.keys.robot_state, b.keys.perception_scene, b.keys.event("PlanComputed")):
                b.session.put(key, b"recorded")
        deadline = time.monotonic() + 3
        while len([k for k in got if "/status" not in k]) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        assert "replay" in viewer.alive_services(timeout=1.0)
    assert sorted(k for k in got if "/status" not in k) == sorted(
        [f"sw/{rid}/robot/state", f"sw/{rid}/perception/scene", f"sw/{rid}/events/PlanComputed"]
    )


def test_wildcards_impersonation_and_fake_tokens_are_refused(stack: Stack) -> None:
    rid = "acl" + uuid.uuid4().hex[:6]
    with (
        bus("robot", rid, stack.folder) as robot,
        bus("cli", rid, stack.folder) as cli,
        bus("perception", rid, stack.folder) as perception,
        bus("skills", rid, stack.folder) as skills,
    ):
        keys = robot.keys
        robot.queryable(keys.robot_execute, None, ok)
        # an impersonated verb: skills serving the robot's home
        fake = skills.session.declare_queryable(keys.robot_home, lambda q: q.reply(keys.robot_home, b"fake"))
        # a fake liveliness token: perception pretending to be the agent the robot watches
        fake_token = perception.session.liveliness().declare_token(keys.alive("agent"))
        time.sleep(0.3)
        for who in (perception, cli):
            for sel in (f"sw/{rid}/robot/*", f"sw/{rid}/**"):
                replies = who.session.get(sel, timeout=1.0, allowed_destination=zenoh.Locality.REMOTE)
                reached = [str(r.ok.key_expr) for r in replies if r.ok is not None]
                assert reached == [], f"a wildcard query {sel} from {who.service} reached {reached}"
        with pytest.raises(NoResponder):
            cli.get(keys.robot_home, None, Reply, timeout=1.0)
        alive = cli.alive_services(timeout=1.0)
        fake.undeclare()
        fake_token.undeclare()
        with bus("agent", rid, stack.folder) as agent:  # after the token check: a real agent's token
            assert answered(agent, keys.robot_execute), "the commander's query must get through"
    assert "agent" not in alive and {"robot", "cli", "perception"} <= alive, alive


def test_the_command_line_user_may_not_execute_a_trajectory(stack: Stack) -> None:
    """`skillweave say` is a thin client of the agent service, so the `cli` user needs no motion
    rights: its robot/execute query never reaches the robot (the agent's does), while it may still
    ask the agent to act and stop the robot."""
    rid = "acl" + uuid.uuid4().hex[:6]
    reached: list[str] = []

    def execute(_request: Empty) -> Reply:
        reached.append("execute")
        return Reply()

    with (
        bus("robot", rid, stack.folder) as robot,
        bus("agent", rid, stack.folder) as agent,
        bus("cli", rid, stack.folder) as cli,
    ):
        keys = robot.keys
        robot.queryable(keys.robot_execute, None, execute)
        robot.queryable(keys.robot_stop, None, ok)
        agent.queryable(keys.agent_say, None, ok)
        time.sleep(0.3)
        with pytest.raises(NoResponder):
            cli.get(keys.robot_execute, None, Reply, timeout=1.0)
        assert reached == [], "the cli user's execute reached the robot"
        assert answered(agent, keys.robot_execute) and reached == ["execute"]
        assert answered(cli, keys.agent_say) and answered(cli, keys.robot_stop)


def test_errors_flow_from_everyone_and_health_works_through_the_router(
    stack: Stack, capsys: pytest.CaptureFixture[str]
) -> None:
    rid = "acl" + uuid.uuid4().hex[:6]
    got: list[str] = []
    with bus("recorder", rid, stack.folder) as recorder, bus("skills", rid, stack.folder) as skills:
        recorder.subscribe(recorder.keys.event("ErrorEvent"), ErrorEvent, lambda e: got.append(e.source))
        assert skills.wait_matching(skills.keys.event("ErrorEvent"), timeout=5.0)
        skills.emit(ErrorEvent(source="skills", kind="handler", error="test"))
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            time.sleep(0.05)
        assert got == ["skills"]
        cfg = str(stack.folder / "viewer.json5")
        assert main(["--robot-id", rid, "--zenoh-config", cfg, "health", "skills", "--timeout", "5"]) == 0
        assert main(["--robot-id", rid, "--zenoh-config", cfg, "health", "robot", "--timeout", "1"]) == 1
    assert "skills: alive" in capsys.readouterr().out


def test_connections_without_valid_credentials_are_refused(stack: Stack, tmp_path: Path) -> None:
    with pytest.raises((zenoh.ZError, BusError, RuntimeError)):
        Bus("intruder", "x", config_file=str(stack.folder / "client.json5"))  # no credentials at all
    wrong = tmp_path / "wrong.json5"
    wrong.write_text((stack.folder / "agent.json5").read_text().replace("agent-dev-", "guess-"))
    with pytest.raises((zenoh.ZError, BusError, RuntimeError)):
        Bus("agent", "x", config_file=str(wrong))
