"""Dynamic tools from schemas, and the checks every tool call passes before it may act."""

from __future__ import annotations

import json

import pytest

from services.agent.library import load_library
from services.agent.tools import STATIC_TOOLS, ToolRegistry
from services.agent.validation import ToolValidationError, validate_call
from shared.skill_schema import SchemaError

from .conftest import make_scene

SCENE = make_scene("cracker_box", "master_chef_can", "potted_meat_can")


def test_every_skill_becomes_an_openai_tool_with_its_fields(skills):
    reg = ToolRegistry(skills.values())
    tools = {t["function"]["name"]: t["function"] for t in reg.openai_tools()}
    assert set(tools) == set(STATIC_TOOLS) | set(skills)
    pour = tools["SkillGraspAndPour"]
    assert pour["parameters"]["required"] == ["object_to_grasp", "target_container"]
    assert pour["parameters"]["properties"]["target_container"]["type"] == "string"
    assert pour["parameters"]["additionalProperties"] is False
    assert "tilts" in pour["description"]
    combine = tools["CombineSkills"]["parameters"]
    assert combine["properties"]["combination_dict"]["type"] == "object"
    assert tools["StopRobot"]["parameters"]["properties"] == {}
    json.dumps(reg.openai_tools())  # plain JSON


def test_object_order_maps_arguments_to_frames_whatever_order_they_come_in(skills):
    reg = ToolRegistry(skills.values())
    a = validate_call(
        "SkillGraspAndPour",
        {"target_container": "master_chef_can", "object_to_grasp": "cracker_box"},
        reg,
        SCENE,
    )
    b = validate_call(
        "SkillGraspAndPour",
        json.dumps({"object_to_grasp": "cracker_box", "target_container": "master_chef_can"}),
        reg,
        SCENE,
    )
    assert [o.name for o in a.frames] == [o.name for o in b.frames] == ["cracker_box", "master_chef_can"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        ('{"object_to_grasp": "cracker_box", "target_container": ', "not valid JSON"),
        ("[1, 2]", "must be a JSON object"),
        ({"object_to_grasp": "cracker_box"}, "target_container: Field required"),
        (
            {"object_to_grasp": 3, "target_container": "master_chef_can"},
            "object_to_grasp: Input should be a valid string",
        ),
        ({"object_to_grasp": "cracker_box", "target_container": "bowl"}, "'bowl' is not a detected object"),
        ({"object_to_grasp": "cracker_box", "target_container": "can"}, "could mean"),
        (
            {"object_to_grasp": "cracker_box", "target_container": "cracker_box"},
            "each role needs its own object",
        ),
        (
            {"object_to_grasp": "cracker_box", "target_container": "master_chef_can", "speed": "fast"},
            "speed: Extra inputs are not permitted",
        ),
    ],
)
def test_invalid_skill_calls_are_rejected_with_the_reason(skills, args, needle):
    reg = ToolRegistry(skills.values())
    with pytest.raises(ToolValidationError, match=needle):
        validate_call("SkillGraspAndPour", args, reg, SCENE)


def test_undetected_object_error_lists_what_is_detected(skills):
    reg = ToolRegistry(skills.values())
    with pytest.raises(ToolValidationError) as err:
        validate_call(
            "SkillGraspAndPlace", {"object_to_grasp": "mug", "object_to_place": "cracker_box"}, reg, SCENE
        )
    assert "cracker_box, master_chef_can, potted_meat_can" in str(err.value)


def test_a_unique_full_name_is_normalised_to_the_scene_name(skills):
    reg = ToolRegistry(skills.values())
    vc = validate_call(
        "SkillGraspAndPlace", {"object_to_grasp": "Cracker Box", "object_to_place": "spam"}, reg, SCENE
    )
    assert vc.call.arguments == {"object_to_grasp": "cracker_box", "object_to_place": "potted_meat_can"}


def test_unknown_tool_is_rejected(skills):
    with pytest.raises(ToolValidationError, match="there is no tool 'SkillFly'"):
        validate_call("SkillFly", {}, ToolRegistry(skills.values()), SCENE)


def test_combine_checks_skills_fields_and_compatibility(skills):
    reg = ToolRegistry(skills.values())
    good = {
        "combination_dict": {
            "SkillGraspAndPlace": "self.object_to_grasp",
            "SkillInsertRing": "self.measurement_unit",
        }
    }
    vc = validate_call("CombineSkills", good, reg, [])
    assert vc.sources == [
        ("SkillGraspAndPlace", "self.object_to_grasp"),
        ("SkillInsertRing", "self.measurement_unit"),
    ]
    with pytest.raises(ToolValidationError, match="no skill 'SkillStackObjects'"):
        validate_call(
            "CombineSkills",
            {
                "combination_dict": {
                    "SkillStackObjects": "self.object_to_stack",
                    "SkillInsertRing": "self.measurement_unit",
                }
            },
            reg,
            [],
        )
    with pytest.raises(
        ToolValidationError, match="has no field 'self.ring'; its fields: self.measurement_unit"
    ):
        validate_call(
            "CombineSkills",
            {
                "combination_dict": {
                    "SkillGraspAndPlace": "self.object_to_grasp",
                    "SkillInsertRing": "self.ring",
                }
            },
            reg,
            [],
        )
    with pytest.raises(ToolValidationError, match="combination_dict"):
        validate_call(
            "CombineSkills", {"combination_dict": {"SkillInsertRing": "self.measurement_unit"}}, reg, []
        )
    seen: list[list[tuple[str, str]]] = []

    def incompatible(sources: list[tuple[str, str]]) -> dict:
        seen.append(sources)
        return {"compatible": False, "reasons": ["frame 0 ends where frame 1 starts: gripper states differ"]}

    with pytest.raises(ToolValidationError, match="gripper states differ"):
        validate_call("CombineSkills", good, reg, [], compat=incompatible)
    assert seen == [vc.sources]


def test_a_new_schema_becomes_a_tool_immediately(skills):
    from services.agent.schema_gen import schema_from_description

    reg = ToolRegistry(skills.values())
    new = schema_from_description(
        "SkillPushObject",
        "The robot pushes an object along the table.",
        [("object_to_push", "the object to push")],
    )
    with pytest.raises(ToolValidationError):
        validate_call("SkillPushObject", {"object_to_push": "cracker_box"}, reg, SCENE)
    reg.add(new)
    assert (
        validate_call("SkillPushObject", {"object_to_push": "cracker_box"}, reg, SCENE).frames[0].name
        == "cracker_box"
    )
    with pytest.raises(ValueError, match="static tool"):
        reg.add(type(new)(action_name="StopRobot", explanation="x", fields=new.fields))


def test_library_skips_a_broken_schema_and_strict_mode_names_it(tmp_path, skills):
    for name, schema in skills.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "schema.yaml").write_text(schema.to_yaml())
    (tmp_path / "SkillBroken").mkdir()
    (tmp_path / "SkillBroken" / "schema.yaml").write_text(
        "action_name: SkillBroken\nexplanation: [unclosed\n"
    )
    assert set(load_library(tmp_path)) == set(skills)
    with pytest.raises(SchemaError, match="SkillBroken"):
        load_library(tmp_path, strict=True)
    with pytest.raises(SchemaError, match="not a directory"):
        load_library(tmp_path / "nope")
