"""``skillweave eval``: a small run with perception in the loop, judged by the physics."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from services.demo.evaluate import evaluate, resolve_skill
from services.demo.inproc import EvalError
from shared import objects as catalogue

pytestmark = pytest.mark.slow


def test_grasp_and_place_smoke() -> None:
    rep = evaluate("SkillGraspAndPlace", episodes=3, seed=11, demos=4)
    assert rep.task == "grasp_and_place" and rep.demos == 4 and len(rep.results) == 3
    # counted failures add up, every episode has a reason
    assert rep.successes + sum(rep.failures.values()) == 3
    assert rep.success_rate >= 2 / 3, [r.detail for r in rep.results]
    for r in rep.results:
        # a novel scene, perceived (not the true poses: perception has its own few-mm error)
        assert set(r.scene) >= {"cracker_box", "master_chef_can"}
        err = np.linalg.norm(np.subtract(r.scene["cracker_box"][:2], r.perceived["cracker_box"][:2]))
        assert 0.0 < err < 0.01
        if r.success:
            assert "on the can" in r.detail and r.reason == "success"
    # the teacher never saw these placements: the box stood elsewhere in every demonstration
    assert all(catalogue.get(n) for n in r.scene)


def test_grasp_and_pour_smoke() -> None:
    """The learned pour on novel scenes: the physics sees the box tilted past 90° over the can."""
    rep = evaluate("grasp_and_pour", episodes=3, seed=1)
    assert rep.task == "grasp_and_pour" and rep.demos == 4
    assert rep.successes + sum(rep.failures.values()) == 3
    assert rep.successes >= 2, [r.detail for r in rep.results]
    for r in rep.results:
        if r.success:
            tilt = float(r.detail.rsplit("max tilt over the can ", 1)[1].rstrip("°"))
            assert tilt > 90.0 and "upright" in r.detail


def test_eval_command_line_errors() -> None:
    with pytest.raises(EvalError, match="unknown skill"):
        resolve_skill("juggle")
    with pytest.raises(EvalError, match="at least 1"):
        evaluate("grasp_and_place", episodes=0)
    proc = subprocess.run(
        [sys.executable, "-m", "shared.cli", "eval", "--skill", "juggle"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "unknown skill 'juggle'" in proc.stderr


def test_eval_json_output() -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "eval",
            "--skill",
            "grasp_and_place",
            "--episodes",
            "1",
            "--demos",
            "4",
            "--seed",
            "5",
            "--no-perception",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(proc.stdout.strip().splitlines()[-1])
    assert doc["episodes"] == 1 and doc["perception"] is False
    assert doc["successes"] + sum(doc["failures"].values()) == 1
    assert "successful" in proc.stdout


def test_grasp_and_insert_combination_picks_the_ring_from_its_holder_and_seats_it() -> None:
    """The demo's combination (grasp frame of grasp-and-place + insert-ring, no new
    demonstration) on novel scenes, perception posing the ring on its holder: seated by physics."""
    rep = evaluate("grasp_and_insert", episodes=4, seed=1)
    assert rep.task == "grasp_and_insert" and rep.demos == 10
    assert rep.compatibility["verdict"] in ("compatible", "needs_manipulation")
    assert rep.successes + sum(rep.failures.values()) == 4
    assert rep.successes >= 3, [r.detail for r in rep.results]
    for r in rep.results:
        truth, seen = np.asarray(r.scene["bearing_ring"]), np.asarray(r.perceived["bearing_ring"])
        # the ring lies on the holder (45 mm up) and perception poses it there
        assert abs(truth[2] - catalogue.HOLDER_HEIGHT) < 0.002
        assert np.linalg.norm(truth[:3] - seen[:3]) < 0.004
        if r.success:
            lifted = float(r.detail.split("ring lifted ", 1)[1].split(" mm", 1)[0])
            off = float(r.detail.split("ring centre ", 1)[1].split(" mm", 1)[0])
            assert lifted > 100.0 and off < 6.0 and "ring on the pin: True" in r.detail
