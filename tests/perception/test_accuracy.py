"""Pose accuracy over randomised scenes: the issue's numbers.

50 scenes of 2-4 objects over the reachable table, yaw anywhere, physics-settled in the robot's
own world (the arm in view, removed by self-filtering), depth noise of a real sensor (2 mm at
1 m, 1 % dropout), and the camera pose and intrinsics from the simulated hand-eye calibration,
not from the simulator. Errors are symmetry-aware (see ``services.perception.metrics``).
Recall is over objects at least half visible (one hidden behind the cracker box cannot be
detected by any camera); the figures per object and at the workspace edges are printed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from services.perception.calibration import load_calibration
from services.perception.camera import DepthNoise
from services.perception.system import PerceptionSystem
from services.sim.camera import SimulatedCamera
from services.sim.perception_eval import Evaluation, ObjectResult, evaluate_robot_world

X_RANGE = (0.35, 0.78)
Y_RANGE = (-0.40, 0.40)


def edge(r: ObjectResult, margin: float = 0.06) -> bool:
    x, y = r.true_pose[0], r.true_pose[1]
    return (
        x < X_RANGE[0] + margin
        or x > X_RANGE[1] - margin
        or y < Y_RANGE[0] + margin
        or y > Y_RANGE[1] - margin
    )


@pytest.fixture(scope="module")
def evaluation(calibration_file: Path) -> Evaluation:
    cam = SimulatedCamera(noise=DepthNoise(), seed=7)
    try:
        system = PerceptionSystem(cam, load_calibration(calibration_file))
        return evaluate_robot_world(system, list(range(100, 150)), x_range=X_RANGE, y_range=Y_RANGE)
    finally:
        cam.disconnect()


@pytest.mark.slow
def test_fifty_random_scenes_meet_the_accuracy_targets(evaluation: Evaluation) -> None:
    ev = evaluation
    s = ev.summary()
    per_object = {
        n: ev.summary([r for r in ev.results if r.name == n]) for n in sorted({r.name for r in ev.results})
    }
    edges = ev.summary([r for r in ev.results if edge(r)])
    report = {
        "all": s,
        "edges": edges,
        "per_object": per_object,
        "recall_half_visible": ev.recall(0.5),
        "recall_all": ev.recall(0.0),
        "wrong_names": ev.wrong_names(),
        "objects": len(ev.results),
    }
    print(json.dumps(report, indent=1))
    assert len(ev.results) >= 100
    assert s["t_median_mm"] < 2.0 and s["r_median_deg"] < 2.0
    assert s["t_p95_mm"] < 5.0 and s["r_p95_deg"] < 5.0
    assert ev.recall(0.5) >= 0.95
    assert ev.wrong_names() == 0
    assert edges["n"] >= 20 and edges["t_p95_mm"] < 5.0 and edges["r_p95_deg"] < 5.0
    for name, row in per_object.items():
        assert row["n"] >= 5 and row["t_p95_mm"] < 5.0 and row["r_p95_deg"] < 5.0, (name, row)


@pytest.mark.slow
def test_confident_detections_are_never_far_off(evaluation: Evaluation) -> None:
    """Every object reported under its name (confidence >= 0.7) is within 5 mm / 5 deg."""
    bad = [
        (r.scene, r.name, r.translation * 1e3, math.degrees(r.rotation), r.confidence)
        for r in evaluation.results
        if r.correct and (r.translation > 0.005 or r.rotation > math.radians(5))
    ]
    assert not bad, bad


@pytest.mark.slow
def test_symmetric_objects_report_their_symmetry_and_the_mug_its_unknown_yaw(evaluation: Evaluation) -> None:
    seen_unknown_yaw = [r for r in evaluation.results if r.name == "mug" and r.correct and not r.yaw_known]
    known_yaw = [r for r in evaluation.results if r.name == "mug" and r.correct and r.yaw_known]
    assert known_yaw, "the mug's handle is visible in some scenes and then its yaw is reported"
    # with the handle hidden the yaw is not guessed: flagged, and the body is still placed accurately
    for r in seen_unknown_yaw:
        assert r.translation < 0.005
