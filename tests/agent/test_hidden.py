"""The agent tells the person what its camera cannot see instead of acting on an incomplete scene."""

from __future__ import annotations

from services.agent.hidden import hidden_note
from shared.messages import HiddenRegion, HiddenTable

from .conftest import make_scene
from .test_agent import MemoryPort, offline_agent

BOX_ONE_CAN = make_scene("cracker_box", "master_chef_can")
#: the demo's turn 3: the potted-meat tin stood in the cracker box's shadow, around (0.50, 0.31)
BEHIND_BOX = HiddenTable(
    fraction=0.12,
    regions=[HiddenRegion(lo=(0.45, 0.05), hi=(0.68, 0.6), centre=(0.57, 0.34), area=0.094, by=["object"])],
)


def test_a_generic_name_with_a_hidden_region_asks_instead_of_moving(planner, skills):
    port = MemoryPort(BOX_ONE_CAN)
    res = offline_agent(planner, skills, port).say("put the crackers on the can", hidden=BEHIND_BOX)
    assert res.outcome == "clarification"
    assert "execute" not in port.verbs() and "predict" not in port.verbs()
    assert "(0.57, 0.34)" in res.messages[0] and "another can" in res.messages[0]


def test_without_a_hidden_region_the_same_request_moves(planner, skills):
    port = MemoryPort(BOX_ONE_CAN)
    res = offline_agent(planner, skills, port).say("put the crackers on the can")
    assert res.outcome == "motion" and "execute" in port.verbs()


def test_an_exact_name_of_a_visible_object_is_not_questioned(planner, skills):
    port = MemoryPort(BOX_ONE_CAN)
    res = offline_agent(planner, skills, port).say(
        "place the cracker box on the coffee can", hidden=BEHIND_BOX
    )
    assert res.outcome == "motion" and "execute" in port.verbs()


def test_a_missing_object_is_said_to_be_possibly_hidden():
    note = hidden_note("put the box on the mug", BOX_ONE_CAN, BEHIND_BOX)
    assert note is not None and "the mug" in note and "behind the objects" in note
    arm = HiddenTable(
        fraction=0.02,
        regions=[HiddenRegion(lo=(0.4, 0.2), hi=(0.6, 0.4), centre=(0.5, 0.31), area=0.03, by=["robot"])],
    )
    note = hidden_note("put the box on the mug", BOX_ONE_CAN, arm)
    assert note is not None and "near (0.50, 0.31)" in note and "by the arm" in note


def test_a_region_too_small_to_hold_the_object_is_not_mentioned():
    small = HiddenTable(
        fraction=0.001,
        regions=[
            HiddenRegion(lo=(0.5, 0.3), hi=(0.53, 0.33), centre=(0.51, 0.31), area=0.0009, by=["object"])
        ],
    )
    # the smallest can's footprint is 0.006 m²
    assert hidden_note("put the crackers on the can", BOX_ONE_CAN, small) is None
