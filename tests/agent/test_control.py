"""Stop is not a model's decision: a request to stop calls StopRobot before any backend is asked.

Under the offline backend the planner is never consulted; under the OpenAI-compatible one a
STAND-IN model server (a real HTTP server on 127.0.0.1 that counts requests, ``standin_server``)
receives none. The classifier is tested on its own for what it must and must not take as a stop.
"""

from __future__ import annotations

import pytest

from services.agent.agent import Agent
from services.agent.backends import OfflineBackend, OpenAIBackend, Proposal, TurnContext
from services.agent.control import is_small_talk, is_stop_request
from services.agent.openai_client import ClientConfig
from services.agent.tools import ToolRegistry

from .conftest import make_scene
from .standin_server import tool_calls_answer
from .test_agent import MemoryPort

SCENE = make_scene("cracker_box", "master_chef_can", "bearing_ring")

STOPS = [
    "stop",
    "Stop!",
    "STOP THE ROBOT!",
    "stop the robot",
    "halt",
    "Halt!!",
    "emergency stop",
    "Emergency!",
    "e-stop",
    "freeze",
    "freeze, robot!",
    "abort",
    "please stop now",
    "stop right now",
    "stop immediately",
    "robot, stop!",
    "hey, stop it",
    "no no no, stop!",
    "stop moving",
    "stop pouring",
    "stop all motion",
    "stop everything",
    "whoa, what are you doing, stop",
    "stop, stop, stop!",
]
NOT_STOPS = [
    "don't stop pouring",
    "do not stop",
    "never stop",
    "no need to stop",
    "stop pouring when the mug is full",
    "put the ring on the stop",
    "pour the crackers into the can and stop",  # asks for a pour first: the backend decides
    "what does stop do?",
    "start",
    "hello",
    "place the cracker box on the coffee can",
    "stop the robot and then put the box on the can",
    "",
    "the bus stop is closed",
]


def test_the_classifier_takes_every_stop_and_nothing_else() -> None:
    missed = [t for t in STOPS if not is_stop_request(t)]
    wrong = [t for t in NOT_STOPS if is_stop_request(t)]
    assert missed == [] and wrong == [], (missed, wrong)


class CountingOffline(OfflineBackend):
    """The offline backend, counting how often it was asked (it must not be, for a stop)."""

    def __init__(self, planner) -> None:  # type: ignore[no-untyped-def]
        super().__init__(planner)
        self.asked = 0

    def propose(self, ctx: TurnContext) -> Proposal:
        self.asked += 1
        return super().propose(ctx)


@pytest.mark.parametrize("text", ["stop", "STOP THE ROBOT!", "halt", "emergency stop", "freeze"])
def test_offline_backend_is_not_asked_and_the_robot_stops(planner, skills, text) -> None:  # type: ignore[no-untyped-def]
    port = MemoryPort(SCENE)
    backend = CountingOffline(planner)
    res = Agent(backend, ToolRegistry(skills.values()), port=port).say(text)
    assert backend.asked == 0 and res.attempts == 0
    assert [c.name for c in res.tool_calls] == ["StopRobot"] and res.outcome == "control"
    assert port.verbs() == ["stop"]  # no scene capture either: nothing delays the stop


def test_a_stop_cancels_the_offline_planners_open_question(planner, skills) -> None:  # type: ignore[no-untyped-def]
    two_cans = make_scene("cracker_box", "master_chef_can", "master_chef_can_2")
    agent = Agent(OfflineBackend(planner), ToolRegistry(skills.values()))
    asked = agent.say("put the crackers on the can", scene=two_cans)
    assert asked.outcome == "clarification" and agent.backend.pending is not None  # type: ignore[attr-defined]
    agent.say("stop!", scene=two_cans)
    assert agent.backend.pending is None  # type: ignore[attr-defined]


def _openai_agent(standin, skills, port=None) -> Agent:  # type: ignore[no-untyped-def]
    config = ClientConfig(base_url=standin.base_url, model="standin", timeout_s=5.0, retries=0)
    return Agent(OpenAIBackend(config), ToolRegistry(skills.values()), port=port)


@pytest.mark.parametrize("text", ["stop", "Stop the robot!", "halt", "emergency stop", "freeze!"])
def test_openai_backend_sends_no_request_for_a_stop(standin, skills, text) -> None:  # type: ignore[no-untyped-def]
    # what a small model did answer to "stop!": the stand-in would send it if it were asked
    standin.script = [tool_calls_answer(("SkillInsertRing", {"measurement_unit": "cracker_box"}))]
    port = MemoryPort(SCENE)
    res = _openai_agent(standin, skills, port).say(text)
    assert len(standin.requests) == 0
    assert [c.name for c in res.tool_calls] == ["StopRobot"] and port.verbs() == ["stop"]


def test_the_models_history_shows_the_stop_on_the_next_turn(standin, skills) -> None:  # type: ignore[no-untyped-def]
    standin.script = [tool_calls_answer(("TellUserAMessage", {"message": "I stopped."}))]
    agent = _openai_agent(standin, skills)
    agent.say("stop!", scene=SCENE)
    agent.say("why did you stop?", scene=SCENE)
    assert len(standin.requests) == 1
    msgs = standin.requests[0]["messages"]
    roles = [m["role"] for m in msgs]
    assert roles[:5] == ["system", "user", "assistant", "tool", "user"]
    assert msgs[1]["content"] == "stop!"
    assert msgs[2]["tool_calls"][0]["function"]["name"] == "StopRobot"
    assert msgs[3]["tool_call_id"] == msgs[2]["tool_calls"][0]["id"]


def test_a_greeting_never_moves_the_robot_whatever_the_model_answers(standin, skills) -> None:  # type: ignore[no-untyped-def]
    motion = ("SkillGraspAndPlace", {"object_to_grasp": "cracker_box", "object_to_place": "master_chef_can"})
    standin.script = [
        tool_calls_answer(motion),
        tool_calls_answer(motion),
        tool_calls_answer(("TellUserAMessage", {"message": "Hello!"})),
    ]
    port = MemoryPort(SCENE)
    res = _openai_agent(standin, skills, port).say("Hello there, robot!")
    assert len(standin.requests) == 3 and res.attempts == 3 and res.messages == ["Hello!"]
    assert "only greeted" in res.rejected[0] and port.verbs() == ["capture"]
    assert is_small_talk("good morning!") and not is_small_talk("hello, put the box on the can")
