"""The teach panel in a real browser against a simulated robot paced to wall time (conftest.py).

What is measured: a jog key held on the page moves the arm's hand the way the key says
(mm, direction, from the robot's own state stream) while a demonstration records; released, the
page stops pushing at once (one zero twist: the hand at rest) and the arm is still once the
robot's 0.1 s dead-man lease has run out; the page losing focus stops pushing too. A
demonstration stopped from the page lands in an MCAP file of the recorder and in the page's
count; with two, Train makes the task's skill on the skill engine.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from shared.eventlog import summarize
from shared.messages import (
    EpisodeListReply,
    EpisodeStopped,
    RobotState,
    SimLayoutRequest,
    SimSceneReply,
    SkillListReply,
)

from .conftest import WebStack

pytestmark = pytest.mark.slow

TASK = "grasp_and_place"
HOLD_S = 1.0
JOG_SPEED = 0.08  # m/s: the page's default speed


def hand_positions(web: WebStack, t0: float, t1: float) -> np.ndarray:
    """``[[t, x, y, z], ...]`` of the robot's states created in [t0, t1] (wall clock)."""
    assert web.stack.observer is not None
    rows = [
        [s.created, *np.asarray(s.message.ee_pose[:3], float)]
        for s in web.stack.observer.between(t0, t1, ["RobotState"])
        if isinstance(s.message, RobotState)
    ]
    return np.array(rows)


def errors(web: WebStack) -> list[str]:
    """The page's console errors, but the scene's 502: this stack runs no perception on purpose."""
    return [e for e in web.browser.errors if "/api/scene" not in e]


def key(web: WebStack, kind: str, k: str) -> float:
    t = time.time()
    web.browser.call(
        "Input.dispatchKeyEvent",
        session=True,
        type=kind,
        key=k,
        code="Key" + k.upper(),
        windowsVirtualKeyCode=ord(k.upper()),
    )
    return t


def start_demonstration(web: WebStack) -> str:
    b, obs = web.browser, web.stack.observer
    assert obs is not None
    t0 = time.time()
    b.evaluate(f"document.getElementById('teach-task').value = '{TASK}'; true")
    b.click("#teach-start")
    started = obs.event("EpisodeStarted", timeout=15, since=t0)
    assert started is not None, b.evaluate("document.getElementById('teach-status').textContent")
    b.wait_js("document.getElementById('teach-status').textContent === 'start: done'", 10)
    time.sleep(0.5)  # the arm settles in its floating mode
    return str(started.message.episode_id)  # type: ignore[attr-defined]


def jog(web: WebStack, k: str, hold_s: float) -> tuple[float, float]:
    """Hold key ``k`` for ``hold_s``; (pressed, released) wall times."""
    t_down = key(web, "keyDown", k)
    time.sleep(hold_s)
    return t_down, key(web, "keyUp", k)


def stop_demonstration(web: WebStack, episode: str) -> EpisodeStopped:
    obs = web.stack.observer
    assert obs is not None
    t0 = time.time()
    web.browser.click("#teach-stop")
    stopped = obs.event("EpisodeStopped", timeout=20, since=t0, episode_id=episode)
    assert stopped is not None
    assert isinstance(stopped.message, EpisodeStopped)
    return stopped.message


def test_a_held_jog_key_moves_the_arm_and_release_stops_it_within_the_lease(teach_web: WebStack) -> None:
    web, b = teach_web, teach_web.browser
    bus = web.stack.bus
    assert bus is not None
    bus.get(bus.keys.robot_sim_layout, SimLayoutRequest(layout="box_cans", seed=5), SimSceneReply, timeout=30)
    b.open(web.url)
    b.wait_js("document.body && document.body.dataset.ready === '1'", timeout=60)
    b.wait_js(f"[...document.querySelectorAll('#teach-task option')].some(o => o.value === '{TASK}')", 20)
    episode = start_demonstration(web)
    web.stack.observer.latest_state(timeout=5)  # type: ignore[union-attr]

    t_down, t_up = jog(web, "w", HOLD_S)  # +x
    time.sleep(1.2)
    track = hand_positions(web, t_down - 0.3, time.time())
    before = track[track[:, 0] <= t_down][-1, 1:]
    at_release = track[track[:, 0] <= t_up][-1, 1:]
    moved = (at_release - before) * 1000
    print(f"held W {HOLD_S:.1f} s: the hand moved {np.round(moved, 1)} mm")
    # along +x, about the page's speed times the hold (the hand's PD lags the first ~0.1 s)
    assert moved[0] > 0.5 * JOG_SPEED * HOLD_S * 1000, moved
    assert np.linalg.norm(moved[1:]) < 0.25 * moved[0], moved
    # released: the page sent its zero twist and no push after it
    jog_stats = b.evaluate("window.skillweave.jog")
    assert jog_stats["zeroSent"] >= 1 and jog_stats["pushes"] >= 0.6 * HOLD_S / 0.05, jog_stats
    lease_end = t_up + 0.25 + 0.1  # the page's brake (zero twists), then the robot's lease
    settled = track[track[:, 0] >= lease_end + 0.15]
    drift = np.linalg.norm(settled[-1, 1:] - settled[0, 1:]) * 1000
    coast = np.linalg.norm(settled[0, 1:] - at_release) * 1000
    print(f"after release: {coast:.1f} mm until the lease ran out (+0.15 s), then {drift:.1f} mm in 1 s")
    assert coast < 20.0, coast
    assert drift < 3.0, drift

    # the page losing focus stops the pushes although the key was never released
    pushes = b.evaluate("window.skillweave.jog.pushes")
    t_down = key(web, "keyDown", "a")  # +y
    time.sleep(0.5)
    b.evaluate("window.dispatchEvent(new Event('blur')); true")
    t_blur = time.time()
    sent_by_blur = b.evaluate("window.skillweave.jog.pushes")
    time.sleep(0.5)  # the brake's zero twists go out meanwhile
    sent_by_blur = b.evaluate("window.skillweave.jog.pushes")
    time.sleep(0.7)
    assert b.evaluate("window.skillweave.jog.pushes") == sent_by_blur > pushes
    key(web, "keyUp", "a")
    track = hand_positions(web, t_blur + 0.5, time.time())
    assert np.linalg.norm(track[-1, 1:] - track[0, 1:]) * 1000 < 3.0
    web.shot("teach-jog")
    stop_demonstration(web, episode)
    assert errors(web) == [], errors(web)


def test_a_demonstration_recorded_from_the_page_lands_in_mcap(teach_web: WebStack) -> None:
    web, b = teach_web, teach_web.browser
    bus, obs = web.stack.bus, web.stack.observer
    assert bus is not None and obs is not None
    t0 = time.time()
    episode = start_demonstration(web)
    jog(web, "r", 0.6)  # +z
    jog(web, "w", 0.8)  # +x
    stopped = stop_demonstration(web, episode)
    assert stopped.outcome == "completed", stopped
    recorded = obs.event("DemonstrationRecorded", timeout=15, since=t0, episode_id=episode)
    assert recorded is not None
    deadline, info = time.monotonic() + 20, None
    while time.monotonic() < deadline:  # the recorder closes the file a moment after the stop
        listed = bus.get(bus.keys.recorder_episodes, None, EpisodeListReply, timeout=10)
        info = next((e for e in listed.episodes if e.episode_id == episode), None)
        if info is not None and info.complete:
            break
        time.sleep(0.5)
    assert info is not None and info.kind == "demonstration" and info.task == TASK and info.complete, info
    done = sum(1 for e in listed.episodes if e.kind == "demonstration" and e.task == TASK and e.complete)
    b.evaluate("document.getElementById('teach-task').dispatchEvent(new Event('change')); true")
    shown = b.wait_js(f"document.getElementById('demo-count').dataset.count === '{done}' && {done}", 20)
    assert shown == done >= 2  # this one and the jog test's
    path = Path(info.path) if Path(info.path).is_absolute() else web.stack.workdir / info.path
    summary = summarize(path)
    states = [c for c in summary["channels"] if c["schema"] == "RobotState"]
    assert summary["complete"] and states and states[0]["messages"] > 20, summary["channels"]
    assert errors(web) == [], errors(web)


def test_train_on_the_page_makes_the_tasks_skill(teach_web: WebStack) -> None:
    web, b = teach_web, teach_web.browser
    bus = web.stack.bus
    assert bus is not None
    count = int(b.evaluate("document.getElementById('demo-count').dataset.count") or 0)
    while count < 2:
        episode = start_demonstration(web)
        jog(web, "r", 0.5)
        jog(web, "s", 0.7)  # -x
        assert stop_demonstration(web, episode).outcome == "completed"
        count += 1
        b.wait_js(f"document.getElementById('demo-count').dataset.count === '{count}'", 20)
    b.evaluate("document.getElementById('train-overwrite').checked = true; true")
    b.click("#train")
    skill = b.wait_js("document.getElementById('train-result').dataset.skill", 240)
    assert skill == "SkillGraspAndPlace", b.evaluate("document.getElementById('train-result').textContent")
    listed = bus.get(bus.keys.skills_list, None, SkillListReply, timeout=10)
    made = next(s for s in listed.skills if s.name == skill)
    assert made.n_frames >= 2
    b.evaluate("document.getElementById('teach-panel').scrollIntoView(); true")
    web.shot("teach")
    assert errors(web) == [], errors(web)
