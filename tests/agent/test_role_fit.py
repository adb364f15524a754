"""Role fit (an object must be able to play the field it is put in) and retries that change something.

The classes a role was taught with come from a skill library written by the real skill engine
(``train_skill`` on synthetic demonstrations whose frames carry the thesis' object names); the
kinds come from the catalogue (``shared/objects.yaml``: graspable, fixed, container).
"""

from __future__ import annotations

import itertools

import pytest

from services.agent.agent import Agent, TurnResult
from services.agent.backends import OfflineBackend, OpenAIBackend
from services.agent.openai_client import ClientConfig
from services.agent.rolefit import load_taught, role_kind
from services.agent.tools import ToolRegistry
from services.agent.validation import ToolValidationError, validate_call
from shared import objects as catalogue

from .conftest import make_scene, scene_object
from .standin_server import tool_calls_answer
from .test_agent import MemoryPort


def test_the_library_says_what_each_role_was_taught_with(library, skills) -> None:  # type: ignore[no-untyped-def]
    assert load_taught(library, skills) == {
        "SkillGraspAndPlace": {"object_to_grasp": ("cracker_box",), "object_to_place": ("master_chef_can",)},
        "SkillInsertRing": {"measurement_unit": ("ring_measurement_unit",)},
    }


def test_a_cracker_box_cannot_be_the_measurement_unit(registry) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene("cracker_box", "bearing_ring", "ring_measurement_unit")
    with pytest.raises(ToolValidationError) as err:
        validate_call("SkillInsertRing", {"measurement_unit": "Cracker_box"}, registry, scene)
    msg = str(err.value)
    assert "measurement_unit='cracker_box' cannot play that role" in msg
    assert "taught with ring_measurement_unit" in msg and "is not fixed" in msg
    assert msg.endswith("detected objects that fit measurement_unit: ring_measurement_unit")
    assert (err.value.field, err.value.value) == ("measurement_unit", "cracker_box")
    ok = validate_call("SkillInsertRing", {"measurement_unit": "ring_measurement_unit"}, registry, scene)
    assert ok.call.arguments == {"measurement_unit": "ring_measurement_unit"}


def test_a_skill_taught_on_a_box_takes_every_graspable_object_and_no_fixture(registry) -> None:  # type: ignore[no-untyped-def]
    names = list(catalogue.CATALOGUE)
    scene = make_scene(*names)
    accepted = []
    for a, b in itertools.permutations(names, 2):
        try:
            validate_call("SkillGraspAndPlace", {"object_to_grasp": a, "object_to_place": b}, registry, scene)
            accepted.append((a, b))
        except ToolValidationError as exc:
            assert "cannot play that role" in str(exc)
    graspable = [n for n in names if "graspable" in catalogue.CATALOGUE[n].attributes]
    assert len(graspable) == 6 and len(names) == 8
    # generalisation: every ordered pair of the six loose objects (30 of 56), e.g. the ring on a bowl
    assert sorted(accepted) == sorted(itertools.permutations(graspable, 2))
    assert ("bearing_ring", "bowl") in accepted and ("cracker_box", "ring_holder") not in accepted


def test_a_field_that_names_a_container_takes_only_containers_even_untaught(skills) -> None:  # type: ignore[no-untyped-def]
    registry = ToolRegistry(skills.values())  # no library: only the schema's own words count
    names = list(catalogue.CATALOGUE)
    scene = make_scene(*names)
    fits = []
    for target in names:
        if target == "bearing_ring":
            continue
        args = {"object_to_grasp": "bearing_ring", "target_container": target}
        try:
            validate_call("SkillGraspAndPour", args, registry, scene)
            fits.append(target)
        except ToolValidationError as exc:
            assert "the schema asks for a container object" in str(exc)
    assert fits == ["master_chef_can", "bowl", "mug"]
    kind = role_kind(skills["SkillGraspAndPour"], "target_container")
    assert kind.from_schema == {"container"} and kind.from_taught == frozenset()


def test_an_object_the_catalogue_does_not_know_is_not_refused(registry) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene("cracker_box") + [scene_object("gauge_7", "unknown")]
    ok = validate_call("SkillInsertRing", {"measurement_unit": "gauge_7"}, registry, scene)
    assert ok.objects["measurement_unit"].name == "gauge_7"


def test_a_combined_skill_keeps_the_kinds_of_the_roles_it_took(registry) -> None:  # type: ignore[no-untyped-def]
    port = MemoryPort(make_scene("bearing_ring", "ring_measurement_unit", "cracker_box"))
    agent = Agent(OfflineBackend(), registry, port=port)
    combo = {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}
    call = validate_call("CombineSkills", {"combination_dict": combo}, registry, port.scene)
    before = set(registry.skills)
    outcome = agent._combine(call, TurnResult())  # what an accepted CombineSkills does
    new = sorted(set(registry.skills) - before)
    assert outcome.startswith("created ") and len(new) == 1
    assert registry.taught[new[0]] == {
        "object_to_grasp": ("cracker_box",),
        "measurement_unit": ("ring_measurement_unit",),
    }
    wrong = {"object_to_grasp": "bearing_ring", "measurement_unit": "cracker_box"}
    with pytest.raises(ToolValidationError, match="cannot play that role"):
        validate_call(new[0], wrong, registry, port.scene)
    right = {"object_to_grasp": "bearing_ring", "measurement_unit": "ring_measurement_unit"}
    assert (
        validate_call(new[0], right, registry, port.scene).objects["object_to_grasp"].name == "bearing_ring"
    )


# -- the model is told, and tries again ------------------------------------------------------


def test_a_model_that_puts_the_box_in_the_units_role_is_told_why_and_nothing_moves(standin, registry) -> None:  # type: ignore[no-untyped-def]
    bad = ("SkillInsertRing", {"measurement_unit": "cracker_box"})
    standin.script = [tool_calls_answer(bad), tool_calls_answer(bad), tool_calls_answer(bad)]
    port = MemoryPort(make_scene("cracker_box", "bearing_ring", "ring_measurement_unit"))
    config = ClientConfig(base_url=standin.base_url, model="standin", timeout_s=5.0, retries=0)
    res = Agent(OpenAIBackend(config), registry, port=port).say("measure the ring")
    assert res.attempts == 3 and res.outcome == "failed" and len(standin.requests) == 3
    assert port.verbs() == ["capture"]  # refused three times: no prediction, no motion
    fed_back = standin.requests[1]["messages"][-1]
    assert fed_back["role"] == "tool" and "taught with ring_measurement_unit" in fed_back["content"]
    assert "cannot play that role" in res.messages[0]


def test_offline_retry_leaves_the_refused_object_out_and_asks_when_none_is_left(
    planner, skills, library
) -> None:  # type: ignore[no-untyped-def]
    registry = ToolRegistry(skills.values(), taught=load_taught(library, skills))
    scene = make_scene("cracker_box", "ring_holder", "master_chef_can")
    res = Agent(OfflineBackend(planner), registry).say("put the box on the holder", scene=scene)
    assert res.attempts == 2 and len(res.rejected) == 1
    assert "object_to_place='ring_holder' cannot play that role" in res.rejected[0]
    assert res.outcome == "clarification" and res.tool_calls[0].name == "TellUserAMessage"
    question = res.messages[0]
    assert "master_chef_can" in question and "ring_holder" not in question


def test_offline_planner_takes_the_next_fitting_object_when_one_is_excluded(planner, skills) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene("cracker_box", "master_chef_can", "master_chef_can_2")
    text = "put the crackers on the can"
    asked = planner.plan(text, skills, scene)
    assert asked.outcome == "clarification"  # two cans: it asks which
    excluded = {("SkillGraspAndPlace", "object_to_place"): frozenset({"master_chef_can"})}
    plan = planner.plan(text, skills, scene, exclude=excluded)
    assert [(c.name, c.arguments) for c in plan.calls] == [
        ("SkillGraspAndPlace", {"object_to_grasp": "cracker_box", "object_to_place": "master_chef_can_2"})
    ]


def test_offline_retry_never_proposes_a_refused_call_again(planner, skills) -> None:  # type: ignore[no-untyped-def]
    def never(sources):  # type: ignore[no-untyped-def]
        return {"verdict": "incompatible", "reasons": ["both frames own the whole trajectory"]}

    agent = Agent(OfflineBackend(planner), ToolRegistry(skills.values()), compat=never)
    res = agent.say(
        "Merge SkillGraspAndPlace and SkillInsertRing using the object to grasp and the measurement unit",
        scene=make_scene("bearing_ring", "ring_measurement_unit"),
    )
    # before: three identical CombineSkills, all refused; now the second attempt says why
    assert res.attempts == 2 and len(res.rejected) == 1 and res.outcome == "failed"
    assert [c.name for c in res.tool_calls] == ["TellUserAMessage"]
    assert "both frames own the whole trajectory" in res.messages[0]
