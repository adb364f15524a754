"""The :class:`RerunLogger`: one message, the rerun calls that draw it."""

import logging
import math
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from shared.messages import (
    CameraImage,
    DemonstrationRecorded,
    ExecutionAborted,
    ExecutionFinished,
    ExecutionProgress,
    Message,
    NamedFrame,
    PlanComputed,
    RobotState,
    Scene,
    SceneReply,
    Trajectory,
)

from .describe import DESCRIBED_TYPES, describe
from .primitives import (
    catalogue_name,
    covariance_ellipsoids,
    entity_name,
    object_mesh,
    pose_transform,
    short_label,
    subsample_indices,
)
from .style import (
    ELLIPSOID_COLOR,
    GRIPPER_COLOR,
    OBJECT_COLOR,
    PATH_COLOR,
    PLAN_COLOR,
    TRACKING_COLOR,
    task_color,
)

log = logging.getLogger(__name__)


def demonstration_frames(msg: DemonstrationRecorded) -> list[NamedFrame]:
    """The frames a demonstration is learned in, to draw on it.

    A recording carries the scene at its start; the frames are the skill engine's to derive
    (:func:`services.skills.scene_frames.recorded_frames`, the rule training applies), so the view
    shows exactly the frames the skill is trained in. A recording the engine cannot derive frames
    from (no scene, an object missing, a task not in this registry) is drawn without them.
    """
    from services.skills.errors import DemonstrationError
    from services.skills.scene_frames import recorded_frames

    try:
        names, poses = recorded_frames(msg.task, msg.frames, msg.scene)
    except (DemonstrationError, ValueError) as exc:
        log.debug("no frames drawn for %s: %s", msg.episode_id, exc)
        return []
    return [NamedFrame(name=n, pose=p) for n, p in zip(names, poses, strict=True)]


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
        self.rec.log("world/camera", pose_transform(pose))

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
                pose_transform(obj.pose),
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
        color = task_color(msg.task)
        path = f"world/demos/{entity_name(msg.task)}/{entity_name(msg.episode_id)}"
        # no text: demonstrations start and end together, so their labels overlap into clutter; the
        # colour is the task's (task_color) and the entity path, shown on hover, names the episode
        self.rec.log(path, rr.LineStrips3D([msg.pose[:, :3]], colors=[color], radii=[0.0015]))
        self._frames(f"{path}/frames", demonstration_frames(msg), set(), scale=0.4)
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

    def _frames(
        self, base: str, frames: Sequence[NamedFrame], known: set[str], scale: float = 0.75
    ) -> set[str]:
        """Task frames as unlabelled axes: they sit on the objects, whose labels already name them."""
        present: set[str] = set()
        for frame in frames:
            path = f"{base}/{entity_name(frame.name)}"
            present.add(path)
            self.rec.log(
                path,
                pose_transform(frame.pose),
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
                pose_transform(msg.ee_pose),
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
        text, level = describe(msg)
        if isinstance(msg, (ExecutionFinished, ExecutionAborted)):
            self._log_path()  # the final shape, even if the last points came within ee_period_s
        self.rec.log("log/events", rr.TextLog(text, level=level))
        return True


_HANDLERS: dict[type[Message], Any] = {
    CameraImage: RerunLogger._camera_image,
    Scene: RerunLogger._scene,
    SceneReply: RerunLogger._scene_reply,
    DemonstrationRecorded: RerunLogger._demonstration,
    PlanComputed: RerunLogger._plan,
    RobotState: RerunLogger._robot_state,
    ExecutionProgress: RerunLogger._progress,
    **{t: RerunLogger._text for t in DESCRIBED_TYPES},
}

#: Message types the viewer draws.
DRAWN_TYPES: tuple[str, ...] = tuple(sorted(t.TYPE for t in _HANDLERS))
