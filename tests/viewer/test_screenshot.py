"""The web viewer, served by ``skillweave view RECORDING.mcap --serve``, as headless Chromium renders it.

Writes the screenshot to the test's folder; with ``SKILLWEAVE_UPDATE_SCREENSHOT=1`` also to
``docs/img/viewer.png`` (how the picture in docs/viewer.md was made).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from shared.bus import free_port
from shared.eventlog import EpisodeWriter
from shared.keys import Keys
from shared.messages import CameraImage, ExecutionProgress, RobotState, Scene
from tests.viewer.chromium import Chromium, find_chromium
from tests.viewer.world_scene import workspace_messages

REPO = Path(__file__).resolve().parents[2]
WIDTH, HEIGHT = 1280, 720
#: the 3D view: the left 3/5 of the window (blueprint column shares 3:2), below the top bar,
#: above the time panel
VIEW_3D = (slice(int(0.10 * HEIGHT), int(0.85 * HEIGHT)), slice(int(0.02 * WIDTH), int(0.57 * WIDTH)))
#: the tracking-error plot: the right column's second view (row shares 3:2:1:2)
TRACKING_PLOT = (slice(int(0.44 * HEIGHT), int(0.58 * HEIGHT)), slice(int(0.63 * WIDTH), int(0.98 * WIDTH)))


def arm_orange(px: np.ndarray) -> np.ndarray:
    """Pixels of the iiwa's orange links (rgb 255, 108, 10), lit or shaded."""
    r, g, b = (px[..., k].astype(int) for k in range(3))
    return (r > 120) & (r - b > 90) & (g > 0.25 * r) & (g < 0.75 * r)


def tracking_red(px: np.ndarray) -> np.ndarray:
    """Pixels of the tracking-error series colour (231, 76, 60)."""
    return np.abs(px.astype(int) - [231, 76, 60]).max(axis=-1) < 45


def ready(image: np.ndarray) -> bool:
    """The viewer has drawn the arm in the 3D view and the tracking error in its plot."""
    return bool(arm_orange(image[VIEW_3D]).mean() > 0.003 and tracking_red(image[TRACKING_PLOT]).sum() > 30)


class Settled:
    """Ready once a screenshot equals the one before it (nothing is arriving or moving any more)."""

    def __init__(self, first: np.ndarray) -> None:
        self.previous = first

    def __call__(self, image: np.ndarray) -> bool:
        # the 3D view and the plot only: the top bar's latency read-out keeps changing
        same = all(
            float(np.abs(self.previous[region].astype(int) - image[region]).mean()) < 0.2
            for region in (VIEW_3D, TRACKING_PLOT)
        )
        self.previous = image
        return same


def write_recording(path: Path) -> None:
    keys = Keys("arm0")
    t0 = 1_700_000_000.0
    with EpisodeWriter(path, episode={"episode_id": "screenshot", "kind": "execution"}) as w:
        for i, msg in enumerate(workspace_messages()):
            if isinstance(msg, CameraImage):
                key = keys.perception_image
            elif isinstance(msg, Scene):
                key = keys.perception_scene
            elif isinstance(msg, RobotState):
                key = keys.robot_state
            elif isinstance(msg, ExecutionProgress):
                key = keys.robot_progress
            else:
                key = keys.event(msg.TYPE)
            w.write_message(key, msg, log_time=t0 + 0.01 * i)


@pytest.mark.skipif(
    find_chromium() is None, reason="chromium is not installed (scripts/bootstrap.sh installs it)"
)
@pytest.mark.slow
def test_web_viewer_screenshot_shows_the_world(tmp_path: Path) -> None:
    recording = tmp_path / "workspace.mcap"
    write_recording(recording)
    web, grpc = free_port(), free_port()
    view = subprocess.Popen(
        [sys.executable, "-m", "shared.cli", "view", str(recording), "--serve"]
        + ["--web-port", str(web), "--grpc-port", str(grpc), "--duration", "300"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert view.stdout is not None
        url = None
        deadline = time.monotonic() + 90
        lines = []
        while time.monotonic() < deadline and url is None:
            line = view.stdout.readline()
            if not line:
                break
            lines.append(line)
            found = re.search(r"web viewer: (\S+)", line)
            url = found.group(1) if found else None
        assert url, f"no web viewer URL printed:\n{''.join(lines)}"
        with Chromium(find_chromium() or "chromium", WIDTH, HEIGHT) as browser:
            browser.open(url + "&renderer=webgl")
            image, took = browser.wait_for(ready, timeout=240)
            # the recording streams in over gRPC: wait until the picture stops changing (all of it
            # arrived and the time cursor rests at its end), then keep that one
            image, settled = browser.wait_for(Settled(image), timeout=120)
            took += settled
    finally:
        view.terminate()
        try:
            view.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            view.kill()
            view.communicate()
    from PIL import Image

    out = tmp_path / "viewer.png"
    Image.fromarray(image).save(out)
    print(f"screenshot ready after {took:.1f} s: {out}")
    if os.environ.get("SKILLWEAVE_UPDATE_SCREENSHOT") == "1":
        (REPO / "docs" / "img").mkdir(exist_ok=True)
        shutil.copyfile(out, REPO / "docs" / "img" / "viewer.png")
    # not blank: the picture varies, and the 3D view holds the arm's orange links and the objects
    assert image.shape == (HEIGHT, WIDTH, 3)
    assert image.std() > 20
    view3d = image[VIEW_3D]
    background = np.median(view3d.reshape(-1, 3), axis=0)
    assert (np.abs(view3d.astype(int) - background).max(axis=-1) > 40).mean() > 0.05
    assert arm_orange(view3d).mean() > 0.003
    assert tracking_red(image[TRACKING_PLOT]).sum() > 30, "the tracking-error plot draws its series"
