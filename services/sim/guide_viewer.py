"""``skillweave robot guide --viewer``: drag the floating arm with the mouse in MuJoCo's viewer.

Kinesthetic teaching in simulation. This process is a client of the robot service, which owns
the physics: it draws the same arm (:func:`services.sim.mjcf.build_spec`, the arm's visual meshes
and the table, no objects) in MuJoCo's passive viewer (``mujoco.viewer.launch_passive``),
mirrors the arm's joints from ``robot/state`` at every cycle (:data:`RATE_HZ` by default), and
turns the viewer's own perturbation — Ctrl+double-click grabs a part of the arm, Ctrl+right-drag
pulls it (Ctrl+left-drag turns it) — into a ``robot/guide`` **wrench** on the end-effector
(:func:`perturb_wrench`). The robot applies it at its grip point in zero gravity, capped at a
person's 40 N and 6 Nm (:mod:`services.robot.guiding`); the recorded motion is the arm's physics
response. When the mouse lets go (or the window closes) the messages stop and the robot's 0.1 s
lease lets go of the arm.

Why not MuJoCo's own ``mjv_applyPerturbForce``: it scales its spring by the grabbed body's
subtree mass (0 kg for the gripper's ``eef`` body, 0.5 kg for the hand: 2.6 N for a 5 cm
drag), far too weak to move a 30 kg arm through its joint friction. The spring here is the
simulated teacher's hand (:class:`~services.robot.guiding.GuideLimits`: 1000 N/m with 141 Ns/m of
damping on the grabbed point's mirrored velocity; 30 Nm/rad, 6 Nms/rad for a turn): a 4 cm drag
is the full 40 N. Whatever part of the arm is grabbed, the pull acts on the hand (the grip point),
as a person guiding the flange would; a grab of the table or the floor does nothing.

Keys (the viewer's key callback; the letters are the viewer's own display toggles, so the
function keys): :data:`KEYS` — F7 gripper, F8 begin/end a demonstration, F9 pause/resume, F10
cancel. Needs a display: ``$DISPLAY`` and a GLFW window (``xvfb-run`` gives one on a headless
box); without one the command says to use the keyboard instead.
"""

from __future__ import annotations

import os
import re
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, TextIO

import mujoco
import numpy as np
from numpy.typing import NDArray

from services.robot.control import orientation_error
from services.robot.guide_client import DemonstrationControls, GuideClient, GuideError
from services.robot.guiding import GuideLimits
from services.sim.mjcf import ARM_JOINTS, EE_SITE, FINGER_JOINTS, FINGER_OPEN, PREFIX, build_spec
from shared.geometry import quat_from_wxyz, quat_to_matrix
from shared.messages import RobotState

FloatArray = NDArray[np.float64]

#: guide messages per second by default (the robot lets go 0.1 s after the last)
RATE_HZ = 50.0
#: what the camera looks at when the viewer opens: the hand's visual mesh, so that a
#: Ctrl+double-click at the window's centre grabs the hand (its body origin and centre of mass
#: lie where a ray through them misses the mesh)
LOOK_AT_GEOM = f"{PREFIX}gripper/hand_visual"
#: the opening view: from in front of the robot (camera on +x looking back along -x), level, 1 m
#: away, so screen right is the base's +y and screen up its +z
VIEW = {"azimuth": 180.0, "elevation": 0.0, "distance": 1.0}

# GLFW key codes of the function keys (the letters toggle the viewer's own display flags)
KEY_F7, KEY_F8, KEY_F9, KEY_F10 = 296, 297, 298, 299
#: key -> what it does (shown in the legend)
KEYS = {KEY_F7: "gripper", KEY_F8: "begin/end", KEY_F9: "pause", KEY_F10: "cancel"}

LEGEND = """\
skillweave robot guide --viewer — drag the arm with the mouse (zero gravity), let go to release
  grab   Ctrl + double-click a part of the arm      pull  Ctrl + right-drag   turn  Ctrl + left-drag
  grip   F7  close / open the gripper
  demo   F8  begin (start) / end (stop and save)   F9  pause / resume   F10  cancel
  quit   close the window or Ctrl-C here (a recording demonstration is saved)"""


def display_refusal() -> str | None:
    """Why the viewer cannot open a window here (None: GLFW initialised on a display)."""
    hint = "guide with the keyboard (skillweave robot guide) or run under xvfb-run"
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        return f"the viewer needs a display and $DISPLAY is unset: {hint}"
    import warnings

    import glfw

    with warnings.catch_warnings(record=True) as said:  # GLFW's reason, said once, in our words
        warnings.simplefilter("always")
        ok = glfw.init()
    if not ok:
        # the glfw package words them "(65550) b'X11: Failed to open display :97'"
        why = "; ".join(re.sub(r"^\(\d+\) b['\"](.*)['\"]$", r"\1", str(w.message)) for w in said)
        why = why or "GLFW failed to start"
        return f"the viewer cannot open a window ({why}): {hint}"
    return None


def _viewer_spec() -> mujoco.MjSpec:
    """The simulator's work cell with no objects, drawing only the arm's visual meshes (group 1):
    the collision meshes would double what a software renderer draws each frame."""
    spec = build_spec(objects=())
    for g in list(spec.geoms):
        if g.group != 1 and g.parent.name.startswith(PREFIX):
            spec.delete(g)
    for light in spec.lights:
        light.castshadow = False  # shadows cost a software renderer more than they show
    return spec


@dataclass
class ArmMirror:
    """The viewer's copy of the arm, set from the robot's state."""

    model: mujoco.MjModel
    data: mujoco.MjData
    arm_qpos: NDArray[np.int64]
    arm_dof: NDArray[np.int64]
    finger_qpos: NDArray[np.int64]
    arm_bodies: frozenset[int]
    grip_site: int

    @classmethod
    def build(cls) -> ArmMirror:
        m = _viewer_spec().compile()
        root = m.body(f"{PREFIX}base").id
        arm_bodies = frozenset(b for b in range(m.nbody) if b != 0 and _descends(m, b, root))
        return cls(
            model=m,
            data=mujoco.MjData(m),
            arm_qpos=np.array([m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS]),
            arm_dof=np.array([m.jnt_dofadr[m.joint(j).id] for j in ARM_JOINTS]),
            finger_qpos=np.array([m.jnt_qposadr[m.joint(j).id] for j in FINGER_JOINTS]),
            arm_bodies=arm_bodies,
            grip_site=m.site(EE_SITE).id,
        )

    def set_state(self, s: RobotState) -> None:
        """Joints, joint speeds and finger opening as the robot measured them; forward kinematics."""
        d = self.data
        d.qpos[self.arm_qpos] = s.q
        d.qvel[self.arm_dof] = s.dq
        d.qpos[self.finger_qpos] = float(s.gripper) * FINGER_OPEN
        mujoco.mj_forward(self.model, d)


def _descends(m: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(m.body_parentid[body])
    return False


@dataclass(frozen=True)
class Grab:
    """Where the mouse took hold: the viewer's reference then, and the hand's pose then."""

    body: int
    ref0: FloatArray  # the perturbation's reference point (world) when the grab began
    refquat0: FloatArray  # its reference orientation (w-first) then
    hand0: FloatArray  # the grip point then
    hand_rot0: FloatArray  # the hand's rotation then


def perturb_wrench(
    mirror: ArmMirror,
    select: int,
    active: int,
    localpos: Any,
    refselpos: Any,
    refquat: Any,
    grab: Grab | None,
    limits: GuideLimits,
) -> tuple[FloatArray | None, Grab | None]:
    """The wrench (base frame, at the grip point) of the viewer's perturbation and the grab it
    belongs to; (None, None) when nothing of the arm is being pulled or turned.

    The hand is pulled toward where the drag has moved the reference since the grab began
    (``hand0 + refselpos - ref0``), whatever part of the arm was grabbed: the spring closes on
    the hand, so a drag of N cm moves the hand N cm and the pull fades as it arrives. A turn
    (Ctrl+left-drag) turns the hand by the rotation the drag applied."""
    turning = bool(active & mujoco.mjtPertBit.mjPERT_ROTATE)
    pulling = bool(active & mujoco.mjtPertBit.mjPERT_TRANSLATE)
    if select not in mirror.arm_bodies or not (turning or pulling):
        return None, None
    d = mirror.data
    site = mirror.grip_site
    p = np.asarray(d.site_xpos[site], float)
    R = np.asarray(d.site_xmat[site], float).reshape(3, 3)
    ref = np.asarray(refselpos, float)
    qref = np.asarray(refquat, float)
    if grab is None or grab.body != select:
        # the viewer began the drag with its references on the grabbed point and the body's
        # inertial frame as the arm was then (mjv_initPerturb); the arm has not been pushed
        # since, so they are those of now, even when this cycle first sees the drag after the
        # mouse already moved
        body_rot = np.asarray(d.xmat[select], float).reshape(3, 3)
        ref0 = body_rot @ np.asarray(localpos, float) + np.asarray(d.xpos[select], float)
        quat0 = np.zeros(4)
        mujoco.mju_mulQuat(quat0, d.xquat[select], mirror.model.body_iquat[select])
        grab = Grab(select, ref0, quat0, p.copy(), R.copy())
    vel = np.zeros(6)  # [angular, linear] of the grip point, world axes
    mujoco.mj_objectVelocity(mirror.model, d, mujoco.mjtObj.mjOBJ_SITE, site, vel, 0)
    F = np.zeros(3)
    T = np.zeros(3)
    if pulling:
        target = grab.hand0 + ref - grab.ref0
        F = limits.stiffness * (target - p) - limits.damping * vel[3:]
    if turning:
        turn = _rot(qref) @ _rot(grab.refquat0).T
        T = limits.rot_stiffness * orientation_error(turn @ grab.hand_rot0, R) - limits.rot_damping * vel[:3]
    return np.r_[_cap(F, limits.max_force), _cap(T, limits.max_torque)], grab


def _rot(q_wxyz: FloatArray) -> FloatArray:
    return quat_to_matrix(quat_from_wxyz(q_wxyz))


def _cap(v: FloatArray, limit: float) -> FloatArray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


class ViewerGuide:
    """The viewer loop (see the module docstring)."""

    def __init__(
        self, client: GuideClient, task: str | None, rate: float = RATE_HZ, out: TextIO | None = None
    ):
        self.client = client
        self.task = task
        self.period = 1.0 / max(20.0, rate)  # the lease needs ≥ 20 Hz
        self.out = out or sys.stdout
        self.limits = GuideLimits()
        self.demo = DemonstrationControls(client, task, self.line)
        self.pushes = 0
        self._grab: Grab | None = None
        self._selected = 0
        self._lock = threading.Lock()
        self._last_refusal = 0.0

    def line(self, text: str) -> None:
        with self._lock:
            self.out.write(text + "\n")
            self.out.flush()

    # -- keys (the viewer's render thread: the verbs run off it, one at a time) ---------------------
    def on_key(self, key: int) -> None:
        d = self.demo
        if key == KEY_F7:
            d.gripper()
        elif key == KEY_F8:
            if d.recording:
                d.end(save=True)
            else:
                d.begin("skillweave robot guide --viewer --task NAME")
        elif key == KEY_F10:
            d.end(save=False)
        elif key == KEY_F9:
            d.pause()

    # -- the loop ----------------------------------------------------------------------------------
    def run(self) -> int:
        s = self.demo.open()
        if s is None:
            return 1
        mirror = ArmMirror.build()
        mirror.set_state(s)
        import mujoco.viewer

        before = set(threading.enumerate())
        handle = mujoco.viewer.launch_passive(
            mirror.model, mirror.data, key_callback=self.on_key, show_left_ui=False, show_right_ui=False
        )
        ui_threads = [t for t in threading.enumerate() if t not in before]
        try:
            with handle.lock():
                cam = handle.cam
                cam.type = mujoco.mjtCamera.mjCAMERA_FREE
                cam.lookat[:] = mirror.data.geom_xpos[mirror.model.geom(LOOK_AT_GEOM).id]
                cam.azimuth, cam.elevation, cam.distance = (
                    VIEW["azimuth"],
                    VIEW["elevation"],
                    VIEW["distance"],
                )
            self.line(LEGEND)
            self.line(
                "teaching mode: the arm floats"
                + (" (a demonstration is recording)" if self.demo.recording else "")
                + "; the viewer is open"
            )
            self._loop(handle, mirror)
        except KeyboardInterrupt:  # Ctrl-C in the terminal: end as closing the window does
            return 130
        finally:
            handle.close()
            for t in ui_threads:  # the window is torn down before the interpreter's exit runs
                t.join(5.0)
            self.demo.finish("on closing")
        return 0

    def _loop(self, handle: Any, mirror: ArmMirror) -> None:
        c = self.client
        next_t = time.monotonic()
        while handle.is_running():
            st = c.latest
            with handle.lock():
                if st is not None:
                    mirror.set_state(st)
                p = handle.perturb
                was = self._grab
                wrench, self._grab = perturb_wrench(
                    mirror, int(p.select), int(p.active), p.localpos, p.refselpos, p.refquat, was, self.limits
                )
            handle.sync()
            if int(p.select) != self._selected:
                self._selected = int(p.select)
                if self._selected in mirror.arm_bodies:
                    name = mirror.model.body(self._selected).name
                    self.line(f"selected {name}: Ctrl+right-drag pulls the hand, Ctrl+left-drag turns it")
            if self._grab is not None and (was is None or was.body != self._grab.body):
                self.line(f"pulling {mirror.model.body(self._grab.body).name}")
            elif self._grab is None and was is not None:
                self.line("let go")
            if wrench is not None:
                try:
                    c.push(wrench=wrench)
                    self.pushes += 1
                except GuideError as exc:
                    now = time.monotonic()
                    if now - self._last_refusal > 2.0:
                        self._last_refusal = now
                        self.line(f"push refused: {exc}")
            next_t = max(next_t + self.period, time.monotonic())
            time.sleep(max(0.0, next_t - time.monotonic()))
