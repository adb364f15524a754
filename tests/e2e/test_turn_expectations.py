"""The demo checks each turn against what its script expects (fast, no processes).

A turn that expects a question must not move the robot, even if the motion it made instead
happened to succeed: in a fresh run perception missed the second can, the agent saw one can,
and the robot placed the box on it while ``demo.json`` still said ``ok: true``.
"""

from __future__ import annotations

import pytest

from services.demo.main_job import FULL_TURNS, expectation_met


def test_a_question_turn_that_moved_the_robot_is_not_met() -> None:
    met, why = expectation_met("clarification", "motion", executions=1, success=True)
    assert not met and "robot moved" in why


@pytest.mark.parametrize("expect", ["clarification", "no_skill", "combination"])
def test_a_turn_that_moves_nothing_is_met_only_with_its_outcome(expect: str) -> None:
    assert expectation_met(expect, expect, executions=0, success=None) == (True, "")
    met, why = expectation_met(expect, "message", executions=0, success=None)
    assert not met and expect in why and "message" in why


@pytest.mark.parametrize("expect", ["motion", "direct"])
def test_a_motion_turn_must_move_and_succeed_by_physics(expect: str) -> None:
    assert expectation_met(expect, "motion", executions=1, success=True) == (True, "")
    assert expectation_met(expect, "clarification", executions=0, success=False)[0] is False
    met, why = expectation_met(expect, "motion", executions=1, success=False)
    assert not met and "physics" in why


def test_every_scripted_turn_expects_a_known_outcome() -> None:
    for turn in FULL_TURNS:
        # an unknown expectation could never be met: the check would fail every run
        assert turn.expect in ("motion", "clarification", "no_skill", "combination", "direct"), turn
