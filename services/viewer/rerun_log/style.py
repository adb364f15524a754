"""How the view looks: the application id, colours, the blueprint of views and where the 3D
camera starts."""

import zlib

import rerun as rr
import rerun.blueprint as rrb

APPLICATION_ID = "skillweave"

# Colours (RGB 0..255): one per demonstrated task (task_color), the rest for the live entities.
#: the tasks' palette; none of it is a live entity's colour below
TASK_PALETTE: tuple[tuple[int, int, int], ...] = (
    (66, 135, 245),  # blue
    (245, 166, 35),  # orange
    (155, 89, 182),  # purple
    (26, 188, 156),  # teal
    (241, 196, 15),  # yellow
    (233, 30, 99),  # pink
    (121, 85, 72),  # brown
    (0, 150, 136),  # dark cyan
)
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


def task_color(task: str | None) -> tuple[int, int, int]:
    """The colour a task's demonstrations are drawn in.

    The tasks of the task registry (``tasks/*.yaml``) take the palette in the registry's order, so
    the tasks of one folder differ in colour (the first eight); any other name takes one of the
    entries they leave by a stable hash of the name (crc32: the same colour in every process and
    session), so no task is named here. No task (an unnamed demonstration): grey.
    """
    if not task:
        return DEFAULT_TASK_COLOR
    from shared.tasks import TaskError, registry

    try:
        names = registry().names()
    except TaskError:  # no readable task folder: the viewer still draws, by the hash
        names = ()
    if task in names and names.index(task) < len(TASK_PALETTE):
        return TASK_PALETTE[names.index(task)]
    free = TASK_PALETTE[len(names) :] or TASK_PALETTE
    return free[zlib.crc32(task.encode("utf-8")) % len(free)]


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
