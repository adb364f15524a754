"""The one judge: each predicate of the vocabulary, on poses built with known numbers (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from shared import objects as catalogue
from shared.judge import Tracker, judge, parse_predicate

CAN_H = catalogue.get("master_chef_can").size[2]
BOX_H = catalogue.get("cracker_box").size[2]


def pose(x: float, y: float, z: float, tilt_deg: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """A pose (x, y, z, quaternion xyzw) turned by ``yaw_deg`` about z, then tilted about x."""
    r = Rotation.from_euler("zx", [yaw_deg, tilt_deg], degrees=True)
    return np.r_[x, y, z, r.as_quat()]


def one(kind: str, **params: object) -> list:
    return [parse_predicate({kind: params})]


CAN = pose(0.5, 0.2, 0.0)


@pytest.mark.parametrize(
    ("dz", "dxy", "ok"),
    [(0.004, 0.02, True), (-0.009, 0.0, True), (0.011, 0.0, False), (0.0, 0.031, False)],
)
def test_resting_on_bounds_the_height_above_the_support_top_and_the_offset(
    dz: float, dxy: float, ok: bool
) -> None:
    box = pose(0.5 + dxy, 0.2, CAN_H + dz)
    preds = one(
        "resting_on", object="cracker_box", support="master_chef_can", max_dz=0.01, max_dxy=0.03, label="can"
    )
    v = judge(preds, {"cracker_box": box, "master_chef_can": CAN}, {})
    assert v.ok is ok
    assert v.detail == f"on the can: dz {dz * 1000:.1f} mm, dxy {dxy * 1000:.1f} mm"


def test_upright_and_above_read_the_final_pose() -> None:
    preds = [
        *one("upright", object="cracker_box", max_deg=10.0),
        *one("above", object="cracker_box", min_z=-0.005),
    ]
    assert judge(preds, {"cracker_box": pose(0.5, 0, 0.0, tilt_deg=9.0)}, {}).ok
    v = judge(preds, {"cracker_box": pose(0.5, 0, 0.0, tilt_deg=11.0)}, {})
    assert not v.ok and "tilt 11.0°" in v.detail
    v = judge(preds, {"cracker_box": pose(0.5, 0, -0.2)}, {})  # fell off the table
    assert not v.ok and v.checks[1] == ("above", False, "cracker_box at z -200 mm")


def test_lifted_tilted_and_tilted_over_come_from_the_tracked_maxima() -> None:
    start = {"cracker_box": pose(0.5, -0.1, 0.001), "master_chef_can": CAN}
    preds = [
        *one("lifted", object="cracker_box", min=0.05),
        *one("tilted", object="cracker_box", min_deg=60.0),
        *one("tilted_over", object="cracker_box", over="master_chef_can", min_deg=90.0, radius=0.12),
    ]
    tracker = Tracker.for_predicates(preds, start)
    # lifted 0.3 m and tilted 100° far from the can, then over the can only 80°
    tracker.observe_pose("cracker_box", pose(0.5, -0.1, 0.301, tilt_deg=100.0))
    tracker.observe_pose("cracker_box", pose(0.5, 0.2, 0.2, tilt_deg=80.0))
    v = judge(preds, start, start, tracker)
    assert [c[1] for c in v.checks] == [True, True, False]
    assert v.detail == "lifted 300 mm, tilted at 100°, max tilt over the master_chef_can 80°"
    # the centre (here given, as the simulator's centre of mass) decides "over": 0.119 m counts
    centre = np.array([0.5 + 0.119, 0.2, 0.1])
    tracker.observe(
        "cracker_box", [0.5, 0.2, 0.1], Rotation.from_euler("x", 95, degrees=True).as_matrix(), centre
    )
    assert judge(preds, start, start, tracker).ok
    assert tracker.max_tilt_over[("cracker_box", "master_chef_can", 0.12)] == pytest.approx(95.0)


def test_tilted_over_uses_the_geometric_centre_without_a_measured_one() -> None:
    start = {"cracker_box": pose(0.5, -0.1, 0.0), "master_chef_can": CAN}
    preds = one("tilted_over", object="cracker_box", over="master_chef_can", min_deg=90.0)
    tracker = Tracker.for_predicates(preds, start)
    # tilted 92° about x with its origin over the can: its centre is H/2·sin 92° = 107 mm to -y,
    # inside the 120 mm radius, so it counts; 50 mm further to -y (157 mm) it does not
    tracker.observe_pose("cracker_box", pose(0.5, 0.15, 0.3, tilt_deg=93.0))
    tracker.observe_pose("cracker_box", pose(0.5, 0.2, 0.3, tilt_deg=92.0))
    off = BOX_H / 2 * np.sin(np.radians(92.0))
    assert 0.10 < off < 0.12
    assert tracker.max_tilt_over[("cracker_box", "master_chef_can", 0.12)] == pytest.approx(92.0)
    tracker.observe_pose("cracker_box", pose(0.5, 0.15, 0.3, tilt_deg=120.0))
    assert tracker.max_tilt_over[("cracker_box", "master_chef_can", 0.12)] == pytest.approx(92.0)
    assert tracker.max_tilt["cracker_box"] == pytest.approx(120.0)


def test_not_moved_over_and_inside() -> None:
    start = {"master_chef_can": CAN, "potted_meat_can": pose(0.5, 0.2, 0.02)}
    moved = pose(0.515, 0.2, 0.0)
    assert judge(one("not_moved", object="master_chef_can", max=0.02), {"master_chef_can": moved}, start).ok
    v = judge(one("not_moved", object="master_chef_can", max=0.01), {"master_chef_can": moved}, start)
    assert not v.ok and v.detail == "master_chef_can moved 15 mm"
    final = {"master_chef_can": CAN, "potted_meat_can": pose(0.53, 0.2, 0.02)}
    assert judge(
        one("over", object="potted_meat_can", target="master_chef_can", max_dxy=0.04), final, start
    ).ok
    assert not judge(
        one("over", object="potted_meat_can", target="master_chef_can", max_dxy=0.02), final, start
    ).ok
    # inside: its centre within the can's radius (51 mm) and between its base and top (140 mm)
    assert judge(one("inside", object="potted_meat_can", container="master_chef_can"), final, start).ok
    assert not judge(
        one("inside", object="potted_meat_can", container="master_chef_can", margin=0.025), final, start
    ).ok
    high = {"master_chef_can": CAN, "potted_meat_can": pose(0.5, 0.2, 0.11)}  # centre 152 mm up
    assert not judge(one("inside", object="potted_meat_can", container="master_chef_can"), high, start).ok


def test_seated_in_measures_the_point_to_the_seat_and_the_axis_angle() -> None:
    unit = pose(0.5, 0.1, 0.0, yaw_deg=90.0)
    seat = np.array([0.020, 0.0, 0.13])
    # the ring's frame origin is its face; its centre 10 mm along its z axis, which lies along
    # the unit's x axis (here the world's y): turn the ring's z onto world +y
    R = Rotation.from_euler("x", -90, degrees=True)
    seat_w = unit[:3] + Rotation.from_quat(unit[3:]).apply(seat)
    params = dict(
        object="bearing_ring",
        seat=list(seat),
        point=[0, 0, 0.010],
        axis="x",
        max_offset=0.006,
        max_axis_deg=10.0,
    )
    preds = one("seated_in", **{"in": "ring_measurement_unit"}, **params, label="ring", of="unit")
    for shift, ok in ((0.004, True), (0.007, False)):
        origin = seat_w - R.apply([0, 0, 0.010]) + [0.0, 0.0, shift]
        ring = np.r_[origin, R.as_quat()]
        v = judge(preds, {"bearing_ring": ring, "ring_measurement_unit": unit}, {})
        assert v.ok is ok
        assert v.detail == f"ring centre {shift * 1000:.1f} mm from the seat, axis 0° off the unit's"
    tilted = Rotation.from_euler("z", 12, degrees=True) * R
    ring = np.r_[seat_w - tilted.apply([0, 0, 0.010]), tilted.as_quat()]
    v = judge(preds, {"bearing_ring": ring, "ring_measurement_unit": unit}, {})
    assert not v.ok and "axis 12° off" in v.detail


def test_touching_and_fact_are_measured_by_the_caller() -> None:
    preds = [
        *one(
            "touching", object="bearing_ring", other="ring_measurement_unit/pin_tip", label="ring on the pin"
        ),
        *one("fact", name="max_contact_gap", max=0.0004, label="gap"),
        *one("fact", name="contact_depth", min=0.005, label="depth"),
    ]
    contacts = {("bearing_ring", "ring_measurement_unit/pin_tip"): 2}
    v = judge(preds, {}, {}, contacts=contacts, facts={"max_contact_gap": 0.0003, "contact_depth": 0.012})
    assert v.ok and v.detail == "ring on the pin: True, gap 0.30 mm, depth 12.00 mm"
    v = judge(
        preds,
        {},
        {},
        contacts={**contacts, ("bearing_ring", "ring_measurement_unit/pin_tip"): 0},
        facts={"max_contact_gap": 0.0005, "contact_depth": 0.004},
    )
    assert [c[1] for c in v.checks] == [False, False, False]
    with pytest.raises(ValueError, match="was not measured"):
        judge(preds[1:2], {}, {}, facts={})
    with pytest.raises(ValueError, match="measured no contacts"):
        judge(preds[:1], {}, {})


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ({"hovering": {"object": "x"}}, "unknown predicate 'hovering'"),
        ({"lifted": {"object": "cracker_box"}}, r"lifted: missing \['min'\]"),
        ({"lifted": {"object": "cracker_box", "min": 0.05, "max": 1}}, "unknown parameter"),
        ({"lifted": {"object": "cracker_box", "min": "high"}}, "lifted.min: a number"),
        (
            {"seated_in": {"object": "a", "in": "b", "seat": [0, 0], "max_offset": 1, "max_axis_deg": 1}},
            "three numbers",
        ),
        ({"lifted": {}, "upright": {}}, "one mapping"),
    ],
)
def test_bad_predicates_say_what_is_wrong(raw: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_predicate(raw)
