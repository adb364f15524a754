"""The simulated RGB-D camera: MuJoCo offscreen rendering of the work cell's fixed camera, as a
:class:`~services.perception.source.CameraSource` (``skillweave perception --camera sim``).

Why these formulas (measured in this project: docs/perception.md): MuJoCo's ``Renderer`` with depth rendering
enabled returns metric *planar* depth (distance along the optical axis), so back-projection is
the plain pinhole inverse. The principal point of a MuJoCo camera is the centre of the pixel grid,
``((W - 1) / 2, (H - 1) / 2)`` (``W / 2`` costs 0.7 px), and ``fx = fy = (H / 2) / tan(fovy / 2)``.
A MuJoCo camera looks down its ``-z`` with ``y`` up; the OpenCV convention (``z`` forward, ``y``
down) is ``cam_xmat @ diag(1, -1, -1)``.

Why a copy of the world: in the running system the robot service owns the MuJoCo simulation
(physics at 500 Hz in its own process). The camera keeps its *own* ``MjModel`` of the same world
(:class:`services.sim.world.World`: arm, gripper, table, every catalogue object) and, before each
frame, sets it to what is physically there (:class:`BusSyncedCamera`: the arm's joints and
gripper from ``robot/state``, the objects' poses from the robot's simulator ``robot/sim_scene``,
both asked for at the frame, so nothing waits for a stream to catch up). This is the simulated
stand-in for a real camera looking at the real table, nothing more: detection and pose
estimation run on the rendered RGB-D only and never see the poses used to place the objects.

Robot self-filtering (what ROS' ``robot_self_filter`` does with the URDF and joint states):
pixels showing the robot itself are removed from the depth image using a segmentation render
of the robot's own model at its reported joint state, so the arm, or the gripper reaching
into the scene, is not mistaken for an object.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.perception.calibration import CameraCalibration
from services.perception.camera import CameraIntrinsics, DepthNoise
from services.perception.declared import DeclaredObject
from services.perception.source import Frame
from services.perception.system import Capture, PerceptionSystem, obtain_calibration
from services.sim.world import CAMERA_NAME, FINGER_OPEN, World
from shared import objects as catalogue

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: MuJoCo camera axes -> OpenCV camera axes.
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])
#: a simulator pose below this height (m) is a fixture parked off the table (on the floor)
OFF_TABLE_Z = -0.05


def camera_pose_cv(model: Any, data: Any, camera: str) -> FloatArray:
    """4x4 pose of a MuJoCo camera in the world frame, OpenCV axes (z forward, y down)."""
    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if cid < 0:
        raise KeyError(f"no camera named {camera!r} in the model")
    T = np.eye(4)
    T[:3, :3] = np.asarray(data.cam_xmat[cid]).reshape(3, 3) @ MJ_TO_CV
    T[:3, 3] = data.cam_xpos[cid]
    return T


class MujocoRGBDCamera:
    """A fixed camera of a MuJoCo model rendered offscreen: RGB (uint8) and metric depth (float32).

    The renderer is created lazily (EGL context) and reused. Depth is rendered in its own pass:
    depth read back after an RGB pass is blended at outlines (measured). Pixels that see
    nothing (beyond the far plane) get depth 0, like a real sensor's missing return.

    ``fast``: no shadows and no multisampling. With software OpenGL (no GPU here) an RGB render
    of the robot world costs ~0.8 s with shadows and 4x multisampling, ~75 ms without; neither
    changes the geometry or the colours perception uses. Calibration keeps multisampling (it
    helps sub-pixel corners).
    """

    def __init__(
        self,
        model: Any,
        camera: str,
        width: int = 640,
        height: int = 480,
        noise: DepthNoise | None = None,
        seed: int = 0,
        fast: bool = False,
    ) -> None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        self.model = model
        self.camera = camera
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.camera_id < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
            raise KeyError(f"no camera named {camera!r}; cameras in the model: {names}")
        if width <= 0 or height <= 0:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(
                f"{width}x{height} exceeds the model's offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight} "
                "(raise visual/global offwidth/offheight)"
            )
        self.width = width
        self.height = height
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        fovy = float(model.cam_fovy[self.camera_id])
        self.intrinsics = CameraIntrinsics.from_fovy(width, height, fovy)
        self.fast = fast
        self._renderer: Any = None
        self._owner = 0
        # Sites are markers, not matter: a camera never sees them.
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0
        self._far = float(model.vis.map.zfar * model.stat.extent)

    def _get_renderer(self) -> Any:
        if self._renderer is not None and self._owner != threading.get_ident():
            raise RuntimeError(
                "this camera's OpenGL context belongs to another thread: render from the "
                "thread that first rendered, or close() the camera there first"
            )
        if self._renderer is None:
            self._owner = threading.get_ident()
            samples = int(self.model.vis.quality.offsamples)
            if self.fast:
                self.model.vis.quality.offsamples = 0
            try:
                self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
            finally:
                self.model.vis.quality.offsamples = samples
        return self._renderer

    def _update(self, data: Any) -> None:
        r = self._renderer
        r.update_scene(data, camera=self.camera_id, scene_option=self._option)
        if self.fast:
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False

    def render_rgb(self, data: Any) -> NDArray[np.uint8]:
        r = self._get_renderer()
        r.disable_depth_rendering()
        r.disable_segmentation_rendering()
        self._update(data)
        return np.asarray(r.render(), dtype=np.uint8).copy()

    def render_depth(self, data: Any) -> NDArray[np.float32]:
        r = self._get_renderer()
        r.disable_segmentation_rendering()
        r.enable_depth_rendering()
        self._update(data)
        depth = np.asarray(r.render(), dtype=np.float32).copy()
        r.disable_depth_rendering()
        depth[~np.isfinite(depth) | (depth >= 0.999 * self._far)] = 0.0
        if self.noise is not None:
            depth = self.noise.apply(depth, self.rng)
        return depth

    def render_segmentation(self, data: Any) -> NDArray[np.int32]:
        """Geom id per pixel (-1 = nothing); ground truth for evaluation, never for detection."""
        r = self._get_renderer()
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        self._update(data)
        seg = np.asarray(r.render())
        r.disable_segmentation_rendering()
        ids = seg[..., 0].astype(np.int32)
        ids[seg[..., 1] != 5] = -1  # mjOBJ_GEOM = 5
        return ids

    def capture(self, data: Any) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """RGB and depth of the current simulation state."""
        return self.render_rgb(data), self.render_depth(data)

    def true_pose(self, data: Any) -> FloatArray:
        """The camera's pose in the world (OpenCV axes) from the simulator: ground truth."""
        return camera_pose_cv(self.model, data, self.camera)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class SimulatedCamera:
    """The fixed side camera of the robot's world, rendered from a synchronised copy of it."""

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        noise: DepthNoise | None = None,
        self_filter: bool = True,
        seed: int = 0,
        objects: tuple[str, ...] | None = None,
        fast: bool = True,
    ) -> None:
        self.world = World(objects=objects if objects is not None else tuple(catalogue.CATALOGUE))
        self.finger_open = FINGER_OPEN
        self.camera = MujocoRGBDCamera(
            self.world.model, CAMERA_NAME, width, height, noise=noise, seed=seed, fast=fast
        )
        self.self_filter = self_filter
        m = self.world.model
        robot_bodies = {
            b
            for b in range(m.nbody)
            if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            and str(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)).startswith("iiwa/")
        }
        self.robot_geoms = np.array(
            [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in robot_bodies], dtype=np.int32
        )
        self.world.park(self.world.object_names)
        self._connected = True

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.camera.intrinsics

    def true_camera_pose(self) -> FloatArray:
        """Simulator's camera pose (base frame): ground truth, for scoring calibrations only."""
        return self.camera.true_pose(self.world.data)

    def sync(
        self,
        q: ArrayLike | None = None,
        gripper: float | None = None,
        objects: Mapping[str, ArrayLike] | None = None,
    ) -> None:
        """Set the copy to the robot's state: joints ``q``, gripper opening 0..1, object poses.

        Objects not in ``objects`` are taken off the table; unknown names raise.
        """
        w = self.world
        if objects is not None:
            for name in objects:
                w._check(name)
            w.park([n for n in w.object_names if n not in objects])
            w.place({n: np.asarray(p, dtype=np.float64) for n, p in objects.items()})
        if q is not None:
            qa = np.asarray(q, dtype=np.float64).reshape(-1)
            if qa.shape != (7,) or not np.all(np.isfinite(qa)):
                raise ValueError(f"joint state must be 7 finite numbers, got {q!r}")
            w.data.qpos[w.arm_qpos] = qa
        if gripper is not None:
            if not np.isfinite(gripper):
                raise ValueError("gripper opening must be finite")
            o = float(np.clip(gripper, 0.0, 1.0)) * self.finger_open
            w.data.qpos[w.finger_qpos] = [o, -o]
        mujoco.mj_forward(w.model, w.data)

    # -- CameraSource --------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        """Nothing to open: the renderer starts with the first frame (in the reading thread)."""
        self._connected = True

    def read(self) -> Frame:
        t0 = time.perf_counter()
        rgb, depth = self.camera.capture(self.world.data)
        if self.self_filter and len(self.robot_geoms):
            seg = self.camera.render_segmentation(self.world.data)
            depth[np.isin(seg, self.robot_geoms)] = 0.0
        return Frame(rgb, depth, self.camera.intrinsics, time.time(), (time.perf_counter() - t0) * 1e3)

    def disconnect(self) -> None:
        self._connected = False
        self.camera.close()


class BusSyncedCamera(SimulatedCamera):
    """The simulated camera of the running system: before each frame its copy of the world is
    set to the robot's simulator over the bus (see the module docstring).

    A frame fails with :class:`shared.bus.BusError` while the robot is not reachable.
    """

    def __init__(self, bus: Any, sync_timeout: float = 2.0, **options: Any) -> None:
        super().__init__(**options)
        self.bus = bus
        self.sync_timeout = sync_timeout
        #: the simulator's object poses at the last frame (what the simulated fixtures follow)
        self.sim_poses: dict[str, FloatArray] = {}

    def read(self) -> Frame:
        from shared.messages import Empty, SimSceneReply, StateReply

        keys = self.bus.keys
        reply = self.bus.get(keys.robot_scene, None, SimSceneReply, timeout=self.sync_timeout)
        state_reply = self.bus.get(keys.robot_state, Empty(), StateReply, timeout=self.sync_timeout)
        state = state_reply.state if state_reply.ok else None
        poses = {o.object_class if o.object_class != "unknown" else o.name: o.pose for o in reply.objects}
        known = set(self.world.object_names)
        skipped = sorted(set(poses) - known)
        if skipped:
            log.warning("simulator objects unknown to the camera's world, not rendered: %s", skipped)
        self.sync(
            q=state.q if state is not None else None,
            gripper=state.gripper if state is not None else None,
            objects={n: p for n, p in poses.items() if n in known},
        )
        self.sim_poses = {n: np.asarray(p, dtype=np.float64) for n, p in poses.items()}
        return super().read()


def declarations_in_simulation(
    configured: list[DeclaredObject], sim_poses: Mapping[str, ArrayLike]
) -> list[DeclaredObject]:
    """The declarations a person would write after the simulator moved the fixtures.

    In simulation the layouts move (or park) the measurement unit: the simulator plays the person
    who moves a fixture and updates its declaration. A fixture parked off the table (below
    :data:`OFF_TABLE_Z`) is not declared; a declaration the simulator says nothing about stays
    as configured. Perception only ever reads the declarations; detection never uses them.
    """
    updated: list[DeclaredObject] = []
    for d in configured:
        pose = sim_poses.get(d.object_class)
        if pose is None:
            updated.append(d)
        elif float(np.asarray(pose)[2]) > OFF_TABLE_Z:
            updated.append(DeclaredObject(d.name, d.object_class, np.asarray(pose, dtype=float)))
    return updated


class SimulatedDeclarations:
    """Where perception's declarations come from in simulation: the configured ones, updated
    to where the simulator put the fixtures at the camera's last frame."""

    def __init__(self, camera: BusSyncedCamera, configured: list[DeclaredObject]) -> None:
        self.camera = camera
        self.configured = list(configured)

    def __call__(self) -> list[DeclaredObject]:
        return declarations_in_simulation(self.configured, self.camera.sim_poses)


def make_camera_source(
    bus: Any = None,
    *,
    width: int = 640,
    height: int = 480,
    depth_noise: bool = False,
    seed: int = 0,
) -> SimulatedCamera:
    """``--camera sim``: the simulated camera, synchronised over ``bus`` when one is given."""
    noise = DepthNoise() if depth_noise else None
    if bus is None:
        return SimulatedCamera(width=width, height=height, noise=noise, seed=seed)
    return BusSyncedCamera(bus, width=width, height=height, noise=noise, seed=seed)


def make_declarations(camera: Any, configured: list[DeclaredObject]) -> Any:
    """Perception's declarations in simulation (see :class:`SimulatedDeclarations`)."""
    if isinstance(camera, BusSyncedCamera):
        return SimulatedDeclarations(camera, configured)
    return lambda: list(configured)


def calibration_run(**options: Any) -> Any:
    """``skillweave calibrate``: :func:`services.sim.calibration.calibrate_in_simulation`'s run
    (calibration, views tried and used, error against the simulator's true camera pose)."""
    from services.sim.calibration import calibrate_in_simulation

    return calibrate_in_simulation(**options)


def calibrate(views: int = 15, **options: Any) -> Any:
    """Hand-eye calibration of the simulated camera (what perception runs when it has none):
    :func:`services.sim.calibration.calibrate_in_simulation`'s calibration, its error against the
    simulator's true camera pose in ``truth_error``."""
    from services.sim.calibration import calibrate_in_simulation

    return calibrate_in_simulation(views=views, **options).calibration


def offline_scene(
    seed: int,
    n_objects: int | None = None,
    calibration: CameraCalibration | None = None,
    noise: bool = False,
    declared: list[DeclaredObject] | None = None,
) -> tuple[Capture, dict[str, FloatArray], PerceptionSystem]:
    """A random simulated scene, captured and perceived without the bus.

    The declared objects are put into the simulated world where they are declared (so the scene
    is consistent) and random objects are placed around them. Returns the capture, the
    simulator's true object poses (for scoring only) and the system.
    """
    rng = np.random.default_rng(seed)
    cam = SimulatedCamera(noise=DepthNoise() if noise else None, seed=seed)
    pool = [n for n in catalogue.names(detectable_only=True) if catalogue.get(n).ycb_id]
    k = n_objects if n_objects is not None else int(rng.integers(2, 5))
    if not 1 <= k <= len(pool):
        raise ValueError(f"n_objects must be in 1..{len(pool)}, got {k}")
    names = list(rng.choice(pool, size=k, replace=False))
    decl = list(declared or [])
    fixed = {d.object_class: d.pose for d in decl}
    truth = cam.world.random_scene(rng, names=names, fixed=fixed)
    for d in decl:
        truth.pop(d.object_class, None)
    cal = calibration if calibration is not None else obtain_calibration()
    system = PerceptionSystem(cam, cal, decl)
    return system.capture(), truth, system
