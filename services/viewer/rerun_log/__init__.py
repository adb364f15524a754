"""Bus messages → rerun: what the live view draws, as plain functions of a message.

Why a package of its own: the bridge (``service.py``) and the recording viewer both draw the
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

Parts: :mod:`.logger` (:class:`RerunLogger`), :mod:`.style` (colours, blueprint, recording),
:mod:`.primitives` (meshes, ellipsoids, labels, transforms), :mod:`.describe` (event text).
Import from ``services.viewer.rerun_log``.
"""

from __future__ import annotations

from .logger import DRAWN_TYPES, RerunLogger
from .primitives import covariance_ellipsoids, subsample_indices
from .style import APPLICATION_ID, TASK_PALETTE, blueprint, new_recording, task_color

__all__ = [
    "APPLICATION_ID",
    "DRAWN_TYPES",
    "TASK_PALETTE",
    "RerunLogger",
    "blueprint",
    "covariance_ellipsoids",
    "new_recording",
    "subsample_indices",
    "task_color",
]
