"""The evaluation's and the demo's randomised scenes are the robot's sim-only layouts.

They live in :mod:`services.robot.layouts` (the robot's ``sim_layout`` verb runs them in its
control thread); this module re-exports them for the in-process evaluation.
"""

from services.robot.layouts import (
    EVAL_UNIT_X,
    EVAL_UNIT_Y,
    EVAL_UNIT_YAW,
    EVAL_X,
    EVAL_Y,
    LAYOUTS,
    PLACE_REACH_R,
    PLACE_X,
    PLACE_Y,
    POUR_BOX_X,
    POUR_BOX_Y,
    POUR_BOX_YAW,
    POUR_CAN_BEYOND,
    POUR_CAN_DX,
    LayoutError,
    in_reach,
    lay_out,
    pour_scene,
    random_unit_pose,
    reachable_scene,
)

__all__ = [
    "EVAL_UNIT_X", "EVAL_UNIT_Y", "EVAL_UNIT_YAW", "EVAL_X", "EVAL_Y", "LAYOUTS", "PLACE_REACH_R",
    "PLACE_X", "PLACE_Y", "POUR_BOX_X", "POUR_BOX_Y", "POUR_BOX_YAW", "POUR_CAN_BEYOND", "POUR_CAN_DX",
    "LayoutError", "in_reach", "lay_out", "pour_scene", "random_unit_pose", "reachable_scene",
]
