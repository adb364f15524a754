"""One simulated stack, one ``skillweave web`` and one headless Chromium per module.

The stack is the fault matrix's (``tests.faults.harness.FaultStack``: ``skillweave up`` in a work
folder of its own, robot id and bus port of its own, perception's calibration cached between
runs), with a skill library of synthetic skills (``services.skills.synthetic``: seconds to
train, no teaching). ``skillweave web`` runs as its own process on a free port, as a user starts
it; the browser is the repository's DevTools driver (tests/viewer/chromium.py).

Screenshots go to ``$SKILLWEAVE_WEB_SHOTS`` when set (docs/img is refreshed from there by
hand), else to the test's temporary folder.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import urllib.request
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from shared.bus import ENV_PORT, free_port
from tests.faults.harness import FaultStack
from tests.viewer.chromium import Chromium, find_chromium

REPO = Path(__file__).resolve().parents[2]
AGENT_SKILLS = REPO / "tests" / "agent" / "skills"  # the thesis skills' schemas


def train_library(library: Path) -> None:
    """Grasp-and-place and insert-ring, trained on synthetic demonstrations (~10 s)."""
    from services.agent.library import load_library
    from services.skills.library import train_skill
    from services.skills.synthetic import make_skill_demos

    schemas = load_library(AGENT_SKILLS)
    for task, name in (("grasp_and_place", "SkillGraspAndPlace"), ("insert", "SkillInsertRing")):
        demos, _ = make_skill_demos(task, 4, seed=1)
        train_skill(library, name, demos, schema=schemas[name], overwrite=True)


@dataclass
class WebStack:
    stack: FaultStack
    web: subprocess.Popen[bytes]
    url: str
    browser: Chromium
    shots: Path
    log: Path

    def shot(self, name: str) -> Path:
        return self.browser.save_screenshot(self.shots / f"{name}.png")


def _wait_http(url: str, proc: subprocess.Popen[bytes], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"skillweave web exited with {proc.returncode}")
        try:
            with urllib.request.urlopen(url + "api/config", timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.2)
    raise RuntimeError(f"skillweave web did not answer {url} within {timeout} s")


@pytest.fixture(scope="module")
def web(tmp_path_factory: pytest.TempPathFactory) -> Iterator[WebStack]:
    chromium = find_chromium()
    if chromium is None:
        pytest.skip("no chromium on PATH")
    workdir = tmp_path_factory.mktemp("web")
    train_library(workdir / "skills")
    saved_port = os.environ.get(ENV_PORT)
    stack = FaultStack(
        workdir=workdir, robot_id="w" + uuid.uuid4().hex[:8], port=free_port(), observer_name="webtest"
    )
    web_proc: subprocess.Popen[bytes] | None = None
    browser: Chromium | None = None
    log = workdir / "web.log"
    try:
        stack.start()
        port = free_port()
        with log.open("wb") as out:
            web_proc = subprocess.Popen(
                [
                    sys.executable,
                    "-u",
                    "-m",
                    "shared.cli",
                    "--robot-id",
                    stack.robot_id,
                    "web",
                    "--port",
                    str(port),
                ],
                cwd=workdir,
                env=stack.env(),
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        url = f"http://127.0.0.1:{port}/"
        startup = stack.wait_all_ready(timeout=180)
        missing = [name for name, t in startup.items() if t is None]
        if missing:
            pytest.fail(f"not ready in 180 s: {missing}\n{stack.log_text(tail=60)}")
        stack.keep_calibration()
        _wait_http(url, web_proc, 30)
        browser = Chromium(chromium, width=1400, height=900)
        shots = Path(os.environ.get("SKILLWEAVE_WEB_SHOTS") or workdir / "shots")
        yield WebStack(stack, web_proc, url, browser, shots, log)
    finally:
        if browser is not None:
            browser.close()
        if web_proc is not None and web_proc.poll() is None:
            web_proc.terminate()
            try:
                web_proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                web_proc.kill()
                web_proc.wait()
        stack.close()
        if saved_port is None:
            os.environ.pop(ENV_PORT, None)
        else:
            os.environ[ENV_PORT] = saved_port
