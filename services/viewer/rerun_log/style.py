"""How the view looks: the application id, colours, the blueprint of views and where the 3D
camera starts."""

import rerun as rr
import rerun.blueprint as rrb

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
