"""Objects resting on a declared support fixture: the bearing ring lying on the ring holder.

The holder is declared (not detectable); its exclusion box stops 3 mm above its top, so the ring
on it is kept, and a cluster lying on its top is identified and posed on that top (z = 45 mm).
Scored over random ``ring`` layouts rendered in the robot's own world with the calibrated camera
(errors include the calibration's). Figures: ``docs/perception.md``, "Objects on fixtures".
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from services.perception.calibration import load_calibration
from services.perception.camera import DepthNoise
from services.perception.declared import DeclaredObject
from services.perception.segmentation import Cluster, Support, resting_support, supports_in_table
from services.perception.source import declared_exclusions, declared_supports
from services.perception.system import PerceptionSystem
from services.sim.camera import SimulatedCamera
from services.sim.perception_eval import RestingResult, evaluate_on_support, resting_summary
from services.sim.world import park_pose
from shared import objects as catalogue

RING_WORLD = ("bearing_ring", "ring_measurement_unit", "ring_holder")
EXTRA = ("master_chef_can", "cracker_box")
TOP = catalogue.HOLDER_HEIGHT


def declared(name: str, pose: np.ndarray) -> DeclaredObject:
    return DeclaredObject(name, name, np.asarray(pose, dtype=np.float64))


def holder_at(x: float, y: float, yaw: float = 0.3) -> DeclaredObject:
    return declared("ring_holder", np.array([x, y, 0.0, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]))


# -- declarations → exclusion boxes and support tops (no rendering) ---------------------------


def test_support_box_stops_just_above_the_holder_top_other_boxes_keep_their_margin() -> None:
    unit = declared("ring_measurement_unit", np.array([0.6, 0.3, 0.0, 0, 0, 0, 1.0]))
    (hbox, ubox) = declared_exclusions([holder_at(0.45, -0.25), unit])
    lo, hi = np.array(hbox[0]), np.array(hbox[1])
    assert hi[2] == pytest.approx(TOP + 0.003, abs=1e-6)  # the ring on it (45-65 mm) is kept
    assert lo[2] == pytest.approx(-0.015, abs=1e-6)
    # sideways the usual 15 mm around the post (radius 25 mm, any yaw inside its square)
    assert np.all(hi[:2] - np.array([0.45, -0.25]) >= 0.025 + 0.015 - 1e-3)
    assert np.all(hi[:2] - np.array([0.45, -0.25]) <= 0.025 * math.sqrt(2) + 0.015)
    unit_top = float(np.asarray(catalogue.load_mesh("ring_measurement_unit")[0])[:, 2].max())
    assert ubox[1][2] == pytest.approx(unit_top + 0.015, abs=1e-6)


def test_only_support_fixtures_give_support_tops() -> None:
    unit = declared("ring_measurement_unit", np.array([0.6, 0.3, 0.0, 0, 0, 0, 1.0]))
    (s,) = declared_supports([unit, holder_at(0.45, -0.25, yaw=0.0)])
    assert s.top == pytest.approx(TOP, abs=1e-6)
    np.testing.assert_allclose(s.lo, [0.425, -0.275], atol=1e-3)
    np.testing.assert_allclose(s.hi, [0.475, -0.225], atol=1e-3)


def test_parked_flush_or_malformed_supports_support_nothing() -> None:
    table = np.eye(4)
    ok = Support((0.4, -0.1), (0.45, -0.05), TOP)
    parked = Support((1.6, 1.6), (1.65, 1.65), -0.7)
    flush = Support((0.4, 0.1), (0.45, 0.15), 0.002)
    nan = Support((math.nan, 0.0), (0.45, 0.1), TOP)
    inverted = Support((0.45, 0.0), (0.40, 0.05), TOP)
    kept = supports_in_table((ok, parked, flush, nan, inverted), table, 0.008, 0.30)
    assert kept == (ok,)
    # in a table frame 2 mm above the base origin the top is 2 mm lower
    lifted = np.eye(4)
    lifted[2, 3] = 0.002
    (s,) = supports_in_table((ok,), lifted, 0.008, 0.30)
    assert s.top == pytest.approx(TOP - 0.002, abs=1e-9)


def ring_points(cx: float, cy: float, z0: float, z1: float, n: int = 200, seed: int = 0) -> np.ndarray:
    """The near half of a ring's outer wall (radius 30 mm) between heights z0 and z1."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-math.pi, 0.0, n)
    z = rng.uniform(z0, z1, n)
    return np.stack([cx + 0.03 * np.cos(a), cy + 0.03 * np.sin(a), z], axis=1)


def cluster(points: np.ndarray) -> Cluster:
    return Cluster(points, np.full_like(points, 0.5))


def test_a_cluster_rests_on_a_support_only_with_its_lowest_points_on_the_top() -> None:
    s = Support((0.425, -0.025), (0.475, 0.025), TOP)
    on_top = cluster(ring_points(0.45, 0.0, TOP + 0.003, TOP + 0.02))
    assert resting_support(on_top, (s,)) == s
    # the same ring on the table beside the holder, and a can standing next to it
    assert resting_support(cluster(ring_points(0.45, 0.0, 0.008, 0.02)), (s,)) is None
    can = np.stack([np.full(300, 0.45), np.full(300, 0.09), np.linspace(0.008, 0.14, 300)], axis=1)
    assert resting_support(cluster(can), (s,)) is None
    # at the right height but 10 cm off the footprint (a shelf of something else)
    assert resting_support(cluster(ring_points(0.55, 0.0, TOP + 0.003, TOP + 0.02)), (s,)) is None
    # floating 3 cm over the top is not resting on it
    assert resting_support(cluster(ring_points(0.45, 0.0, TOP + 0.03, TOP + 0.05)), (s,)) is None
    # of two supports the one whose top matches wins
    higher = Support((0.425, -0.025), (0.475, 0.025), TOP + 0.009)
    assert resting_support(on_top, (higher, s)) == s
    assert resting_support(on_top, ()) is None


# -- rendered scenes ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def system(calibration_file: Path) -> Iterator[PerceptionSystem]:
    cam = SimulatedCamera(objects=RING_WORLD + EXTRA)
    try:
        yield PerceptionSystem(cam, load_calibration(calibration_file))
    finally:
        cam.disconnect()


def check_layouts(rows: list[RestingResult], min_rate: float = 0.95) -> dict[str, float]:
    s = resting_summary(rows)
    print(json.dumps(s, indent=1))
    assert s["visible"] >= 20 and s["rate"] >= min_rate
    hidden = [r.seed for r in rows if r.visible < 0.5]
    assert len(hidden) <= 2, hidden  # only the measurement unit hides the ring from the camera
    assert all(r.support_declared for r in rows)
    assert sum(r.unknown for r in rows) == 0  # nothing of the post is left to be an unknown
    return s


def test_ring_on_the_holder_is_found_and_posed_on_its_top(system: PerceptionSystem) -> None:
    rows = evaluate_on_support(system, list(range(24)))
    s = check_layouts(rows)
    # measured (calibrated camera, no depth noise): 23 of 23 seen, median 0.5 mm, worst 0.7 mm, z 0.1 mm
    assert s["median_mm"] <= 1.0 and s["max_mm"] <= 2.0
    assert s["max_z_mm"] <= 1.0 and s["max_tilt_deg"] <= 1.0
    for r in rows:
        if r.detected:
            assert r.true_pose[2] + r.error[2] == pytest.approx(TOP, abs=0.002)  # on the post


def test_ring_on_the_holder_is_never_posed_on_its_wall(calibration_file: Path) -> None:
    """The ring in the world the demo perceives (every object; the others parked off the table).

    Seen by 70-90 points, the ring's 8 mm wall fits about as well a wall's width off. Two ways
    the search settled there: lookup-grid neighbours on the wall (a voxel's nearest model point
    on the opposite face, its normal reversed; 8.5 mm in the full demo's combined turn at seed 1,
    which then seated the ring 7.9 mm short), and a single start at the footprint's centre (seed
    49 here: 7.8 mm, score 0.93 against 1.00 at the true pose). Round bodies are fitted with
    exact neighbours from five starts since. Measured: 0.6-1.0 mm over seeds 40-51 (this
    calibration's own offset); before, 7.8 mm at seed 49.
    """
    cam = SimulatedCamera()  # the demo's world: every object, the others parked off the table
    try:
        system = PerceptionSystem(cam, load_calibration(calibration_file))
        rows = evaluate_on_support(system, list(range(40, 52)), measure_visibility=False)
    finally:
        cam.disconnect()
    errs = {r.seed: float(np.linalg.norm(r.error[:3])) * 1000 for r in rows if r.detected}
    assert len(errs) >= 11, errs  # the unit may hide one ring from the camera
    assert max(errs.values()) <= 1.5, errs


def test_ring_on_the_holder_with_depth_noise_as_well_as_on_the_table(calibration_file: Path) -> None:
    """With a real sensor's depth noise, against the same ring lying on the table at the same spots."""
    cam = SimulatedCamera(objects=RING_WORLD, noise=DepthNoise(), seed=3)
    try:
        system = PerceptionSystem(cam, load_calibration(calibration_file))
        rows = evaluate_on_support(system, list(range(24)))
        table = resting_summary(evaluate_on_support(system, list(range(24)), on_table=True))
    finally:
        cam.disconnect()
    print("on the table:", json.dumps(table, indent=1))
    # measured: 22 of 23 (the 23rd posed 5 mm towards the camera, so unsure: reported unknown),
    # median 0.4 mm, p95 2.5 mm, worst 2.8 mm, along the viewing direction (the ring's 8 mm
    # wall seen by ~80 points at 1.4 m); on the table there 0.8 / 3.2 / 3.8 mm
    s = check_layouts(rows, min_rate=0.9)
    assert s["median_mm"] <= 1.0 and s["p95_mm"] <= 4.0 and s["max_mm"] <= 6.0
    assert s["max_z_mm"] <= 1.0 and s["max_tilt_deg"] <= 1.0
    assert s["rate"] >= table["rate"] - 0.05 and s["p95_mm"] <= table["p95_mm"] + 1.0


def test_objects_on_the_table_around_the_holder_are_posed_as_usual(system: PerceptionSystem) -> None:
    rows = evaluate_on_support(system, list(range(12)), extra=EXTRA)
    s = resting_summary(rows)
    assert s["rate"] >= 0.95 and s["max_mm"] <= 2.0
    assert all(r.support_declared and r.unknown == 0 for r in rows)
    errors = np.array([v for r in rows for v in r.others.values()]) * 1e3
    assert len(errors) == 2 * len(rows) and np.all(np.isfinite(errors))  # all detected
    # as on the table with no fixture (test_accuracy: median < 2 mm, p95 < 5 mm)
    assert float(np.median(errors)) <= 1.0 and float(errors.max()) <= 2.0


def place_and_declare(system: PerceptionSystem, poses: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Put ``poses`` into the camera's world (the rest parked), declare the fixtures on the table."""
    world = system.camera.world
    world.reset_arm()
    world.park([n for n in world.object_names if n not in poses])
    world.place(poses)
    world.settle(0.2)
    truth = world.object_poses()
    system.set_declared([declared(n, p) for n, p in truth.items() if not catalogue.get(n).detectable])
    return truth


def by_class(system: PerceptionSystem) -> tuple[dict[str, np.ndarray], int]:
    dets = system.capture().detections
    return {d.object_class: d.pose for d in dets}, sum(d.object_class == "unknown" for d in dets)


@pytest.mark.parametrize("angle", [0.0, math.pi / 2, math.pi])
def test_a_can_right_beside_the_holder_is_unaffected(system: PerceptionSystem, angle: float) -> None:
    """2 cm between the ring's rim and the can (the can's lower side inside the holder's box)."""
    holder = np.array([0.5, 0.05, 0.0, 0.0, 0.0, 0.0, 1.0])
    ring = holder + [0.0, 0.0, TOP + 0.0005, 0, 0, 0, 0]
    can = np.array([0.5 + 0.10 * math.cos(angle), 0.05 + 0.10 * math.sin(angle), 0.001, 0, 0, 0, 1.0])
    truth = place_and_declare(system, {"ring_holder": holder, "bearing_ring": ring, "master_chef_can": can})
    poses, unknown = by_class(system)
    assert unknown == 0
    assert np.linalg.norm(poses["master_chef_can"][:3] - truth["master_chef_can"][:3]) <= 0.001
    assert np.linalg.norm(poses["bearing_ring"][:3] - truth["bearing_ring"][:3]) <= 0.001


def test_ring_on_the_table_is_posed_on_the_table_with_or_without_a_holder(system: PerceptionSystem) -> None:
    ring = np.array([0.52, 0.0, 0.001, 0.0, 0.0, 0.0, 1.0])
    # no holder in the world, none declared: as before the support fixtures
    truth = place_and_declare(system, {"bearing_ring": ring})
    poses, unknown = by_class(system)
    assert unknown == 0 and abs(poses["bearing_ring"][2]) <= 0.001
    assert np.linalg.norm(poses["bearing_ring"][:3] - truth["bearing_ring"][:3]) <= 0.001
    # the holder on the table 12 cm away, declared: the ring beside it is still on the table
    holder = np.array([0.52, 0.12, 0.0, 0.0, 0.0, 0.0, 1.0])
    truth = place_and_declare(system, {"bearing_ring": ring, "ring_holder": holder})
    poses, unknown = by_class(system)
    assert unknown == 0 and abs(poses["bearing_ring"][2]) <= 0.001
    assert np.linalg.norm(poses["bearing_ring"][:3] - truth["bearing_ring"][:3]) <= 0.001


def test_a_parked_or_misplaced_holder_declaration_supports_nothing(system: PerceptionSystem) -> None:
    ring = np.array([0.52, 0.0, 0.001, 0.0, 0.0, 0.0, 1.0])
    truth = place_and_declare(system, {"bearing_ring": ring})
    # declared where the simulator parked it (below the table), and declared where nothing is
    for pose, n_supports in ((park_pose("ring_holder"), 0), (np.array([0.45, -0.25, 0.0, 0, 0, 0, 1.0]), 1)):
        system.set_declared([declared("ring_holder", pose)])
        capture = system.capture()
        assert system.perceiver.table is not None and len(system.perceiver.table.supports) == n_supports
        dets = {d.object_class: d for d in capture.detections}
        assert set(dets) == {"bearing_ring"}
        assert np.linalg.norm(dets["bearing_ring"].pose[:3] - truth["bearing_ring"][:3]) <= 0.001
        (holder,) = [o for o in capture.scene.objects if o.object_class == "ring_holder"]
        assert holder.source == "declared"
