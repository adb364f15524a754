"""Headless Chromium driven over the DevTools protocol on a pipe: screenshots of the web viewer.

Why not ``chromium --headless --screenshot``: it shoots at the page's load event, long before
rerun's web viewer (a ~40 MB WebAssembly app rendering with software WebGL) has drawn anything.
Why not Selenium or Playwright: neither is a dependency. ``--remote-debugging-pipe`` speaks the
same protocol as Playwright over two file descriptors (3: commands in, 4: replies out, each
message JSON ended by a NUL byte), so the standard library is enough: a shell maps our pipes
onto those descriptors.

Rendering: no GPU, so ANGLE on SwiftShader (``--use-angle=swiftshader``
``--enable-unsafe-swiftshader``) and the viewer's WebGL renderer (``&renderer=webgl``).
"""

from __future__ import annotations

import base64
import io
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def find_chromium() -> str | None:
    """The Chromium (or Chrome) executable on PATH, ``None`` if there is none."""
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


class ChromiumError(RuntimeError):
    """Chromium did not start, answered with an error, or went silent."""


class Chromium:
    """One headless browser with one page; use as a context manager."""

    def __init__(self, executable: str, width: int = 1600, height: int = 900) -> None:
        self.width, self.height = width, height
        self._profile = tempfile.mkdtemp(prefix="sw-chromium-")
        args = [
            executable,
            "--headless",
            "--no-sandbox",  # tests run as root in containers
            "--remote-debugging-pipe",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--ignore-gpu-blocklist",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--mute-audio",
            f"--window-size={width},{height}",
            f"--user-data-dir={self._profile}",
            "about:blank",
        ]
        # fd 3 <- our stdin pipe (commands), fd 4 -> our stdout pipe (replies); chromium's own
        # output goes to a log file (it is chatty about D-Bus in containers)
        self._log = open(Path(self._profile) / "chromium.log", "wb")  # noqa: SIM115 - closed in close()
        self.proc = subprocess.Popen(
            ["sh", "-c", 'exec "$0" "$@" 3<&0 4>&1 0</dev/null 1>&2', *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
        )
        self._next_id = 0
        self._buffer = b""
        self.console: list[str] = []
        #: what the page reported as an error: uncaught exceptions, console.error, failed loads
        self.errors: list[str] = []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self._session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        self.call("Runtime.enable", session=True)
        self.call("Log.enable", session=True)
        self.call(
            "Emulation.setDeviceMetricsOverride",
            session=True,
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )

    # -- protocol ---------------------------------------------------------------------------
    def _read_message(self, deadline: float) -> dict[str, Any]:
        assert self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        while b"\0" not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise ChromiumError("no answer from chromium in time")
            ready, _, _ = select.select([fd], [], [], min(remaining, 1.0))
            if ready:
                chunk = os.read(fd, 1 << 20)
                if not chunk:
                    raise ChromiumError(f"chromium exited (code {self.proc.poll()}); see {self._log.name}")
                self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        message: dict[str, Any] = json.loads(raw)
        return message

    def call(self, method: str, *, session: bool = False, timeout: float = 60.0, **params: Any) -> Any:
        """Send one command and wait for its result (events that arrive meanwhile are kept as text)."""
        assert self.proc.stdin is not None
        self._next_id += 1
        msg: dict[str, Any] = {"id": self._next_id, "method": method, "params": params}
        if session:
            msg["sessionId"] = self._session
        self.proc.stdin.write(json.dumps(msg).encode() + b"\0")
        self.proc.stdin.flush()
        deadline = time.monotonic() + timeout
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise ChromiumError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            if reply.get("method") in (
                "Runtime.exceptionThrown",
                "Inspector.targetCrashed",
                "Target.detachedFromTarget",
            ):
                self.console.append(f"{reply['method']}: {json.dumps(reply.get('params'))[:500]}")
                if reply["method"] == "Runtime.exceptionThrown":
                    self.errors.append(f"exception: {json.dumps(reply.get('params'))[:500]}")
            elif reply.get("method") == "Runtime.consoleAPICalled" and reply["params"].get("type") == "error":
                args = [a.get("value", a.get("description")) for a in reply["params"].get("args", [])]
                self.errors.append(f"console.error: {json.dumps(args)[:500]}")
            elif reply.get("method") == "Log.entryAdded" and reply["params"]["entry"].get("level") == "error":
                entry = reply["params"]["entry"]
                self.errors.append(f"log: {entry.get('text')} {entry.get('url', '')}"[:500])

    # -- pages ------------------------------------------------------------------------------
    def open(self, url: str) -> None:
        self.call("Page.navigate", session=True, url=url)

    def evaluate(self, expression: str, timeout: float = 30.0) -> Any:
        """The value of a JavaScript expression in the page (a promise is awaited)."""
        result = self.call(
            "Runtime.evaluate",
            session=True,
            timeout=timeout,
            expression=expression,
            returnByValue=True,
            awaitPromise=True,
        )
        if "exceptionDetails" in result:
            raise ChromiumError(f"{expression[:80]}: {json.dumps(result['exceptionDetails'])[:500]}")
        return result.get("result", {}).get("value")

    def wait_js(self, expression: str, timeout: float, interval: float = 0.05) -> Any:
        """Poll ``expression`` until it is truthy; its value (ChromiumError after ``timeout``)."""
        deadline = time.monotonic() + timeout
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise ChromiumError(
                    f"not true within {timeout:.0f} s: {expression[:120]}; errors: {self.errors[-3:]}"
                )
            time.sleep(interval)

    def click(self, selector: str) -> float:
        """A real mouse click (pressed and released) at the middle of ``selector``'s element;
        returns ``time.time()`` just before the press was sent."""
        box = self.evaluate(
            f"(() => {{ const e = document.querySelector({json.dumps(selector)});"
            " e.scrollIntoView({block: 'center', behavior: 'instant'}); const r = e.getBoundingClientRect();"
            " return [r.x + r.width / 2, r.y + r.height / 2]; })()"
        )
        x, y = float(box[0]), float(box[1])
        t0 = time.time()
        for kind in ("mousePressed", "mouseReleased"):
            self.call(
                "Input.dispatchMouseEvent", session=True, type=kind, x=x, y=y, button="left", clickCount=1
            )
        return t0

    def save_screenshot(self, path: str | os.PathLike[str]) -> Path:
        """The page as a PNG file at ``path``."""
        data = self.call("Page.captureScreenshot", session=True, format="png")["data"]
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(base64.b64decode(data))
        return out

    def screenshot(self, timeout: float = 60.0) -> np.ndarray:
        """The page as an ``(H, W, 3)`` uint8 array (Pillow decodes the PNG; rerun-sdk depends on it)."""
        from PIL import Image

        data = self.call("Page.captureScreenshot", session=True, timeout=timeout, format="png")["data"]
        with Image.open(io.BytesIO(base64.b64decode(data))) as img:
            return np.asarray(img.convert("RGB"))

    def wait_for(
        self, ready: Callable[[np.ndarray], bool], timeout: float, interval: float = 2.0
    ) -> tuple[np.ndarray, float]:
        """Screenshots until ``ready(image)`` holds; returns the image and the seconds it took.

        Raises :class:`ChromiumError` with the last image's state when ``timeout`` passes first.
        """
        t0 = time.monotonic()
        image: np.ndarray | None = None
        while image is None or not ready(image):
            elapsed = time.monotonic() - t0
            if elapsed > timeout:
                state = "no screenshot" if image is None else f"the last one's std {image.std():.1f}"
                raise ChromiumError(
                    f"the page was not ready within {timeout:.0f} s ({state}); console: {self.console[-3:]}"
                )
            if elapsed > 0:
                time.sleep(interval)
            try:
                image = self.screenshot(timeout=max(5.0, timeout - elapsed))
            except ChromiumError as exc:
                if "Not attached to an active page" not in str(exc):
                    raise
                # the navigation is still swapping the page's renderer process: try again
        return image, time.monotonic() - t0

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for stream in (self.proc.stdin, self.proc.stdout):
            if stream is not None:
                stream.close()
        self._log.close()
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
