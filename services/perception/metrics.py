"""Symmetry-aware pose errors: how far a perceived pose is from the truth, as a robot would care.

A can turned about its axis is the same can, so its rotation error is the tilt between the axes
only and its overall error is ADD-S (mean distance from each posed model point to the nearest
point of the true posed model). Two-fold objects (the cracker box, the potted-meat tin look the
same after a half turn when untextured) take the smaller of the two errors. A mug whose handle
the camera did not see reports ``yaw_known = False``: its yaw is not scored, only its tilt, and
its position is scored at the body axis (the frame origin sits at the bounding-box centre, which
moves with the unknown handle direction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from services.perception.library import ObjectModel
from shared.geometry import rotation_angle, yaw_matrix

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PoseError:
    translation: float  # m
    rotation: float  # rad (symmetry-aware)
    add_s: float  # m


def body_axis(model: ObjectModel) -> FloatArray:
    """Object-frame point on the axis of the round body (excludes a handle)."""
    keep = np.ones(len(model.points), dtype=bool)
    keep[model.yaw_feature] = False
    p = model.points[keep]
    lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
    return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])


def pose_error(
    model: ObjectModel, estimate: FloatArray, truth: FloatArray, yaw_known: bool = True
) -> PoseError:
    """Errors of a 4x4 ``estimate`` against the 4x4 ``truth`` of the same object."""
    Re, Rt = estimate[:3, :3], truth[:3, :3]
    pe = model.points @ Re.T + estimate[:3, 3]
    pt = model.points @ Rt.T + truth[:3, 3]
    add_s = float(cKDTree(pt).query(pe)[0].mean())
    tilt = math.acos(float(np.clip(Re[:, 2] @ Rt[:, 2], -1.0, 1.0)))
    if model.yaw_symmetry == "cylindrical":
        return PoseError(float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3])), tilt, add_s)
    if not yaw_known:
        a = body_axis(model)
        trans = float(np.linalg.norm((Re @ a + estimate[:3, 3]) - (Rt @ a + truth[:3, 3])))
        return PoseError(trans, tilt, add_s)
    rot = min(float(rotation_angle(Rt @ yaw_matrix(s), Re)) for s in model.symmetric_yaws())
    return PoseError(float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3])), rot, add_s)
