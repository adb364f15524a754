"""Schema generation: deterministic offline schemas, and model drafts checked with up to three attempts."""

from __future__ import annotations

import pytest

from services.agent.openai_client import ChatClient, ClientConfig
from services.agent.schema_gen import (
    SchemaGenerationError,
    SchemaGenerator,
    combine_schemas,
    schema_from_description,
    strip_fences,
)
from shared.skill_schema import SchemaError, parse_schema

from .standin_server import Scripted, content_answer

GOOD_YAML = """\
action_name: SkillStackObjects
explanation: The robot picks one object up and stacks it on another.
possible_fields:
  object_to_stack: {type: str, description: the object that goes on top}
  base_object: {type: str, description: the object underneath}
object_order: [self.object_to_stack, self.base_object]
"""


def test_combined_schema_takes_the_chosen_fields_in_frame_order(skills):
    s = combine_schemas(
        [
            (skills["SkillGraspAndPlace"], "self.object_to_grasp"),
            (skills["SkillInsertRing"], "self.measurement_unit"),
        ]
    )
    assert s.action_name == "SkillGraspAndInsertRing"
    assert s.object_order == ["self.object_to_grasp", "self.measurement_unit"]
    assert (
        s.field("measurement_unit").description
        == skills["SkillInsertRing"].field("measurement_unit").description
    )
    assert "SkillGraspAndPlace" in s.explanation and "SkillInsertRing" in s.explanation
    assert "already" not in s.explanation  # the held-object precondition is met by the grasp
    assert parse_schema(s.to_yaml()) == s  # passes the schema rules


def test_combined_schema_names_do_not_collide_and_fields_are_renamed(skills):
    pour, place = skills["SkillGraspAndPour"], skills["SkillGraspAndPlace"]
    s = combine_schemas([(pour, "self.object_to_grasp"), (place, "self.object_to_place")], taken=list(skills))
    assert s.action_name not in skills and s.action_name.startswith("Skill")
    same = combine_schemas(
        [(pour, "self.object_to_grasp"), (place, "self.object_to_grasp")], taken=list(skills)
    )
    assert same.field_names == ["object_to_grasp", "object_to_grasp_2"]
    with pytest.raises(SchemaError, match="at least two"):
        combine_schemas([(pour, "self.object_to_grasp")])
    with pytest.raises(SchemaError, match="no field"):
        combine_schemas([(pour, "self.nope"), (place, "self.object_to_place")])


def test_new_skill_schema_from_name_and_description():
    s = schema_from_description(
        "insert peg",
        "The robot pushes a peg into a hole.",
        [("peg", "the peg to insert"), ("hole plate", "the plate with the hole")],
    )
    assert s.action_name == "SkillInsertPeg" and s.field_names == ["peg", "hole_plate"]
    with pytest.raises(SchemaError, match="at least one object field"):
        schema_from_description("SkillX", "does x", [])
    with pytest.raises(SchemaError, match="explanation"):
        schema_from_description("SkillX", "   ", [("a", "b")])


def test_fences_are_stripped():
    assert strip_fences("```yaml\n" + GOOD_YAML + "```") == GOOD_YAML.rstrip("\n")


def _gen(server, attempts=3):  # type: ignore[no-untyped-def]
    return SchemaGenerator(
        ChatClient(ClientConfig(base_url=server.base_url, retries=0)), max_attempts=attempts
    )


def test_schema_from_images_is_validated_and_retried(standin):
    standin.script = [
        content_answer("Here is the schema:\naction_name: stack objects\n"),
        content_answer(GOOD_YAML.replace("self.base_object", "self.table")),
        content_answer("```yaml\n" + GOOD_YAML + "```"),
    ]
    out = _gen(standin).from_images([b"png1", b"png2"], hint="stacking")
    assert out.schema.action_name == "SkillStackObjects" and out.attempts == 3
    first = standin.requests[0]["messages"]
    assert first[0]["role"] == "system" and "snake_case" in first[0]["content"]
    assert [p["type"] for p in first[1]["content"]] == ["text", "image_url", "image_url"]
    # each retry carries the rule that was broken
    assert "not valid" in standin.requests[1]["messages"][-1]["content"]
    assert "references unknown field 'table'" in standin.requests[2]["messages"][-1]["content"]


def test_three_invalid_drafts_fail_with_every_reason(standin):
    standin.script = [content_answer("action_name: SkillX\n")] * 3
    with pytest.raises(SchemaGenerationError) as err:
        _gen(standin).from_images([b"png"])
    assert len(err.value.attempts) == 3 and "missing mandatory field" in str(err.value)


def test_schema_generation_reports_a_dead_server(standin):
    standin.script = [Scripted(500, "boom")]
    with pytest.raises(SchemaGenerationError, match="server error 500"):
        _gen(standin).from_images([b"png"])


def test_model_combination_rejects_a_taken_name(standin, skills):
    standin.script = [
        content_answer(GOOD_YAML.replace("SkillStackObjects", "SkillGraspAndPlace")),
        content_answer(GOOD_YAML),
    ]
    out = _gen(standin).combine(
        [
            (skills["SkillGraspAndPlace"], "self.object_to_grasp"),
            (skills["SkillInsertRing"], "self.measurement_unit"),
        ],
        taken=list(skills),
    )
    assert out.attempts == 2 and out.schema.action_name == "SkillStackObjects"
    user = standin.requests[0]["messages"][1]["content"]
    assert "use its field self.object_to_grasp" in user and "action_name: SkillInsertRing" in user


def test_offline_generator_cannot_read_images():
    with pytest.raises(SchemaGenerationError, match="vision-language model"):
        SchemaGenerator().from_images([b"png"])
