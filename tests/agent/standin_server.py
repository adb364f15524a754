"""A STAND-IN for an OpenAI-compatible chat-completions server (no VLM can run here).

A real HTTP server on 127.0.0.1 (``http.server`` in a thread) that replays scripted answers
in the shapes real servers send: the ``tool_calls`` field (vLLM, OpenAI, LM Studio), tool
calls written into ``content`` hermes style (``<tool_call>{...}</tool_call>``, as Qwen models
served raw do), malformed JSON arguments, 5xx errors and answers slower than the client's
timeout. It records every request body so tests can check what the agent sent (the
validation error it fed back, the tools, the image).
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass
class Scripted:
    status: int = 200
    body: Any = None  # dict -> JSON; str -> raw text
    delay_s: float = 0.0
    content_type: str = "application/json"  # e.g. "text/html" for a proxy's or server's error page


def tool_calls_answer(*calls: tuple[str, Any], content: str | None = None) -> Scripted:
    """An answer with ``message.tool_calls``; arguments given as dict (encoded) or str (sent verbatim)."""
    tcs = []
    for i, (name, args) in enumerate(calls):
        tcs.append(
            {
                "id": f"call_{i}_{name}",
                "type": "function",
                "function": {"name": name, "arguments": args if isinstance(args, str) else json.dumps(args)},
            }
        )
    return Scripted(
        body={
            "id": "chatcmpl-standin",
            "object": "chat.completion",
            "model": "standin",
            "choices": [
                {
                    "index": 0,
                    "finish_reason": "tool_calls",
                    "message": {"role": "assistant", "content": content, "tool_calls": tcs},
                }
            ],
        }
    )


def content_answer(content: str) -> Scripted:
    """An answer whose tool call (if any) is text in ``content`` (hermes style)."""
    return Scripted(
        body={
            "id": "chatcmpl-standin",
            "object": "chat.completion",
            "model": "standin",
            "choices": [
                {"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": content}}
            ],
        }
    )


def hermes(name: str, args: dict[str, Any]) -> str:
    return f"<tool_call>\n{json.dumps({'name': name, 'arguments': args})}\n</tool_call>"


@dataclass
class StandInServer:
    script: list[Scripted] = field(default_factory=list)
    requests: list[dict[str, Any]] = field(default_factory=list)
    headers: list[dict[str, str]] = field(default_factory=list)
    _httpd: ThreadingHTTPServer | None = None

    @property
    def base_url(self) -> str:
        assert self._httpd is not None
        host, port = self._httpd.server_address[:2]
        host_text = host.decode() if isinstance(host, bytes) else str(host)
        return f"http://{host_text}:{port}/v1"

    def start(self) -> StandInServer:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a: Any) -> None:  # quiet
                return

            def do_POST(self) -> None:  # noqa: N802 - http.server API
                length = int(self.headers.get("Content-Length", "0"))
                raw = self.rfile.read(length)
                try:
                    server.requests.append(json.loads(raw))
                except json.JSONDecodeError:
                    server.requests.append({"_raw": raw.decode("utf-8", "replace")})
                server.headers.append(dict(self.headers))
                if self.path != "/v1/chat/completions":
                    self._send(404, {"error": {"message": f"no route {self.path}"}})
                    return
                item = (
                    server.script.pop(0)
                    if server.script
                    else Scripted(500, {"error": {"message": "stand-in server: script exhausted"}})
                )
                if item.delay_s:
                    time.sleep(item.delay_s)
                self._send(item.status, item.body, item.content_type)

            def _send(self, status: int, body: Any, content_type: str = "application/json") -> None:
                data = body.encode() if isinstance(body, str) else json.dumps(body).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", content_type)
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout test)

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        threading.Thread(target=self._httpd.serve_forever, daemon=True, name="standin-llm").start()
        return self

    def stop(self) -> None:
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
