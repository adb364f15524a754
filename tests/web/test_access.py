"""The web server's access rules, without a bus or a browser: the token, the Host and Origin
checks, on the real Starlette app (httpx's test client) over a gateway stand-in."""

from __future__ import annotations

from typing import Any

import pytest
from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from services.web.app import build_app
from services.web.auth import MIN_TOKEN_CHARS, Access, AuthConfigError, is_loopback
from services.web.gateway import GatewayError
from shared.keys import Keys

TOKEN = "t0ken-" + "x" * 20


class StandInGateway:
    """Answers like the gateway, and counts what reached it (a refused request must not)."""

    def __init__(self) -> None:
        self.keys = Keys("arm0")
        self.calls: list[str] = []

    def state(self) -> dict[str, Any]:
        self.calls.append("state")
        return {"mode": "hold"}

    def estop(self, body: dict[str, Any]) -> dict[str, Any]:
        self.calls.append("estop")
        return {"ok": True}

    def mode(self, body: dict[str, Any]) -> dict[str, Any]:
        self.calls.append("mode")
        raise GatewayError("the robot refuses: e-stop still engaged", 502)

    def __getattr__(self, name: str) -> Any:
        return lambda *a: {"name": name}


class StandInStream:
    mode = "hold"

    def __init__(self) -> None:
        self.sinks: list[Any] = []

    def add(self, sink: Any) -> int:
        self.sinks.append(sink)
        return len(self.sinks)

    def remove(self, handle: int) -> None:
        pass


def client(host: str, token: str | None, base_host: str = "testserver") -> tuple[TestClient, StandInGateway]:
    gw = StandInGateway()
    access = Access.for_bind(host, 8080, token)
    return TestClient(build_app(gw, StandInStream(), access), base_url=f"http://{base_host}"), gw


def test_loopback_names_and_addresses() -> None:
    assert all(is_loopback(h) for h in ("127.0.0.1", "localhost", "::1", "127.0.0.2"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "192.168.1.5", "::", "example.org"))


def test_a_non_loopback_bind_without_a_token_gets_one_and_refuses_requests_without_it() -> None:
    access = Access.for_bind("0.0.0.0", 8080, None)
    assert access.generated and access.token is not None and len(access.token) >= MIN_TOKEN_CHARS
    c, gw = client("0.0.0.0", None)
    token = c.app.access.token  # type: ignore[attr-defined]
    r = c.get("/api/state")
    assert r.status_code == 401 and "token" in r.json()["error"]
    assert c.post("/api/estop", json={}).status_code == 401
    assert c.get("/").status_code == 401 and c.get("/static/app.js").status_code == 401
    assert gw.calls == []  # nothing reached the bus
    assert c.get("/api/state", headers={"Authorization": f"Bearer {token}"}).json() == {"mode": "hold"}
    assert c.get(f"/api/state?token={token}").status_code == 200
    assert gw.calls == ["state", "state"]


def test_a_wrong_token_is_401_and_reaches_nothing() -> None:
    c, gw = client("192.168.7.7", TOKEN, base_host="192.168.7.7:8080")
    for bad in ("", "x", TOKEN[:-1], TOKEN + "x", TOKEN.upper()):
        r = c.get("/api/state", headers={"Authorization": f"Bearer {bad}"})
        assert r.status_code == 401, bad
        assert c.post(f"/api/estop?token={bad}", json={}).status_code == 401
    assert gw.calls == []
    assert c.post("/api/estop", json={}, headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
    assert gw.calls == ["estop"]


def test_a_short_configured_token_is_refused_wherever_the_server_binds() -> None:
    for host in ("127.0.0.1", "0.0.0.0"):
        with pytest.raises(AuthConfigError, match=f"at least {MIN_TOKEN_CHARS}"):
            Access.for_bind(host, 8080, "short")


def test_the_websocket_needs_the_token_too() -> None:
    c, _ = client("0.0.0.0", TOKEN)
    with pytest.raises(WebSocketDisconnect) as exc:
        with c.websocket_connect("/ws?token=wrong") as ws:
            ws.receive_text()
    assert exc.value.code == 4401
    with c.websocket_connect(f"/ws?token={TOKEN}") as ws:
        assert '"Hello"' in ws.receive_text()


def test_loopback_needs_no_token_but_refuses_a_foreign_host_and_origin() -> None:
    c, gw = client("127.0.0.1", None, base_host="127.0.0.1:8080")
    assert c.get("/api/state").status_code == 200
    # a DNS-rebinding page reaches 127.0.0.1 under its own name
    assert c.get("/api/state", headers={"Host": "evil.example:8080"}).status_code == 421
    with pytest.raises(WebSocketDisconnect) as exc:
        with c.websocket_connect("ws://127.0.0.1:8080/ws", headers={"Origin": "http://evil.example"}) as ws:
            ws.receive_text()
    assert exc.value.code == 4403
    with c.websocket_connect("ws://127.0.0.1:8080/ws", headers={"Origin": "http://127.0.0.1:8080"}) as ws:
        assert '"mode":"hold"' in ws.receive_text().replace(" ", "")
    assert gw.calls == ["state"]


def test_writes_need_a_json_body_and_failures_come_back_with_their_reason() -> None:
    c, gw = client("127.0.0.1", None, base_host="localhost:8080")
    r = c.post(
        "/api/estop", content="reason=x", headers={"Content-Type": "application/x-www-form-urlencoded"}
    )
    assert r.status_code == 415 and gw.calls == []  # a cross-site form cannot move or stop anything
    assert (
        c.post("/api/estop", content="[1]", headers={"Content-Type": "application/json"}).status_code == 400
    )
    r = c.post("/api/mode", json={"mode": "hold"})
    assert r.status_code == 502 and r.json() == {
        "ok": False,
        "error": "the robot refuses: e-stop still engaged",
    }
