"""Detection in constructed scenes: unknown things, touching objects, half-hidden objects, bad input.

Scenes are rendered by MuJoCo from the perception table-top world (same camera, table, meshes
and colours as the robot's world); the pipeline sees only the RGB-D images.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.perception.camera import DepthNoise
from services.perception.metrics import pose_error
from services.perception.pipeline import CONFIDENCE_THRESHOLD, Detection, ScenePerceiver
from services.sim.camera import MujocoRGBDCamera
from services.sim.tabletop import build_tabletop, footprint_hull, polygon_distance, yaw_pose
from shared.geometry import pose_to_matrix


def perceive(perceiver: ScenePerceiver, placements, boxes=None, noise: bool = True, seed: int = 0):  # type: ignore[no-untyped-def]
    model, data = build_tabletop(placements, extra_boxes=boxes)
    cam = MujocoRGBDCamera(model, "side_camera", noise=DepthNoise() if noise else None, seed=seed)
    try:
        rgb, depth = cam.capture(data)
        return perceiver.predict(rgb, depth, cam.intrinsics, cam.true_pose(data)), (model, data, cam)
    finally:
        cam.close()


def nearest(dets: list[Detection], xy: tuple[float, float]) -> Detection:
    return min(dets, key=lambda d: float(np.hypot(d.pose[0] - xy[0], d.pose[1] - xy[1])))


@pytest.mark.parametrize(
    "size, rgba",
    [
        ((0.05, 0.05, 0.10), (0.2, 0.7, 0.2, 1.0)),  # green, between the cans' heights
        ((0.07, 0.07, 0.08), (0.78, 0.15, 0.15, 1.0)),  # red like the mug, as tall as the mug
        ((0.12, 0.09, 0.14), (0.2, 0.35, 0.75, 1.0)),  # blue like the coffee can, as tall, but a box
    ],
)
def test_unknown_objects_are_reported_as_unknown(perceiver: ScenePerceiver, size, rgba) -> None:  # type: ignore[no-untyped-def]
    box_pose = yaw_pose(0.60, 0.05, 0.0, 0.4)
    dets, _ = perceive(
        perceiver,
        [("master_chef_can", yaw_pose(0.45, -0.25, 0.0, 0.0))],
        boxes=[("mystery", box_pose, size, rgba)],
    )
    thing = nearest(dets, (0.60, 0.05))
    assert float(np.hypot(*(thing.pose[:2] - box_pose[:2]))) < 0.03  # it is found where it stands
    assert thing.object_class == "unknown", (
        f"{size} reported as {thing.object_class} ({thing.confidence:.2f})"
    )
    assert thing.name.startswith("unknown")
    can = nearest(dets, (0.45, -0.25))
    assert can.object_class == "master_chef_can" and can.confidence >= CONFIDENCE_THRESHOLD


@pytest.mark.parametrize("gap", [0.008, 0.012, 0.015])
def test_objects_closer_than_the_cluster_distance_are_both_found(
    perceiver: ScenePerceiver, gap: float
) -> None:
    """Two objects a few millimetres apart merge into one cluster; both must still be posed."""
    a_name, b_name = "master_chef_can", "cracker_box"
    a = yaw_pose(0.55, 0.05, 0.0, 0.0)
    ha, hb = footprint_hull(a_name), footprint_hull(b_name)
    yaw_b = 0.3
    c, s = math.cos(yaw_b), math.sin(yaw_b)
    # slide the box along +x until its footprint is `gap` away from the can's
    for x in np.arange(0.55, 0.80, 0.0005):
        poly_b = hb @ np.array([[c, s], [-s, c]]) + [x, 0.05]
        if polygon_distance(ha + a[:2], poly_b) >= gap:
            break
    b = yaw_pose(float(x), 0.05, 0.0, yaw_b)
    dets, _ = perceive(perceiver, [(a_name, a), (b_name, b)])
    named = {d.object_class: d for d in dets}
    assert a_name in named and b_name in named, [(d.name, d.confidence) for d in dets]
    lib = perceiver.library
    for name, truth in ((a_name, a), (b_name, b)):
        e = pose_error(
            lib[name], pose_to_matrix(named[name].pose), pose_to_matrix(truth), named[name].yaw_known
        )
        assert e.translation < 0.005 and e.rotation < math.radians(5), (name, e)
    assert not any(d.object_class not in (a_name, b_name, "unknown") for d in dets)


def test_half_hidden_object_is_posed_within_tolerance_or_less_confident(perceiver: ScenePerceiver) -> None:
    """The tin behind the cracker box, from a quarter to fully hidden: never a confident wrong pose."""
    lib = perceiver.library
    tin = "potted_meat_can"
    rows = []
    for k, dx in enumerate((-0.12, -0.095, -0.07, 0.07, 0.095, 0.12)):
        tin_pose = yaw_pose(0.55 + dx, 0.16, 0.0, 0.2 + 0.3 * k)
        box_pose = yaw_pose(0.55, 0.0, 0.0, math.pi / 2)  # its wide face towards the camera
        dets, _ = perceive(perceiver, [(tin, tin_pose), ("cracker_box", box_pose)], seed=k)
        alone, _ = perceive(perceiver, [(tin, tin_pose)], seed=k)
        a = nearest(alone, tin_pose[:2])
        assert a.object_class == tin and a.confidence > 0.9
        d = nearest(dets, tin_pose[:2])
        if float(np.hypot(*(d.pose[:2] - tin_pose[:2]))) > 0.05 or d.object_class != tin:
            assert d.object_class in ("unknown", "cracker_box")  # hidden: not reported under a wrong name
            rows.append((dx, "not named", d.confidence, a.confidence, 0.0))
            continue
        e = pose_error(lib[tin], pose_to_matrix(d.pose), pose_to_matrix(tin_pose), d.yaw_known)
        within = e.translation < 0.005 and e.rotation < math.radians(5)
        rows.append(
            (
                dx,
                f"{e.translation * 1e3:.1f} mm {math.degrees(e.rotation):.1f} deg",
                d.confidence,
                a.confidence,
                d.details.get("support", 0.0),
            )
        )
        assert within or d.confidence < a.confidence - 0.05, rows
    print("\n".join(str(r) for r in rows))
    half = [r for r in rows if r[1] != "not named" and r[4] < 0.5]
    assert half, rows  # some views hid about half of the tin and it was still posed ...
    assert all(r[2] < r[3] - 0.05 for r in half)  # ... with a visibly lower confidence


def test_pipeline_rejects_bad_input(perceiver: ScenePerceiver) -> None:
    from services.perception.camera import CameraIntrinsics

    K = CameraIntrinsics.from_fovy(640, 480, 45.0)
    rgb = np.zeros((480, 640, 3), np.uint8)
    depth = np.zeros((480, 640), np.float32)
    T = np.eye(4)
    with pytest.raises(ValueError, match="uint8"):
        perceiver.predict(rgb.astype(np.float32), depth, K, T)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="does not match"):
        perceiver.predict(rgb, depth[:100], K, T)
    bad = T.copy()
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="finite 4x4"):
        perceiver.predict(rgb, depth, K, bad)
    with pytest.raises(ValueError, match="depth points inside the workspace"):
        perceiver.predict(rgb, depth, K, T)  # no returns at all: a dead sensor
    model, data = build_tabletop([])
    cam = MujocoRGBDCamera(model, "side_camera")
    try:
        rgb, depth = cam.capture(data)
        wrong = cam.true_pose(data)
        wrong[:3, :3] = wrong[:3, :3] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])  # camera turned 90 deg
        with pytest.raises(ValueError, match="table plane|workspace"):
            perceiver.predict(rgb, depth, cam.intrinsics, wrong)
    finally:
        cam.close()
