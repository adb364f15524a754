"""Combine and run in one request (issue 15): an explicit combination that also asks for the task
creates the skill and runs it in the same request, the new skill's call validated and
role-checked like any other; a request that only asks to combine moves nothing.
"""

from __future__ import annotations

import pytest

from services.agent.agent import Agent
from services.agent.backends import OfflineBackend, OpenAIBackend
from services.agent.openai_client import ClientConfig
from services.agent.planner.combination import task_after_combination

from .conftest import make_scene
from .standin_server import tool_calls_answer
from .test_agent import MemoryPort

RING = make_scene("bearing_ring", "ring_measurement_unit", "cracker_box")
RING_ROLES = {"object_to_grasp": "bearing_ring", "measurement_unit": "ring_measurement_unit"}
COMBO = {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}


@pytest.mark.parametrize(
    "text, task",
    [
        (
            "combine SkillGraspAndPlace's grasp with SkillInsertRing's insertion and check the ring",
            "check the ring",
        ),
        (
            "Merge SkillGraspAndPlace and SkillInsertRing using the object to grasp and the measurement "
            "unit, then put the bearing ring into the measurement unit",
            "put the bearing ring into the measurement unit",
        ),
        ("combine SkillGraspAndPlace and SkillInsertRing to measure the ring", "measure the ring"),
        ("combine SkillGraspAndPlace and SkillInsertRing and then use it on the ring", "use it on the ring"),
        (
            "fuse SkillGraspAndPlace with SkillInsertRing. Afterwards do the quality check",
            "do the quality check",
        ),
        # only the combination: its own words ("and SkillInsertRing", "the object to grasp and
        # the measurement unit", "B's insertion", "... and combine them") start no task
        (
            "Merge SkillGraspAndPlace and SkillInsertRing using the object to grasp and the measurement unit",
            None,
        ),
        (
            "Combine the SkillGraspAndPlace and SkillInsertRing, using the 'object to grasp' and the "
            "'measurement unit'.",
            None,
        ),
        ("combine the grasp of SkillGraspAndPlace and the insertion of SkillInsertRing", None),
        ("take the grasp of SkillGraspAndPlace and the insertion of SkillInsertRing and combine them", None),
    ],
)
def test_the_task_part_of_a_combination_request(skills, text: str, task: str | None) -> None:  # type: ignore[no-untyped-def]
    assert task_after_combination(text, skills, ["SkillGraspAndPlace", "SkillInsertRing"]) == task


def test_combine_and_check_creates_the_skill_and_runs_it_on_the_named_objects(planner, registry) -> None:  # type: ignore[no-untyped-def]
    port = MemoryPort(RING)
    agent = Agent(OfflineBackend(planner), registry, port=port)
    res = agent.say("combine SkillGraspAndPlace's grasp with SkillInsertRing's insertion and check the ring")
    assert [(c.name, c.arguments) for c in res.tool_calls] == [
        ("CombineSkills", {"combination_dict": COMBO}),
        ("SkillGraspAndInsertRing", RING_ROLES),
    ]
    # one request: compatibility, combination, then the new skill predicted in frame order and run
    assert port.verbs() == ["capture", "compat", "combine", "predict", "execute"]
    assert ("predict", ("SkillGraspAndInsertRing", ["bearing_ring", "ring_measurement_unit"])) in port.log
    assert res.outcome == "combination" and not res.failed and res.attempts == 2
    assert res.executed[-1]["status"] == "executed"
    assert res.messages[-1].startswith("Done: SkillGraspAndInsertRing")


def test_a_request_that_only_combines_moves_nothing(planner, registry) -> None:  # type: ignore[no-untyped-def]
    port = MemoryPort(RING)
    agent = Agent(OfflineBackend(planner), registry, port=port)
    res = agent.say(
        "Merge SkillGraspAndPlace and SkillInsertRing using the object to grasp and the measurement unit"
    )
    assert [c.name for c in res.tool_calls] == ["CombineSkills"]
    assert "predict" not in port.verbs() and "execute" not in port.verbs()
    assert agent.registry.is_skill("SkillGraspAndInsertRing")  # made, and a tool for the next request
    again = agent.say("now use the combined skill to put the bearing ring into the measurement unit")
    assert [(c.name, c.arguments) for c in again.tool_calls] == [("SkillGraspAndInsertRing", RING_ROLES)]
    assert port.verbs()[-2:] == ["predict", "execute"]


def test_the_task_goes_only_to_the_new_skill_and_an_unfitting_task_is_not_run(planner, registry) -> None:  # type: ignore[no-untyped-def]
    port = MemoryPort(make_scene("cracker_box", "master_chef_can", "bearing_ring", "ring_measurement_unit"))
    agent = Agent(OfflineBackend(planner), registry, port=port)
    # "pour" is what none of the combined skill's parts does: it is created, nothing moves
    res = agent.say("combine SkillGraspAndPlace and SkillInsertRing and then pour the box into the can")
    assert [c.name for c in res.tool_calls] == ["CombineSkills", "NoToolsAvailable"]
    assert "execute" not in port.verbs()


def test_model_path_goes_on_with_the_new_skill_and_its_roles_are_checked(standin, registry) -> None:  # type: ignore[no-untyped-def]
    """A model answers CombineSkills, then puts the cracker box in the unit's role (refused: the
    role was taught with the unit), then the right call: the robot moves once, in the same request."""
    wrong = {"object_to_grasp": "bearing_ring", "measurement_unit": "cracker_box"}
    standin.script = [
        tool_calls_answer(("CombineSkills", {"combination_dict": COMBO})),
        tool_calls_answer(("SkillGraspAndInsertRing", wrong)),
        tool_calls_answer(("SkillGraspAndInsertRing", RING_ROLES)),
    ]
    config = ClientConfig(base_url=standin.base_url, model="standin", timeout_s=5.0, retries=0)
    port = MemoryPort(RING)
    res = Agent(OpenAIBackend(config), registry, port=port).say(
        "combine the grasp of SkillGraspAndPlace with the insertion of SkillInsertRing and check the ring"
    )
    assert [c.name for c in res.tool_calls] == ["CombineSkills", "SkillGraspAndInsertRing"]
    assert res.tool_calls[1].arguments == RING_ROLES
    assert port.verbs().count("execute") == 1 and len(standin.requests) == 3
    assert len(res.rejected) == 1 and "cannot play that role" in res.rejected[0]
    # the second request offers the new skill and says what CombineSkills did
    second = standin.requests[1]
    assert "SkillGraspAndInsertRing" in {t["function"]["name"] for t in second["tools"]}
    tool_msgs = [m["content"] for m in second["messages"] if m["role"] == "tool"]
    assert tool_msgs and tool_msgs[-1].startswith("created SkillGraspAndInsertRing")
    # the refusal went back to the model with the reason
    third = [m["content"] for m in standin.requests[2]["messages"] if m["role"] == "tool"]
    assert "cannot play that role" in third[-1]


@pytest.mark.parametrize(
    "text, task",
    [
        # the skills named in words: "grasp and place" is a name, not "... and place ..."
        ("merge grasp and place with insert ring taking object_to_grasp and measurement_unit", None),
        ("combine SkillTransfer's item with SkillGaugeRing's gauge to gauge the ring", "gauge the ring"),
        ("combine SkillTransfer and SkillGaugeRing using the item and gauge", None),
        # a one-word skill name in words is also a verb: "and transfer ..." is the task
        (
            "combine SkillTransfer and SkillGaugeRing and transfer the ring to the gauge",
            "transfer the ring to the gauge",
        ),
    ],
)
def test_names_in_words_and_one_word_fields_start_no_task(text: str, task: str | None) -> None:
    from pathlib import Path

    from services.agent.library import load_library

    here = Path(__file__).parent
    libs = {
        **load_library(here / "skills", strict=True),
        **load_library(here.parents[1] / "benchmarks" / "data" / "libraries" / "renamed", strict=True),
    }
    order = (
        ["SkillTransfer", "SkillGaugeRing"]
        if "Transfer" in text
        else ["SkillGraspAndPlace", "SkillInsertRing"]
    )
    assert task_after_combination(text, libs, order) == task
