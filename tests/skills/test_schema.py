"""Schema validation: thesis Listing B.4 rules, safe names, unknown keys (shared/skill_schema.py)."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from shared.skill_schema import SchemaError, is_skill_name, parse_schema, validate_schema

GOOD = {
    "action_name": "SkillStackObjects",
    "explanation": "Stack one object on top of another.",
    "possible_fields": {
        "object_to_stack": {"type": "str", "description": "The object to put on top."},
        "base_object": {"type": "str", "description": "The object at the bottom."},
    },
    "object_order": ["self.object_to_stack", "self.base_object"],
}


def _with(path: list[str], value: object) -> dict[str, Any]:
    d: dict[str, Any] = copy.deepcopy(GOOD)
    node: Any = d
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


def test_valid_schema_round_trips_through_yaml():
    s = validate_schema(GOOD)
    assert s.object_order == GOOD["object_order"] and s.field_names == ["object_to_stack", "base_object"]
    assert parse_schema(s.to_yaml()) == s
    assert s.frame_index("self.base_object") == 1 and s.frame_index("base_object") == 1


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (["explanation"], KeyError, "missing mandatory field: explanation"),
        (["action_name"], "StackObjects", "must be CamelCase and start with 'Skill'"),
        (["action_name"], "Skill_stack", "must be CamelCase"),
        (["action_name"], "Skill../../etc", "must be CamelCase"),
        (["explanation"], "   ", "non-empty string"),
        (["possible_fields"], {}, "non-empty"),
        (["possible_fields", "BaseObject"], {"type": "str", "description": "x"}, "not in snake_case"),
        (["possible_fields", "base_object", "type"], "int", "must be 'str'"),
        (["possible_fields", "base_object", "description"], "", "non-empty string"),
        (["possible_fields", "base_object", "colour"], "red", "unknown key"),
        (["object_order"], ["object_to_stack", "self.base_object"], "must start with 'self.'"),
        (["object_order"], ["self.object_to_stack", "self.table"], "unknown field 'table'"),
        (["object_order"], ["self.object_to_stack"], "missing from object_order"),
        (["object_order"], ["self.base_object", "self.base_object"], "twice"),
        (["version"], 2, "unknown key"),
    ],
)
def test_each_broken_rule_is_named(path, value, message):
    with pytest.raises(SchemaError, match=message):
        validate_schema(_with(path, value))


def test_yaml_errors_and_safe_names():
    with pytest.raises(SchemaError, match="YAML parsing error"):
        parse_schema("action_name: [unclosed")
    with pytest.raises(SchemaError, match="mapping"):
        parse_schema("- just a list")
    assert is_skill_name("SkillGraspAndPlace")
    assert not is_skill_name("Skill/../x") and not is_skill_name("Skill" + "A" * 80)
