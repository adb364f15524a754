"""The agent's tools: five static ones and one dynamic tool per skill schema (thesis 4.1.2, B).

Every answer of a model is a tool call. Static tools cover talking, refusing, starting and
stopping the robot and combining skills. Each skill becomes a tool at run time: a pydantic
model built from its schema (docstring = explanation, one ``str`` field per object role),
so a newly taught or combined skill is callable the moment its schema exists. The model
names objects per role; the schema's ``object_order`` puts them in frame order, whatever
order the model wrote them in.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field, create_model

from shared.skill_schema import SkillSchema


class StaticTool(BaseModel):
    model_config = ConfigDict(extra="forbid")


class NoToolsAvailable(StaticTool):
    """Use this when none of the other tools can do what the person asks. Say why, speaking as the robot."""

    why_cannot_do_anything: str = Field(
        min_length=1,
        description=(
            "Why nothing can be done, in the robot's own voice; ask what the person means "
            "if the request was vague."
        ),
    )


class TellUserAMessage(StaticTool):
    """Use this to say something to the person: answers, greetings, questions back, explanations."""

    message: str = Field(
        min_length=1, description="What the robot says to the person, in the robot's own voice."
    )


class StartRobot(StaticTool):
    """Use this to start (release) the robot so it may move again."""


class StopRobot(StaticTool):
    """Use this to stop the robot at once, e.g. when the person says stop."""


class CombineSkills(StaticTool):
    """Use this to build a new skill from frames of existing skills when no single skill does the job.

    Each key of ``combination_dict`` is a skill's action_name, its value the field of that skill
    (with the ``self.`` prefix) that the new skill takes over. The order of the entries is the
    order of the frames in the new skill: the object handled first comes first. The new skill
    becomes a tool right away; call it next to carry the task out.
    """

    combination_dict: dict[str, str] = Field(
        min_length=2,
        description=(
            "Skill action_name -> field of that skill with 'self.' prefix, in the order the objects "
            "are used, "
            'e.g. {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}.'
        ),
    )


STATIC_TOOLS: dict[str, type[StaticTool]] = {
    t.__name__: t for t in (NoToolsAvailable, TellUserAMessage, StartRobot, StopRobot, CombineSkills)
}


class SkillToolBase(BaseModel):
    """Base of every generated skill tool."""

    model_config = ConfigDict(extra="forbid", str_strip_whitespace=True)
    SCHEMA: ClassVar[Any] = None  # the SkillSchema it was generated from (set on the class)


def skill_tool_model(schema: SkillSchema) -> type[SkillToolBase]:
    """The pydantic model of one skill's tool (fields in object order, all required strings)."""
    fields: dict[str, Any] = {
        f.name: (str, Field(min_length=1, description=f.description)) for f in schema.fields
    }
    model = create_model(schema.action_name, __base__=SkillToolBase, __doc__=schema.explanation, **fields)
    model.SCHEMA = schema
    return model


def _clean(node: Any) -> Any:
    """JSON schema without pydantic's titles (servers and small models do better without them)."""
    if isinstance(node, dict):
        return {k: _clean(v) for k, v in node.items() if k != "title"}
    if isinstance(node, list):
        return [_clean(v) for v in node]
    return node


def openai_tool(model: type[BaseModel], description: str | None = None) -> dict[str, Any]:
    """One tool in the OpenAI chat-completions ``tools`` format."""
    params = _clean(model.model_json_schema())
    params.setdefault("properties", {})
    params.setdefault("required", [])
    params["additionalProperties"] = False
    return {
        "type": "function",
        "function": {
            "name": model.__name__,
            "description": " ".join((description or model.__doc__ or "").split()),
            "parameters": params,
        },
    }


class ToolRegistry:
    """The tools of one conversation: the static ones plus one per skill schema.

    ``add`` makes a new (taught or combined) skill a tool immediately. ``taught`` holds, per
    skill and field, the object classes its demonstrations used (:mod:`.rolefit`): what
    validation reads to refuse an object that cannot play a role.
    """

    def __init__(
        self,
        schemas: Iterable[SkillSchema] = (),
        taught: Mapping[str, Mapping[str, Sequence[str]]] | None = None,
    ) -> None:
        self._skills: dict[str, SkillSchema] = {}
        self._models: dict[str, type[SkillToolBase]] = {}
        self.taught: dict[str, dict[str, tuple[str, ...]]] = {}
        for s in schemas:
            self.add(s)
        for skill, fields in (taught or {}).items():
            self.set_taught(skill, fields)

    def add(self, schema: SkillSchema, taught: Mapping[str, Sequence[str]] | None = None) -> None:
        if schema.action_name in STATIC_TOOLS:
            raise ValueError(f"a skill may not be called {schema.action_name}: that is a static tool")
        self._skills[schema.action_name] = schema
        self._models[schema.action_name] = skill_tool_model(schema)
        if taught is not None:
            self.set_taught(schema.action_name, taught)

    def set_taught(self, skill: str, fields: Mapping[str, Sequence[str]]) -> None:
        """The classes each field of ``skill`` was demonstrated with (unknown fields are dropped)."""
        schema = self._skills.get(skill)
        if schema is None:
            return
        self.taught[skill] = {f: tuple(v) for f, v in fields.items() if f in schema.field_names and v}

    def remove(self, name: str) -> None:
        self._skills.pop(name, None)
        self._models.pop(name, None)
        self.taught.pop(name, None)

    @property
    def skills(self) -> dict[str, SkillSchema]:
        return dict(self._skills)

    def is_skill(self, name: str) -> bool:
        return name in self._skills

    def model(self, name: str) -> type[BaseModel]:
        if name in STATIC_TOOLS:
            return STATIC_TOOLS[name]
        if name in self._models:
            return self._models[name]
        raise KeyError(name)

    def names(self) -> list[str]:
        return list(STATIC_TOOLS) + list(self._skills)

    def openai_tools(self) -> list[dict[str, Any]]:
        out = [openai_tool(m) for m in STATIC_TOOLS.values()]
        for name, model in self._models.items():
            schema = self._skills[name]
            order = ", ".join(schema.field_names)
            out.append(
                openai_tool(
                    model, f"{schema.explanation} (Objects, in the order the robot uses them: {order}.)"
                )
            )
        return out
