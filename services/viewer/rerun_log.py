"""Bus messages → rerun: what the live view draws, as plain functions of a message.

Why a module of its own: the bridge (``service.py``) and the recording viewer both draw the
same things, and drawing must be testable without a bus — build messages, log them into a
``RecordingStream`` that saves an ``.rrd``, read the file back and count entities.

Entity layout (all in the robot base frame, metres; ``world`` is the base frame):

- ``world/camera`` — camera pose (``Transform3D``) and intrinsics (``Pinhole``);
  ``world/camera/image`` the RGB image, ``world/camera/depth`` the depth image (metres).
- ``world/objects/<name>`` — each detected object's frame (``Transform3D`` + short
  ``TransformAxes3D``) and its one label (a ``Points3D`` anchor just above the object: the only
  label an object gets); ``…/mesh`` its catalogue mesh (``Mesh3D``, the YCB scan or our own
  model, in the object frame whose origin is the bottom-face centre), logged once per
  appearance; ``…/box`` the bounding box (``Boxes3D``) for objects the catalogue has no mesh
  for. Objects that leave the scene are cleared.
- ``world/demos/<task>/<episode>`` — a demonstration's end-effector path (``LineStrips3D``, the
  task's colour, no label: ten demonstrations start and end together and their labels overlapped
  into clutter). Its task frames are unlabelled axes; the objects' labels name them.
- ``world/plan/path`` — the latest predicted trajectory (``LineStrips3D``);
  ``world/plan/covariance`` its position covariance ellipsoids (``Ellipsoids3D``, ``sigma``
  standard deviations, at most ``max_ellipsoids`` evenly spaced along the path);
  ``world/plan/frames/<name>`` the frames the prediction was conditioned on.
- ``world/robot/arm/link_0`` … ``link_7`` and ``world/robot/gripper/{hand,finger_left,
  finger_right}`` — the arm and the Panda gripper: each link's mesh (``Mesh3D``, from the
  robosuite MJCF, see :mod:`services.viewer.robot_model`) logged once, and its pose
  (``Transform3D``) from ``RobotState.q`` and ``.gripper`` by MuJoCo's forward kinematics, at
  most every ``arm_period_s`` of simulated time and only when the joints moved.
- ``world/robot/ee`` — the end-effector frame; ``world/robot/path`` the executed path of the
  current execution (decimated: a point every ``path_step_m`` metres, at most
  ``max_path_points``).
- ``plots/tracking_error_mm`` (``ExecutionProgress``, drawn as line and points, so even a
  single sample shows) and ``plots/gripper`` — time series, each in its own view (their scales,
  millimetres and 0..1, differ).
- ``log/events`` — one text line per event (executions, e-stops, tool calls, errors).

Timelines: ``time`` (the message's time: the envelope's creation time live, the MCAP log time
in a recording) and ``sim_time`` (seconds of simulated time, from robot state).
"""

from __future__ import annotations

import functools
import logging
import math
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from shared import objects as catalogue
from shared.geometry import matrix_to_quat
from shared.messages import (
    AgentMessage,
    CameraImage,
    DemonstrationRecorded,
    EpisodeStarted,
    EpisodeStopped,
    ErrorEvent,
    EStopTriggered,
    ExecutionAborted,
    ExecutionFinished,
    ExecutionProgress,
    ExecutionRejected,
    ExecutionStarted,
    Message,
    NamedFrame,
    PlanComputed,
    RobotState,
    Scene,
    SceneReply,
    SkillCombined,
    SkillTrained,
    ToolCallMade,
    Trajectory,
)

log = logging.getLogger(__name__)

APPLICATION_ID = "skillweave"

# Colours (RGB 0..255): one per demonstrated task, the rest for the live entities.
TASK_COLORS: dict[str, tuple[int, int, int]] = {
    "grasp_and_place": (66, 135, 245),
    "grasp_and_pour": (245, 166, 35),
    "insert_ring": (155, 89, 182),
}
DEFAULT_TASK_COLOR = (120, 120, 120)
PLAN_COLOR = (46, 204, 113)
ELLIPSOID_COLOR = (46, 204, 113, 90)
PATH_COLOR = (231, 76, 60)
OBJECT_COLOR = (200, 200, 200)
TRACKING_COLOR = (231, 76, 60)
GRIPPER_COLOR = (52, 152, 219)
#: where the web viewer's 3D camera starts: in front of the table, right of the arm, looking at the workspace
EYE_POSITION = (1.4, -1.1, 0.9)
EYE_TARGET = (0.35, 0.0, 0.3)


def blueprint() -> rrb.Blueprint:
    """The default layout: the 3D workspace large; camera, tracking error and event log beside it."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin="/world",
                name="Workspace",
                eye_controls=rrb.EyeControls3D(
                    position=EYE_POSITION, look_target=EYE_TARGET, eye_up=(0, 0, 1)
                ),
            ),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/world/camera", name="Camera"),
                rrb.TimeSeriesView(origin="/plots/tracking_error_mm", name="Tracking error (mm)"),
                rrb.TimeSeriesView(origin="/plots/gripper", name="Gripper opening (1 = open)"),
                rrb.TextLogView(origin="/log", name="Events"),
                row_shares=[3, 2, 1, 2],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def new_recording(application_id: str = APPLICATION_ID) -> rr.RecordingStream:
    """A fresh recording stream with its own id (never the global one)."""
    import uuid

    return rr.RecordingStream(application_id, recording_id=uuid.uuid4())


def entity_name(name: str) -> str:
    """A name made safe as one entity-path part (object and skill names may contain anything)."""
    return rr.escape_entity_path_part(name) if name else "_"


def covariance_ellipsoids(cov: np.ndarray, sigma: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Half-sizes (N, 3) and quaternions (N, 4, xyzw) of the ``sigma`` ellipsoids of 3x3 covariances.

    Eigen-decomposition: the axes are the eigenvectors, the half-lengths ``sigma * sqrt(λ)``.
    Tiny negative eigenvalues from round-off are clipped to zero; the eigenvector basis is made
    right-handed so it is a rotation.
    """
    cov = np.asarray(cov, dtype=float)
    if cov.ndim != 3 or cov.shape[1:] != (3, 3):
        raise ValueError(f"covariances must have shape (N, 3, 3), got {cov.shape}")
    sym = 0.5 * (cov + np.transpose(cov, (0, 2, 1)))
    eigvals, eigvecs = np.linalg.eigh(sym)
    half = sigma * np.sqrt(np.clip(eigvals, 0.0, None))
    det = np.linalg.det(eigvecs)
    eigvecs[:, :, 2] *= np.where(det < 0, -1.0, 1.0)[:, None]
    quats = np.stack([matrix_to_quat(R) for R in eigvecs]) if len(eigvecs) else np.zeros((0, 4))
    return half, quats


def catalogue_name(object_class: str, name: str) -> str | None:
    """The catalogue entry an object is drawn as: its class, else its name, else ``None`` (unknown)."""
    for candidate in (object_class, name):
        if candidate in catalogue.CATALOGUE:
            return candidate
    return None


@functools.cache
def object_mesh(name: str) -> rr.Mesh3D:
    """The catalogue mesh of ``name`` (YCB scan or our own model) as a shaded, coloured ``Mesh3D``."""
    from services.viewer.robot_model import vertex_normals

    vertices, faces = catalogue.load_mesh(name)
    color = tuple(int(round(255 * c)) for c in catalogue.get(name).color[:3])
    return rr.Mesh3D(
        vertex_positions=np.asarray(vertices, dtype=np.float32),
        triangle_indices=np.asarray(faces, dtype=np.uint32),
        vertex_normals=vertex_normals(np.asarray(vertices), np.asarray(faces, dtype=np.int64)).astype(
            np.float32
        ),
        albedo_factor=color,
    )


def short_label(name: str) -> str:
    """An object's label: its name with spaces (``master chef can 2``), nothing appended."""
    return name.replace("_", " ")


def _transform(pose: np.ndarray) -> rr.Transform3D:
    """A ``[x, y, z, qx, qy, qz, qw]`` pose as a rerun transform (child in parent)."""
    pose = np.asarray(pose, dtype=np.float64)
    return rr.Transform3D(translation=pose[:3], quaternion=rr.Quaternion(xyzw=pose[3:]))


def subsample_indices(n: int, k: int) -> np.ndarray:
    """At most ``k`` indices spread evenly over ``range(n)``, first and last included."""
    if n <= 0 or k <= 0:
        return np.zeros(0, dtype=int)
    if n <= k:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(int))


@dataclass
class _Path:
    """The executed end-effector path of one execution, decimated by distance."""

    execution_id: str | None = None
    points: list[np.ndarray] = field(default_factory=list)
    last_logged_t: float = -math.inf
    #: the latest position seen (drawn as the path's end, even when closer than a step)
    last: np.ndarray | None = None


class RerunLogger:
    """Draws skillweave messages into one :class:`rerun.RecordingStream`.

    ``log(message, stamp)`` picks the drawing for the message type and returns whether it drew
    anything (messages it does not draw, like 1 Hz status counters, return ``False``).
    Thread-safe: the bus delivers from several worker threads.
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        sigma: float = 2.0,
        max_ellipsoids: int = 30,
        path_step_m: float = 0.002,
        max_path_points: int = 5000,
        ee_period_s: float = 0.05,
        axis_length: float = 0.08,
        jpeg_quality: int | None = 85,
        log_depth: bool = True,
        draw_arm: bool = True,
        arm_period_s: float = 1.0 / 30.0,
        object_meshes: bool = True,
    ) -> None:
        if (
            sigma <= 0
            or max_ellipsoids < 0
            or path_step_m < 0
            or max_path_points < 2
            or ee_period_s < 0
            or arm_period_s < 0
        ):
            raise ValueError(
                "sigma > 0, max_ellipsoids >= 0, path_step_m >= 0, max_path_points >= 2, ee_period_s >= 0, "
                "arm_period_s >= 0"
            )
        self.rec = rec
        self.sigma = sigma
        self.max_ellipsoids = max_ellipsoids
        self.path_step_m = path_step_m
        self.max_path_points = max_path_points
        self.ee_period_s = ee_period_s
        self.axis_length = axis_length
        self.jpeg_quality = jpeg_quality
        self.log_depth = log_depth
        self.draw_arm = draw_arm
        self.arm_period_s = arm_period_s
        self.object_meshes = object_meshes
        #: why the arm is not drawn (robosuite missing, ...): ``None`` while it is
        self.arm_error: str | None = None
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()
        #: object entity path -> the catalogue mesh drawn there (``None``: drawn as a box)
        self._objects: dict[str, str | None] = {}
        self._plan_frames: set[str] = set()
        self._path = _Path()
        self._last_ee_t = -math.inf
        self._last_arm_t = -math.inf
        self._last_arm_q: np.ndarray | None = None
        self._arm_mesh_t: float | None = None  # sim time the link meshes were logged at
        self._pending_arm: RobotState | None = None
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        # each plot's look, once: the tracking error with markers, so that a single sample shows too
        self.rec.log(
            "plots/tracking_error_mm",
            rr.SeriesLines(colors=[TRACKING_COLOR], names=["tracking error (mm)"], widths=[2.0]),
            rr.SeriesPoints(colors=[TRACKING_COLOR], names=["tracking error (mm)"], marker_sizes=[3.0]),
            static=True,
        )
        self.rec.log(
            "plots/gripper",
            rr.SeriesLines(colors=[GRIPPER_COLOR], names=["gripper opening"], widths=[2.0]),
            static=True,
        )

    # -- dispatch -------------------------------------------------------------------------
    def log(self, message: Message, stamp: float | None = None) -> bool:
        """Draw one message at ``stamp`` (unix seconds; ``None``: leave the time as it is)."""
        handler = _HANDLERS.get(type(message))
        if handler is None:
            return False
        with self._lock:
            if stamp is not None:
                self.rec.set_time("time", timestamp=float(stamp))
            drew = bool(handler(self, message))
            if drew:
                self.counts[message.TYPE] = self.counts.get(message.TYPE, 0) + 1
            return drew

    def log_all(self, items: Iterable[tuple[Message, float | None]]) -> int:
        """Draw many ``(message, stamp)`` pairs; returns how many were drawn."""
        return sum(self.log(m, t) for m, t in items)

    # -- perception -----------------------------------------------------------------------
    def _camera_image(self, msg: CameraImage) -> bool:
        h, w = msg.rgb.shape[:2]
        self._camera_pose(msg.camera_pose)
        self.rec.log(
            "world/camera",
            rr.Pinhole(
                image_from_camera=msg.intrinsics,
                resolution=[w, h],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.15,
            ),
        )
        image = rr.Image(msg.rgb)
        self.rec.log("world/camera/image", image.compress(self.jpeg_quality) if self.jpeg_quality else image)
        if self.log_depth and msg.depth is not None:
            depth = np.nan_to_num(msg.depth, nan=0.0, posinf=0.0, neginf=0.0)
            self.rec.log("world/camera/depth", rr.DepthImage(depth, meter=1.0))
        return True

    def _camera_pose(self, pose: np.ndarray) -> None:
        self.rec.log("world/camera", _transform(pose))

    def _scene(self, msg: Scene) -> bool:
        if msg.camera_pose is not None:
            self._camera_pose(msg.camera_pose)
        present: dict[str, str | None] = {}
        for obj in msg.objects:
            path = f"world/objects/{entity_name(obj.name)}"
            size = np.asarray(obj.size, dtype=float)
            mesh = catalogue_name(obj.object_class, obj.name) if self.object_meshes else None
            present[path] = mesh
            # one label per object, on the object's own entity, just above its top
            self.rec.log(
                path,
                _transform(obj.pose),
                rr.TransformAxes3D(self.axis_length * 0.5),
                rr.Points3D(
                    [[0.0, 0.0, float(size[2]) + 0.02]],
                    radii=[0.002],
                    colors=[OBJECT_COLOR],
                    labels=[short_label(obj.name)],
                    show_labels=True,
                ),
            )
            seen = path in self._objects
            before = self._objects.get(path)
            if mesh is not None:
                if not seen or before != mesh:  # newly seen (or seen as something else): its mesh, once
                    self.rec.log(f"{path}/mesh", object_mesh(mesh))
                    if seen and before is None:
                        self.rec.log(f"{path}/box", rr.Clear(recursive=False))
            else:
                if seen and before is not None:
                    self.rec.log(f"{path}/mesh", rr.Clear(recursive=False))
                self.rec.log(
                    f"{path}/box",
                    rr.Boxes3D(
                        half_sizes=[size / 2.0], centers=[[0.0, 0.0, size[2] / 2.0]], colors=[OBJECT_COLOR]
                    ),
                )
        for gone in set(self._objects) - set(present):
            for entity in (gone, f"{gone}/mesh", f"{gone}/box"):  # flat clears (recursive is deprecated)
                self.rec.log(entity, rr.Clear(recursive=False))
        self._objects = present
        return True

    def _scene_reply(self, msg: SceneReply) -> bool:
        drew = False
        if msg.image is not None:
            drew |= self._camera_image(msg.image)
        if msg.scene is not None:
            drew |= self._scene(msg.scene)
        return drew

    # -- demonstrations and plans ---------------------------------------------------------
    def _demonstration(self, msg: DemonstrationRecorded) -> bool:
        color = TASK_COLORS.get(msg.task, DEFAULT_TASK_COLOR)
        path = f"world/demos/{entity_name(msg.task)}/{entity_name(msg.episode_id)}"
        # no text: demonstrations start and end together, so their labels overlap into clutter; the
        # colour is the task's (TASK_COLORS) and the entity path, shown on hover, names the episode
        self.rec.log(path, rr.LineStrips3D([msg.pose[:, :3]], colors=[color], radii=[0.0015]))
        self._frames(f"{path}/frames", msg.frames, set(), scale=0.4)
        # where the person closed or opened the gripper: the moments a skill's frames matter most
        closed = np.asarray(msg.gripper) < 0.5
        switches = np.nonzero(np.diff(closed.astype(np.int8)))[0] + 1
        if len(switches):
            self.rec.log(
                f"{path}/gripper",
                rr.Points3D(
                    msg.pose[switches, :3],
                    # closing dark, opening light: no text (ten demonstrations' labels overlap into clutter)
                    colors=[tuple(int(c * 0.5) for c in color) if closed[i] else color for i in switches],
                    radii=[0.005],
                ),
            )
        return True

    def _frames(self, base: str, frames: list[NamedFrame], known: set[str], scale: float = 0.75) -> set[str]:
        """Task frames as unlabelled axes: they sit on the objects, whose labels already name them."""
        present: set[str] = set()
        for frame in frames:
            path = f"{base}/{entity_name(frame.name)}"
            present.add(path)
            self.rec.log(
                path,
                _transform(frame.pose),
                rr.TransformAxes3D(self.axis_length * scale, show_frame=False),
            )
        for gone in known - present:
            self.rec.log(gone, rr.Clear(recursive=False))
        return present

    def _trajectory(self, base: str, traj: Trajectory, label: str) -> None:
        positions = traj.pose[:, :3]
        self.rec.log(
            f"{base}/path", rr.LineStrips3D([positions], colors=[PLAN_COLOR], radii=[0.003], labels=[label])
        )
        if traj.position_cov is not None and len(traj.position_cov) != len(positions):
            raise ValueError(f"{len(traj.position_cov)} covariances for {len(positions)} poses")
        if traj.position_cov is not None and self.max_ellipsoids > 0:
            idx = subsample_indices(len(traj.position_cov), self.max_ellipsoids)
            half, quats = covariance_ellipsoids(traj.position_cov[idx], self.sigma)
            self.rec.log(
                f"{base}/covariance",
                rr.Ellipsoids3D(
                    centers=positions[idx],
                    half_sizes=half,
                    quaternions=[rr.Quaternion(xyzw=q) for q in quats],
                    colors=[ELLIPSOID_COLOR],
                    fill_mode=rr.components.FillMode.TransparentFillMajorWireframe,
                ),
            )
        else:
            self.rec.log(f"{base}/covariance", rr.Clear(recursive=False))

    def _plan(self, msg: PlanComputed) -> bool:
        n = len(msg.trajectory.t)
        if n == 0 or len(msg.trajectory.pose) != n:
            raise ValueError(
                f"plan {msg.skill!r} has {n} times and {len(msg.trajectory.pose)} poses: nothing to draw"
            )
        self._trajectory("world/plan", msg.trajectory, msg.skill)
        self._plan_frames = self._frames("world/plan/frames", msg.frames, self._plan_frames)
        self.rec.log(
            "log/events",
            rr.TextLog(
                f"plan {msg.skill}: {len(msg.trajectory.t)} points, {msg.trajectory.t[-1]:.1f} s",
                level="INFO",
            ),
        )
        return True

    # -- robot ----------------------------------------------------------------------------
    def _robot_state(self, msg: RobotState) -> bool:
        self.rec.set_time("sim_time", duration=float(msg.t_sim))
        drew = False
        if msg.t_sim - self._last_ee_t >= self.ee_period_s - 1e-9 or msg.t_sim < self._last_ee_t:
            self._last_ee_t = msg.t_sim
            self.rec.log(
                "world/robot/ee",
                _transform(msg.ee_pose),
                rr.TransformAxes3D(self.axis_length * 0.5),
            )
            self.rec.log("plots/gripper", rr.Scalars(float(msg.gripper)))
            drew = True
        if self.draw_arm and (
            msg.t_sim - self._last_arm_t >= self.arm_period_s - 1e-9 or msg.t_sim < self._last_arm_t
        ):
            drew |= self._arm(msg)
            self._pending_arm = None
        elif self.draw_arm:
            self._pending_arm = msg  # drawn by finish() if it turns out to be the last one
        if msg.execution_id is None:
            return drew
        path = self._path
        if msg.execution_id != path.execution_id:
            self._path = path = _Path(execution_id=msg.execution_id)
        p = np.asarray(msg.ee_pose, dtype=np.float64)[:3]
        path.last = p
        if path.points and float(np.linalg.norm(p - path.points[-1])) < self.path_step_m:
            return drew
        path.points.append(p)
        if len(path.points) > self.max_path_points:  # keep the shape: drop every other point
            path.points = path.points[::2]
        if msg.t_sim - path.last_logged_t >= self.ee_period_s - 1e-9 or len(path.points) == 2:
            path.last_logged_t = msg.t_sim
            self._log_path()
        return True

    def _arm(self, msg: RobotState) -> bool:
        """Pose the arm's link meshes from the joint angles (forward kinematics in MuJoCo)."""
        from services.viewer.robot_model import arm_model

        joints = np.append(np.asarray(msg.q, dtype=np.float64), float(msg.gripper))
        restarted = msg.t_sim < self._last_arm_t  # a new simulation: its clock starts again
        self._last_arm_t = msg.t_sim
        if (
            not restarted
            and self._last_arm_q is not None
            and np.allclose(joints, self._last_arm_q, atol=1e-5)
        ):
            return False  # at rest: the last pose still holds
        try:
            model = arm_model()
        except Exception as exc:  # noqa: BLE001 - no robosuite, unreadable MJCF: draw the rest
            self.draw_arm = False
            self.arm_error = f"{type(exc).__name__}: {exc}"
            log.warning("the arm is not drawn: %s", self.arm_error)
            return False
        poses = model.poses(msg.q, msg.gripper)
        if self._arm_mesh_t is None or restarted:
            # the meshes once (again only when the simulated clock restarts, so they exist on sim_time
            # from then on); not static, so that they do not sit at the base before the first pose
            self._arm_mesh_t = msg.t_sim
            for link in model.links:
                self.rec.log(
                    f"world/robot/{link.entity}",
                    rr.Mesh3D(
                        vertex_positions=link.vertices,
                        triangle_indices=link.faces,
                        vertex_normals=link.normals,
                        albedo_factor=link.color,
                    ),
                )
        for entity, (position, quat) in poses.items():
            self.rec.log(
                f"world/robot/{entity}",
                rr.Transform3D(translation=position, quaternion=rr.Quaternion(xyzw=quat)),
            )
        self._last_arm_q = joints
        return True

    def finish(self) -> None:
        """Draw the executed path's final shape (call at the end of a recording or before closing)."""
        with self._lock:
            self._log_path()
            pending, self._pending_arm = self._pending_arm, None
            if pending is not None and self.draw_arm:
                self.rec.set_time("sim_time", duration=float(pending.t_sim))
                self._arm(pending)

    def _log_path(self) -> None:
        points = list(self._path.points)
        last = self._path.last
        if points and last is not None and not np.array_equal(points[-1], last):
            points.append(last)
        if len(points) >= 2:
            self.rec.log(
                "world/robot/path", rr.LineStrips3D([np.asarray(points)], colors=[PATH_COLOR], radii=[0.002])
            )

    def _progress(self, msg: ExecutionProgress) -> bool:
        self.rec.set_time("sim_time", duration=float(msg.t_sim))
        self.rec.log("plots/tracking_error_mm", rr.Scalars(float(msg.tracking_error_mm)))
        return True

    # -- events as text -------------------------------------------------------------------
    def _text(self, msg: Message) -> bool:
        text, level = _describe(msg)
        if isinstance(msg, (ExecutionFinished, ExecutionAborted)):
            self._log_path()  # the final shape, even if the last points came within ee_period_s
        self.rec.log("log/events", rr.TextLog(text, level=level))
        return True


def _describe(msg: Message) -> tuple[str, str]:
    if isinstance(msg, ExecutionStarted):
        return f"execution {msg.execution_id[:8]} started: {msg.skill or '-'}, {msg.duration:.1f} s", "INFO"
    if isinstance(msg, ExecutionFinished):
        return (
            f"execution {msg.execution_id[:8]} finished: rms {msg.rms_error_mm:.1f} mm, "
            f"max {msg.max_error_mm:.1f} mm"
        ), "INFO"
    if isinstance(msg, ExecutionAborted):
        return f"execution {msg.execution_id[:8]} aborted: {msg.reason}", "WARN"
    if isinstance(msg, ExecutionRejected):
        return f"execution {msg.execution_id[:8]} rejected: {'; '.join(msg.reasons)}", "WARN"
    if isinstance(msg, EStopTriggered):
        return f"E-STOP from {msg.source}: {msg.reason}", "ERROR"
    if isinstance(msg, ToolCallMade):
        state = "valid" if msg.valid else f"invalid ({msg.error})"
        return f"tool call {msg.call.name}({msg.call.arguments}) attempt {msg.attempt}: {state}", "INFO"
    if isinstance(msg, AgentMessage):
        return f"{msg.role}: {msg.text}", "INFO"
    if isinstance(msg, ErrorEvent):
        return f"{msg.source} {msg.kind} error on {msg.key}: {msg.error}", "ERROR"
    if isinstance(msg, EpisodeStarted):
        return f"episode {msg.episode_id[:8]} started ({msg.kind}, {msg.task or msg.skill or '-'})", "DEBUG"
    if isinstance(msg, EpisodeStopped):
        return f"episode {msg.episode_id[:8]} {msg.outcome} {msg.reason}".rstrip(), "DEBUG"
    if isinstance(msg, SkillTrained):
        return f"skill {msg.name} trained from {msg.n_demos} demonstrations", "INFO"
    if isinstance(msg, SkillCombined):
        return f"skill {msg.name} combined from {msg.sources}", "INFO"
    return msg.TYPE, "DEBUG"


_HANDLERS: dict[type[Message], Any] = {
    CameraImage: RerunLogger._camera_image,
    Scene: RerunLogger._scene,
    SceneReply: RerunLogger._scene_reply,
    DemonstrationRecorded: RerunLogger._demonstration,
    PlanComputed: RerunLogger._plan,
    RobotState: RerunLogger._robot_state,
    ExecutionProgress: RerunLogger._progress,
    **{
        t: RerunLogger._text
        for t in (
            ExecutionStarted,
            ExecutionFinished,
            ExecutionAborted,
            ExecutionRejected,
            EStopTriggered,
            ToolCallMade,
            AgentMessage,
            ErrorEvent,
            EpisodeStarted,
            EpisodeStopped,
            SkillTrained,
            SkillCombined,
        )
    },
}

#: Message types the viewer draws.
DRAWN_TYPES: tuple[str, ...] = tuple(sorted(t.TYPE for t in _HANDLERS))
