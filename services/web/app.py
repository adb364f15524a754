"""The Starlette application: the page, its JSON API (one bus verb each) and the event socket.

Every route is a thin map onto :class:`.gateway.Gateway` (run in a worker thread: bus calls
block); :class:`Guard` applies :mod:`.auth`'s rules to every HTTP request and WebSocket before
any route runs. Writes need ``Content-Type: application/json`` (a plain HTML form cannot send
it to another origin, so no other site's page can make the robot move). Nothing here writes a
file: the static folder is served read-only.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.websockets import WebSocket, WebSocketDisconnect

from .auth import Access
from .gateway import GatewayError

log = logging.getLogger(__name__)

STATIC = Path(__file__).with_name("static")
#: Frames a slow page may have waiting before the oldest are dropped.
SOCKET_QUEUE = 2000
#: The most bytes of a request body (a chat line, a combination).
MAX_BODY = 64 * 1024


class Guard:
    """ASGI middleware: the ``Host`` rule, the token, and a browser WebSocket's ``Origin``."""

    def __init__(self, app: ASGIApp, access: Access) -> None:
        self.app = app
        self.access = access

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        from urllib.parse import parse_qs

        query = {k: v[-1] for k, v in parse_qs(scope.get("query_string", b"").decode("latin-1")).items()}
        host = headers.get("host")
        problem: tuple[int, str] | None = None
        if not self.access.host_allowed(host):
            problem = (421, f"this server does not answer for host {host!r}")
        elif not self.access.token_ok(headers, query):
            problem = (
                401,
                "a valid token is required (the one `skillweave web` printed, or $SKILLWEAVE_WEB_TOKEN)",
            )
        elif scope["type"] == "websocket" and not self.access.origin_allowed(headers.get("origin"), host):
            problem = (403, "a page of another origin may not open this socket")
        if problem is None:
            await self.app(scope, receive, send)
            return
        status, text = problem
        if scope["type"] == "websocket":
            await receive()  # the connect message
            await send({"type": "websocket.close", "code": 4000 + status, "reason": text[:120]})
            return
        await JSONResponse({"ok": False, "error": text}, status_code=status)(scope, receive, send)


async def _body(request: Request) -> dict[str, Any]:
    if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
        raise GatewayError("send the request as Content-Type: application/json", 415)
    raw = await request.body()
    if len(raw) > MAX_BODY:
        raise GatewayError(f"request body over {MAX_BODY} bytes", 413)
    try:
        data = json.loads(raw or b"{}")
    except ValueError as exc:
        raise GatewayError(f"not JSON: {exc}", 400) from None
    if not isinstance(data, dict):
        raise GatewayError("the request body must be a JSON object", 400)
    return data


def _answer(result: dict[str, Any]) -> JSONResponse:
    return JSONResponse(result)


def _failure(exc: GatewayError) -> JSONResponse:
    body: dict[str, Any] = {"ok": False, "error": str(exc)}
    report = getattr(exc, "report", None)
    if report is not None:
        body["report"] = report
    return JSONResponse(body, status_code=exc.status)


class EStopLine:
    """The e-stop's own way to the robot: one thread, started with the app, that does nothing but
    send ``robot/estop`` for each press it is handed (:meth:`press`, from the socket's loop).

    Why not the HTTP route alone: a press over HTTP waited, now and then, for what other requests
    left behind — a new connection (the server closes idle ones after 5 s), the browser's six
    connections per host (a Run holds one for its whole motion), the worker pool the bus calls
    share (started lazily, shared with every ``say``) — 70-260 ms instead of 5-30 ms, measured
    on the first press of a page (docs/web.md). The page holds its event socket open anyway; a
    press on it reaches this thread in one hop, which is always running. ``/api/estop`` stays
    for a page whose socket is down. Each press is answered on its socket with an
    ``EStopSent`` frame (``ok``, ``ms``: the robot's answer time as this process saw it)."""

    def __init__(self, gateway: Any) -> None:
        import queue
        import threading

        self.gateway = gateway
        self._presses: queue.SimpleQueue[tuple[str, Callable[[str], None]] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="web-estop", daemon=True)
        self._thread.start()

    def press(self, reason: str, answer: Callable[[str], None]) -> None:
        self._presses.put((reason, answer))

    def _run(self) -> None:
        import time

        while True:
            item = self._presses.get()
            if item is None:
                return
            reason, answer = item
            t0 = time.perf_counter()
            try:
                self.gateway.estop({"reason": reason})
                frame = {"type": "EStopSent", "ok": True}
            except Exception as exc:  # noqa: BLE001 - told to the page, which then tries HTTP
                frame = {"type": "EStopSent", "ok": False, "error": str(exc)}
            frame["ms"] = round((time.perf_counter() - t0) * 1000.0, 2)
            with contextlib.suppress(Exception):
                answer(json.dumps(frame))

    def close(self) -> None:
        self._presses.put(None)


class Jog:
    """The jog pushes of one socket: ``{"type": "guide", "twist": [6 numbers], "frame"?}`` frames,
    each sent on as one ``robot/guide`` (:meth:`.gateway.Gateway.guide`) in a worker thread.

    A push that arrives while the previous one is still on its way waits in a one-frame slot that
    the next push replaces: the newest twist is the person's intent (a queue would replay stale
    pushes after a hiccup), and the release's zero twist — the hand at rest, which stops the arm
    before the robot lets go — is never dropped (dropped, the floating arm coasted 32 mm on).
    Nothing is sent after :meth:`close` (the socket went), so the robot's lease runs out 0.1 s
    after the last push and its hand lets go by itself. A refusal goes back to the page as a
    ``GuideRefused`` frame (the robot's reason), a push taken as a ``GuideTaken`` frame at most
    every second (the page shows that the lease is held)."""

    def __init__(self, gateway: Any, put: Callable[[str], None]) -> None:
        self.gateway = gateway
        self.put = put
        self.busy = False
        self.pending: dict[str, Any] | None = None
        self.closed = False
        self.sent = 0
        self._told = 0.0

    def take(self, text: str) -> None:
        try:
            frame = json.loads(text)
        except ValueError:
            return
        if not isinstance(frame, dict) or frame.get("type") != "guide" or self.closed:
            return
        if self.busy:
            self.pending = frame  # the newest waits (the release's zero twist must get through)
            return
        self.push(frame)

    def push(self, frame: dict[str, Any]) -> None:
        self.busy = True
        task = asyncio.ensure_future(run_in_threadpool(self.gateway.guide, frame))
        task.add_done_callback(self._done)

    def _done(self, task: asyncio.Future[dict[str, Any]]) -> None:
        import time

        self.busy = False
        if self.closed:
            return
        if self.pending is not None:
            frame, self.pending = self.pending, None
            self.push(frame)
        exc = task.exception()
        if exc is not None:
            self.put(json.dumps({"type": "GuideRefused", "error": str(exc)}))
            return
        self.sent += 1
        if time.monotonic() - self._told >= 1.0:
            self._told = time.monotonic()
            self.put(json.dumps({"type": "GuideTaken", "pushes": self.sent, **task.result()}))

    def close(self) -> None:
        self.closed = True


def build_app(
    gateway: Any, stream: Any, access: Access, *, on_ready: Callable[[], None] | None = None
) -> ASGIApp:
    """The application over ``gateway`` (the verbs) and ``stream`` (the events; None: no socket)."""

    def get(fn: Callable[[], dict[str, Any]]) -> Callable[[Request], Awaitable[Response]]:
        async def endpoint(_request: Request) -> Response:
            try:
                return _answer(await run_in_threadpool(fn))
            except GatewayError as exc:
                return _failure(exc)

        return endpoint

    def post(fn: Callable[[dict[str, Any]], dict[str, Any]]) -> Callable[[Request], Awaitable[Response]]:
        async def endpoint(request: Request) -> Response:
            try:
                body = await _body(request)
                return _answer(await run_in_threadpool(fn, body))
            except GatewayError as exc:
                return _failure(exc)

        return endpoint

    async def demonstrations(request: Request) -> Response:
        try:
            return _answer(await run_in_threadpool(gateway.demonstrations, request.query_params.get("task")))
        except GatewayError as exc:
            return _failure(exc)

    async def index(_request: Request) -> Response:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def config(_request: Request) -> Response:
        return JSONResponse(
            {
                "robot_id": gateway.keys.robot_id,
                "mode": getattr(stream, "mode", None),
                "token": access.token is not None,
            }
        )

    async def events(ws: WebSocket) -> None:
        await ws.accept()
        if stream is None:
            await ws.close(code=1011)
            return
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue[str] = asyncio.Queue(maxsize=SOCKET_QUEUE)

        def put(frame: str) -> None:
            if queue.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    queue.get_nowait()  # the oldest goes: the page wants what is happening now
            queue.put_nowait(frame)

        def sink(frame: str) -> None:
            loop.call_soon_threadsafe(put, frame)

        handle = stream.add(sink)
        jog = Jog(gateway, put)
        receiver: asyncio.Future[str] | None = None
        try:
            await ws.send_text(json.dumps({"type": "Hello", "mode": stream.mode}))
            receiver = asyncio.ensure_future(ws.receive_text())
            while True:
                getter = asyncio.ensure_future(queue.get())
                done, _ = await asyncio.wait({getter, receiver}, return_when=asyncio.FIRST_COMPLETED)
                if receiver in done:
                    getter.cancel()
                    text = receiver.result()  # raises WebSocketDisconnect when the page went
                    receiver = asyncio.ensure_future(ws.receive_text())
                    if text.startswith('{"type":"estop"'):  # first: nothing is parsed before it
                        estop_line.press("e-stop button on the web page", sink)
                    else:
                        jog.take(text)
                    continue
                await ws.send_text(getter.result())
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            jog.close()  # the socket is gone: no push follows, the robot lets go within its lease
            stream.remove(handle)
            if receiver is not None:
                receiver.cancel()

    estop_line = EStopLine(gateway)

    @contextlib.asynccontextmanager
    async def lifespan(_app: Starlette) -> AsyncIterator[None]:
        if on_ready is not None:
            on_ready()
        yield
        estop_line.close()

    routes = [
        Route("/", index),
        Route("/api/config", config),
        Route("/api/say", post(gateway.say), methods=["POST"]),
        Route("/api/estop", post(gateway.estop), methods=["POST"]),
        Route("/api/mode", post(gateway.mode), methods=["POST"]),
        Route("/api/state", get(gateway.state)),
        Route("/api/scene", get(gateway.scene)),
        Route("/api/skills", get(gateway.skills)),
        Route("/api/skills/check-compat", post(gateway.check_compat), methods=["POST"]),
        Route("/api/skills/combine", post(gateway.combine), methods=["POST"]),
        Route("/api/episodes", get(gateway.episodes)),
        Route("/api/teach", post(gateway.teach), methods=["POST"]),
        Route("/api/train", post(gateway.train), methods=["POST"]),
        Route("/api/demonstrations", demonstrations),
        Route("/api/tasks", get(gateway.tasks)),
        Route("/api/health", get(gateway.health)),
        WebSocketRoute("/ws", events),
        Mount("/static", app=StaticFiles(directory=STATIC), name="static"),
    ]
    return Guard(Starlette(routes=routes, lifespan=lifespan), access)
