"""``skillweave robot guide``: the keyboard in a terminal guides the floating arm.

The habit of robosuite's and LeRobot's keyboard teleoperation: holding a key is a steady twist
of the end-effector (translate along, or rotate about, the robot base's axes) at the speed
scale, sent as ``robot/guide`` twists at :attr:`GuideConfig.rate` (50 Hz) while the key is held,
so the robot's hand (its force-limited PD, :mod:`services.robot.guiding`) pushes the arm in zero
gravity; the motion is the arm's physics. On release the hand stops the arm (a zero twist for
:data:`RELEASE_BRAKE_S`) and then lets go: the messages stop and the robot's 0.1 s lease lapses.
Other keys press the gripper and drive the demonstration with the robot's ``robot/teach`` verbs.

A terminal reports key presses, not releases: a held key repeats (after the system's repeat
delay, ~0.25–0.6 s, then ~30 times a second), so a key counts as held for :data:`FIRST_HOLD_S`
after it is pressed and for :data:`REPEAT_HOLD_S` after each repeat. Standard library only
(termios, tty, select); the terminal is restored however the program ends.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import threading
import time
import tty
from typing import TextIO

import numpy as np

from services.robot.guide_client import DemonstrationControls, GuideClient, GuideError
from services.robot.guiding import GuideLimits

#: s a freshly pressed key counts as held (bridges the terminal's repeat delay)
FIRST_HOLD_S = 0.6
#: s a repeating key counts as held after each repeat (repeats come every ~33 ms)
REPEAT_HOLD_S = 0.15
#: s the hand holds the arm still after the last key, before it lets go
RELEASE_BRAKE_S = 0.3
#: the speed scales the + and - keys step through (fractions of a person's top speeds)
SCALES = (0.05, 0.1, 0.15, 0.25, 0.4, 0.6, 0.8, 1.0)

#: key -> (twist component, sign): x, y, z in the base frame, then rotations about them
MOTION_KEYS: dict[str, tuple[int, float]] = {
    "w": (0, +1.0),
    "s": (0, -1.0),
    "a": (1, +1.0),
    "d": (1, -1.0),
    "r": (2, +1.0),
    "f": (2, -1.0),
    "u": (3, +1.0),
    "o": (3, -1.0),
    "i": (4, +1.0),
    "k": (4, -1.0),
    "j": (5, +1.0),
    "l": (5, -1.0),
}

LEGEND = """\
skillweave robot guide — hold a key to push the arm (zero gravity), release to let go
  move   w/s  +x/-x (forward/back)   a/d  +y/-y (left/right)   r/f  up/down
  turn   u/o  about x                i/k  about y              j/l  about z
  grip   space  close / open the gripper
  demo   b  begin (start)   p  pause / resume   e  end (stop and save)   x  cancel
  speed  +/-  faster / slower          q  quit (a recording demonstration is saved)"""


class HeldKeys:
    """Which motion keys count as held now (see the module docstring)."""

    def __init__(self) -> None:
        self._until: dict[str, float] = {}

    def press(self, key: str, now: float) -> None:
        held = self._until.get(key, -1.0) >= now
        self._until[key] = now + (REPEAT_HOLD_S if held else FIRST_HOLD_S)

    def held(self, now: float) -> list[str]:
        return [k for k, t in self._until.items() if t >= now]

    def clear(self) -> None:
        self._until.clear()


def twist_of(keys: list[str], scale: float, limits: GuideLimits) -> np.ndarray:
    """The twist of the held ``keys`` at ``scale`` × a person's top speeds."""
    tw = np.zeros(6)
    for k in keys:
        axis, sign = MOTION_KEYS[k]
        tw[axis] += sign * scale * (limits.max_speed if axis < 3 else limits.max_turn)
    return tw


class KeyboardGuide:
    """The keyboard loop on a terminal file descriptor (see the module docstring)."""

    def __init__(
        self,
        client: GuideClient,
        task: str | None,
        fd: int,
        out: TextIO,
        rate: float = 50.0,
        scale: float = 0.25,
    ) -> None:
        self.client = client
        self.task = task
        self.fd = fd
        self.out = out
        self.period = 1.0 / max(20.0, rate)  # the lease needs ≥ 20 Hz
        self.scale_i = int(np.argmin([abs(s - scale) for s in SCALES]))
        self.limits = GuideLimits()
        self.keys = HeldKeys()
        self.demo = DemonstrationControls(client, task, self.line)
        self.note = ""
        self.running = True
        self._last_refusal = 0.0
        self._lock = threading.Lock()

    # -- output ----------------------------------------------------------------------------------
    def line(self, text: str) -> None:
        """A line above the status line."""
        with self._lock:
            self.out.write("\r\x1b[K" + text + "\n")
            self.out.flush()

    def status(self, pose: np.ndarray | None) -> None:
        where = "" if pose is None else f" | ee {pose[0]:+.3f} {pose[1]:+.3f} {pose[2]:+.3f} m"
        d = self.demo
        demo = "paused" if d.recording and d.paused else "recording" if d.recording else "not recording"
        grip = "open" if d.gripper_open else "closed"
        text = f"speed {SCALES[self.scale_i] * 100:.0f}% | gripper {grip} | {demo}{where}" + (
            f" | {self.note}" if self.note else ""
        )
        with self._lock:
            self.out.write("\r\x1b[K" + text)
            self.out.flush()

    def on_key(self, ch: str, now: float) -> None:
        if ch in MOTION_KEYS:
            self.keys.press(ch, now)
        elif ch in "+=":
            self.scale_i = min(self.scale_i + 1, len(SCALES) - 1)
        elif ch in "-_":
            self.scale_i = max(self.scale_i - 1, 0)
        elif ch == " ":
            self.demo.gripper()
        elif ch == "b":
            self.demo.begin("skillweave robot guide --task NAME")
        elif ch == "p":
            self.demo.pause()
        elif ch in "ex":
            self.demo.end(save=ch == "e")
        elif ch in "q\x04\x03":
            self.running = False

    # -- the loop ----------------------------------------------------------------------------------
    def run(self) -> int:
        c = self.client
        if self.demo.open() is None:
            return 1
        self.out.write(LEGEND + "\n")
        self.line(
            "teaching mode: the arm floats"
            + (" (a demonstration is recording)" if self.demo.recording else "")
        )
        brake_until = 0.0
        next_t = time.monotonic()
        next_status = 0.0
        try:
            while self.running:
                wait = max(0.0, next_t - time.monotonic())
                ready, _, _ = select.select([self.fd], [], [], wait)
                now = time.monotonic()
                if ready:
                    data = os.read(self.fd, 256)
                    if not data:  # the terminal went away
                        break
                    for ch in data.decode(errors="ignore"):
                        self.on_key(ch.lower() if ch.isalpha() else ch, now)
                if now < next_t:
                    continue
                next_t = max(next_t + self.period, now)
                held = self.keys.held(now)
                twist = twist_of(held, SCALES[self.scale_i], self.limits) if held else None
                if twist is None and now < brake_until:
                    twist = np.zeros(6)
                if twist is not None:
                    if held:
                        brake_until = now + RELEASE_BRAKE_S
                    try:
                        c.push(twist=twist)
                        self.note = ""
                    except GuideError as exc:
                        self.keys.clear()
                        brake_until = 0.0
                        self.note = f"push refused: {exc}"
                        if now - self._last_refusal > 2.0:
                            self._last_refusal = now
                            self.line(self.note)
                if now >= next_status:
                    next_status = now + 0.1
                    st = c.latest
                    self.status(None if st is None else np.asarray(st.ee_pose))
        finally:
            self.demo.finish()
        return 0


def run_keyboard(
    client: GuideClient, task: str | None, rate: float, scale: float, stdin: TextIO | None = None
) -> int:
    """Guide with the keyboard of the terminal on ``stdin`` (cbreak mode, restored at the end)."""
    src = stdin or sys.stdin
    fd = src.fileno()
    if not os.isatty(fd):
        print("error: keyboard guiding needs a terminal; for scripts use --path PATH.yaml", file=sys.stderr)
        return 2
    saved = termios.tcgetattr(fd)
    tty.setcbreak(fd)
    try:
        return KeyboardGuide(client, task, fd, sys.stdout, rate, scale).run()
    except KeyboardInterrupt:
        return 130
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        sys.stdout.write("\n")
        sys.stdout.flush()
