"""The conversation loop: attempts, acting through a port, dry runs, confirmation, combination."""

from __future__ import annotations

from typing import Any

from services.agent.agent import Agent
from services.agent.backends import OfflineBackend, Proposal, TurnContext
from services.agent.executor import PortError
from services.agent.openai_client import RawToolCall
from services.agent.tools import ToolRegistry
from shared.messages import RoleObject, SceneObject

from .conftest import make_scene

BOX_TWO_CANS = make_scene("cracker_box", "master_chef_can", "potted_meat_can")
RING = make_scene("bearing_ring", "ring_measurement_unit")


class MemoryPort:
    """An in-memory port that records what the agent asked of the other services."""

    def __init__(self, scene: list[SceneObject], fail_predict: bool = False) -> None:
        self.scene = scene
        self.log: list[tuple[str, Any]] = []
        self.fail_predict = fail_predict

    def capture_scene(self, include_image: bool = False) -> tuple[list[SceneObject], bytes | None]:
        self.log.append(("capture", include_image))
        return self.scene, None

    def predict(self, skill: str, objects: list[RoleObject]) -> dict[str, Any]:
        self.log.append(("predict", (skill, [o.name for o in objects])))
        if self.fail_predict:
            raise PortError("skills service: no model for this skill")
        return {"n_points": 200, "trajectory": "..."}

    def execute(self, skill: str, prediction: dict[str, Any], wait: bool = True) -> dict[str, Any]:
        self.log.append(("execute", skill))
        return {"status": "executed", "execution_id": "e1"}

    def stop(self) -> dict[str, Any]:
        self.log.append(("stop", None))
        return {"ok": True}

    def start(self) -> dict[str, Any]:
        self.log.append(("start", None))
        return {"ok": True}

    def combine(self, sources: list[tuple[str, str]], name: str, schema_yaml: str) -> dict[str, Any]:
        self.log.append(("combine", (sources, name)))
        return {"ok": True}

    def check_compat(self, sources: list[tuple[str, str]]) -> dict[str, Any]:
        self.log.append(("compat", sources))
        return {"compatible": True}

    def verbs(self) -> list[str]:
        return [v for v, _ in self.log]


def offline_agent(planner, skills, port=None, **kw) -> Agent:  # type: ignore[no-untyped-def]
    return Agent(OfflineBackend(planner), ToolRegistry(skills.values()), port=port, **kw)


def test_a_request_captures_predicts_and_executes_in_frame_order(planner, skills):
    port = MemoryPort(BOX_TWO_CANS)
    res = offline_agent(planner, skills, port).say("pour the crackers into the coffee can")
    assert port.log == [
        ("capture", False),
        ("predict", ("SkillGraspAndPour", ["cracker_box", "master_chef_can"])),
        ("execute", "SkillGraspAndPour"),
    ]
    assert res.outcome == "motion" and res.executed[0]["status"] == "executed"


def test_dry_run_predicts_but_never_executes(planner, skills):
    port = MemoryPort(BOX_TWO_CANS)
    res = offline_agent(planner, skills, port).say("put the box on the spam", dry_run=True)
    assert "predict" in port.verbs() and "execute" not in port.verbs()
    assert "dry run" in res.executed[0]["status"]


def test_confirm_declined_means_no_motion(planner, skills):
    port = MemoryPort(BOX_TWO_CANS)
    asked: list[str] = []
    agent = offline_agent(planner, skills, port, confirm=lambda q: asked.append(q) or False)
    res = agent.say("put the box on the spam")
    assert len(asked) == 1 and "SkillGraspAndPlace" in asked[0]
    assert "predict" not in port.verbs() and "execute" not in port.verbs()
    assert "will not" in res.messages[-1]


def test_talk_and_clarification_never_reach_the_robot(planner, skills):
    port = MemoryPort(BOX_TWO_CANS)
    agent = offline_agent(planner, skills, port)
    for text in [
        "hello",
        "what can you do?",
        "put the box on the can",
        "put the mug on the box",
        "prepare breakfast",
    ]:
        agent.say(text)
    assert set(port.verbs()) == {"capture"}


def test_clarification_answer_in_the_next_turn_runs_the_skill(planner, skills):
    port = MemoryPort(BOX_TWO_CANS)
    agent = offline_agent(planner, skills, port)
    first = agent.say("put the box on the can")
    assert first.outcome == "clarification"
    second = agent.say("the small one")
    assert [c.arguments for c in second.tool_calls] == [
        {"object_to_grasp": "cracker_box", "object_to_place": "potted_meat_can"}
    ]
    assert port.verbs().count("execute") == 1


def test_implicit_combination_creates_the_skill_and_runs_it(planner, skills):
    port = MemoryPort(RING)
    agent = offline_agent(planner, skills, port)
    res = agent.say("Measure the ring")
    names = [c.name for c in res.tool_calls]
    assert names[0] == "CombineSkills" and len(names) == 2
    new = names[1]
    assert agent.registry.is_skill(new)  # a tool at once
    assert res.tool_calls[1].arguments == {
        "object_to_grasp": "bearing_ring",
        "measurement_unit": "ring_measurement_unit",
    }
    assert (
        "compat",
        [("SkillGraspAndPlace", "self.object_to_grasp"), ("SkillInsertRing", "self.measurement_unit")],
    ) in port.log
    assert port.verbs()[-3:] == ["combine", "predict", "execute"]
    again = agent.say("measure the ring")  # next time: the combined skill directly
    assert [c.name for c in again.tool_calls] == [new]


def test_stop_goes_to_the_robot(planner, skills):
    port = MemoryPort(BOX_TWO_CANS)
    res = offline_agent(planner, skills, port).say("stop")
    # the stop goes out first and alone: it waits for no scene (issue 15: stop is not a model's
    # decision, and it must not depend on perception either)
    assert port.verbs() == ["stop"] and res.outcome == "control"


def test_a_failing_service_is_reported_not_raised(planner, skills):
    port = MemoryPort(BOX_TWO_CANS, fail_predict=True)
    res = offline_agent(planner, skills, port).say("put the box on the spam")
    assert res.executed[0]["status"] == "failed"
    assert "no model for this skill" in res.messages[-1]


class ScriptedBackend:
    """A backend that proposes fixed calls per attempt (to test the attempt loop alone)."""

    name = "scripted"

    def __init__(self, attempts: list[list[tuple[str, Any]]]) -> None:
        self.attempts = attempts
        self.feedback: list[list[str]] = []

    def propose(self, ctx: TurnContext) -> Proposal:
        self.feedback.append([e for _, e in ctx.feedback])
        calls = self.attempts[min(ctx.attempt, len(self.attempts) - 1)]
        return Proposal([RawToolCall(n, a, id=f"c{i}") for i, (n, a) in enumerate(calls)])

    def record(self, results: Any) -> None:
        pass

    def reset(self) -> None:
        pass


def test_three_invalid_attempts_are_reported_and_nothing_moves(skills):
    port = MemoryPort(BOX_TWO_CANS)
    events: list[tuple[str, dict]] = []
    bad = [("SkillGraspAndPlace", {"object_to_grasp": "banana", "object_to_place": "cracker_box"})]
    backend = ScriptedBackend([bad])
    agent = Agent(
        backend, ToolRegistry(skills.values()), port=port, events=lambda k, p: events.append((k, p))
    )
    res = agent.say("put the banana on the box")
    assert res.outcome == "failed" and res.attempts == 3
    assert "3 attempts" in res.messages[-1] and "banana" in res.messages[-1]
    assert backend.feedback[0] == [] and "'banana' is not a detected object" in backend.feedback[1][0]
    assert [p["valid"] for k, p in events if k == "ToolCallMade"] == [False, False, False]
    assert port.verbs() == ["capture"]


def test_second_attempt_fixes_the_call(skills):
    port = MemoryPort(BOX_TWO_CANS)
    backend = ScriptedBackend(
        [
            [("SkillGraspAndPlace", '{"object_to_grasp": "cracker_box"')],
            [
                (
                    "SkillGraspAndPlace",
                    {"object_to_grasp": "cracker_box", "object_to_place": "potted_meat_can"},
                )
            ],
        ]
    )
    res = Agent(backend, ToolRegistry(skills.values()), port=port).say("box on the spam")
    assert res.attempts == 2 and res.outcome == "motion"
    assert "not valid JSON" in res.rejected[0]
    assert port.verbs()[-1] == "execute"


def test_a_skill_question_is_answered_in_the_next_turn(planner, skills):
    port = MemoryPort(make_scene("cracker_box", "master_chef_can", "bowl"))
    agent = offline_agent(planner, skills, port)
    first = agent.say("move the box to the bowl")
    assert first.outcome == "clarification"
    assert "grasp and place" in first.messages[0] and "grasp and pour" in first.messages[0]
    second = agent.say("pour it")
    assert [(c.name, c.arguments) for c in second.tool_calls] == [
        ("SkillGraspAndPour", {"object_to_grasp": "cracker_box", "target_container": "bowl"})
    ]
    assert port.verbs().count("execute") == 1
