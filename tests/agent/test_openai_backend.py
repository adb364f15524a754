"""The OpenAI-compatible backend against a STAND-IN server (real HTTP on 127.0.0.1, scripted answers).

The stand-in replays the response shapes real servers send; see ``standin_server.py``.
"""

from __future__ import annotations

import json
import time

import pytest

from services.agent.agent import Agent
from services.agent.backends import OpenAIBackend
from services.agent.openai_client import BackendError, ChatClient, ClientConfig, parse_content_tool_calls
from services.agent.tools import ToolRegistry

from .conftest import make_scene
from .standin_server import Scripted, content_answer, hermes, tool_calls_answer

SCENE = make_scene("cracker_box", "master_chef_can", "potted_meat_can")
GOOD = {"object_to_grasp": "cracker_box", "target_container": "master_chef_can"}


def make_agent(server, skills, **cfg):  # type: ignore[no-untyped-def]
    config = ClientConfig(
        base_url=server.base_url,
        model="standin-vlm",
        api_key="sk-test",
        timeout_s=cfg.pop("timeout", 5.0),
        retries=cfg.pop("retries", 2),
        backoff_s=0.01,
    )
    return Agent(OpenAIBackend(config), ToolRegistry(skills.values()))


def test_tool_calls_field_is_read_and_the_request_carries_tools_scene_and_image(standin, skills):
    standin.script = [tool_calls_answer(("SkillGraspAndPour", GOOD))]
    res = make_agent(standin, skills).say(
        "pour the crackers into the coffee", scene=SCENE, image=b"\x89PNG fake"
    )
    assert [c.name for c in res.tool_calls] == ["SkillGraspAndPour"] and res.attempts == 1
    body = standin.requests[0]
    assert body["model"] == "standin-vlm"
    assert {t["function"]["name"] for t in body["tools"]} >= {
        "SkillGraspAndPour",
        "CombineSkills",
        "TellUserAMessage",
    }
    assert body["messages"][0]["role"] == "system" and "tool call" in body["messages"][0]["content"]
    user = body["messages"][1]["content"]
    assert "master_chef_can" in user[0]["text"]
    assert user[1]["image_url"]["url"].startswith("data:image/png;base64,")
    assert standin.headers[0]["Authorization"] == "Bearer sk-test"


def test_hermes_style_tool_call_in_content_is_read(standin, skills):
    standin.script = [content_answer("I will pour now.\n" + hermes("SkillGraspAndPour", GOOD))]
    res = make_agent(standin, skills).say("pour it", scene=SCENE)
    assert [(c.name, c.arguments) for c in res.tool_calls] == [("SkillGraspAndPour", GOOD)]


def test_malformed_arguments_are_retried_with_the_validation_error(standin, skills):
    standin.script = [
        tool_calls_answer(("SkillGraspAndPour", '{"object_to_grasp": "cracker_box", "target_conta')),
        tool_calls_answer(
            ("SkillGraspAndPour", {"object_to_grasp": "cracker_box", "target_container": "can"})
        ),
        tool_calls_answer(("SkillGraspAndPour", GOOD)),
    ]
    res = make_agent(standin, skills).say("pour the crackers into the can", scene=SCENE)
    assert res.attempts == 3 and res.outcome == "motion"
    assert len(standin.requests) == 3
    # the second request carries the first answer and the reason it was rejected, as a tool message
    second = standin.requests[1]["messages"]
    assert (
        second[-2]["role"] == "assistant" and second[-2]["tool_calls"][0]["id"] == "call_0_SkillGraspAndPour"
    )
    assert second[-1]["role"] == "tool" and "not valid JSON" in second[-1]["content"]
    assert second[-1]["tool_call_id"] == "call_0_SkillGraspAndPour"
    third = standin.requests[2]["messages"]
    assert "could mean master_chef_can or potted_meat_can" in third[-1]["content"]


def test_three_invalid_answers_are_reported_to_the_person(standin, skills):
    bad = tool_calls_answer(
        ("SkillGraspAndPour", {"object_to_grasp": "mug", "target_container": "master_chef_can"})
    )
    standin.script = [bad, bad, bad, bad]
    res = make_agent(standin, skills).say("pour the mug", scene=SCENE)
    assert res.outcome == "failed" and res.attempts == 3 and len(standin.requests) == 3
    assert res.tool_calls == []
    assert "3 attempts" in res.messages[0] and "'mug' is not a detected object" in res.messages[0]


def test_plain_text_without_a_tool_call_is_sent_back(standin, skills):
    standin.script = [
        content_answer("Sure, I can pour that!"),
        content_answer(hermes("TellUserAMessage", {"message": "Which container?"})),
    ]
    res = make_agent(standin, skills).say("pour", scene=SCENE)
    assert res.messages == ["Which container?"] and res.attempts == 2
    assert "no tool call" in standin.requests[1]["messages"][-1]["content"]


def test_5xx_is_retried_then_succeeds(standin, skills):
    standin.script = [
        Scripted(503, {"error": {"message": "model loading"}}),
        Scripted(502, "bad gateway"),
        tool_calls_answer(("SkillGraspAndPour", GOOD)),
    ]
    res = make_agent(standin, skills, retries=2).say("pour", scene=SCENE)
    assert res.outcome == "motion" and len(standin.requests) == 3


def test_persistent_5xx_gives_a_clear_message(standin, skills):
    standin.script = [Scripted(500, {"error": {"message": "CUDA out of memory"}})] * 3
    res = make_agent(standin, skills, retries=2).say("pour", scene=SCENE)
    assert res.outcome == "failed"
    assert "server error 500" in res.messages[0] and "CUDA out of memory" in res.messages[0]
    assert "3 tries" in res.messages[0]


def test_4xx_is_not_retried(standin, skills):
    standin.script = [
        Scripted(401, {"error": {"message": "invalid api key"}}),
        tool_calls_answer(("StopRobot", {})),
    ]
    res = make_agent(standin, skills).say("pour", scene=SCENE)
    assert len(standin.requests) == 1 and "401" in res.messages[0] and "invalid api key" in res.messages[0]


def test_a_slow_server_times_out_and_is_retried(standin, skills):
    standin.script = [
        Scripted(body=tool_calls_answer(("StopRobot", {})).body, delay_s=1.5),
        tool_calls_answer(("StopRobot", {})),
    ]
    t0 = time.monotonic()
    # not "stop": that never reaches the server (tests/agent/test_control.py)
    res = make_agent(standin, skills, timeout=0.4, retries=1).say("do it now", scene=SCENE)
    assert [c.name for c in res.tool_calls] == ["StopRobot"]
    assert time.monotonic() - t0 < 1.4  # it did not wait for the slow answer


def test_a_dead_server_is_a_clear_error():
    client = ChatClient(
        ClientConfig(base_url="http://127.0.0.1:9/v1", timeout_s=0.5, retries=1, backoff_s=0.01)
    )
    with pytest.raises(BackendError, match=r"cannot reach http://127.0.0.1:9/v1.*2 tries"):
        client.chat([{"role": "user", "content": "hi"}])


def test_not_a_chat_completion_is_a_clear_error(standin):
    standin.script = [Scripted(200, {"hello": "world"}), Scripted(200, "<html>nginx</html>")]
    client = ChatClient(ClientConfig(base_url=standin.base_url, retries=0))
    with pytest.raises(BackendError, match="not a chat completion"):
        client.chat([{"role": "user", "content": "hi"}])
    with pytest.raises(BackendError, match="not JSON"):
        client.chat([{"role": "user", "content": "hi"}])


def test_content_parsing_variants():
    assert parse_content_tool_calls(hermes("StopRobot", {}))[0].name == "StopRobot"
    two = parse_content_tool_calls(hermes("TellUserAMessage", {"message": "a"}) + hermes("StopRobot", {}))
    assert [c.name for c in two] == ["TellUserAMessage", "StopRobot"]
    bare = parse_content_tool_calls('```json\n{"name": "StopRobot", "arguments": {}}\n```')
    assert bare[0].name == "StopRobot" and bare[0].arguments == {}
    broken = parse_content_tool_calls('<tool_call>{"name": "StopRobot", "arguments": {</tool_call>')
    assert broken[0].name == "StopRobot" and isinstance(broken[0].arguments, str)
    assert parse_content_tool_calls("just text") == []


def test_history_keeps_the_conversation_across_turns(standin, skills):
    standin.script = [
        tool_calls_answer(("TellUserAMessage", {"message": "Hello!"})),
        tool_calls_answer(("SkillGraspAndPour", GOOD)),
    ]
    agent = make_agent(standin, skills)
    agent.say("hi", scene=SCENE)
    agent.say("now pour the crackers into the coffee", scene=SCENE)
    msgs = standin.requests[1]["messages"]
    roles = [m["role"] for m in msgs]
    assert roles == ["system", "user", "assistant", "tool", "user"]
    assert json.loads(msgs[2]["tool_calls"][0]["function"]["arguments"]) == {"message": "Hello!"}


def test_history_window_starts_at_a_user_turn(standin, skills):
    config = ClientConfig(base_url=standin.base_url, retries=0)
    backend = OpenAIBackend(config, max_history=5)
    agent = Agent(backend, ToolRegistry(skills.values()))
    for i in range(4):
        standin.script.append(tool_calls_answer(("TellUserAMessage", {"message": f"answer {i}"})))
        agent.say(f"question {i}", scene=SCENE)
    for body in standin.requests:
        msgs = body["messages"]
        assert msgs[0]["role"] == "system" and msgs[1]["role"] == "user"  # never an orphaned tool result
    last = standin.requests[-1]["messages"]
    assert "question 3" in last[-1]["content"] and len(last) <= 6  # system + at most the window
    assert not any("question 0" in str(m.get("content")) for m in last)


NOT_IMPLEMENTED_HTML = (
    "<!DOCTYPE html><html><head><title>501 Not Implemented</title>"
    "<style>body { color: red; }</style></head>"
    "<body><h1>Not Implemented</h1><p>tools are not supported by this server &amp; model</p></body></html>"
)


def test_501_is_not_retried_and_its_html_page_is_quoted_as_text(standin, skills):
    standin.script = [
        Scripted(501, NOT_IMPLEMENTED_HTML, content_type="text/html"),
        tool_calls_answer(("StopRobot", {})),
    ]
    res = make_agent(standin, skills).say("pour the crackers into the coffee can", scene=SCENE)
    assert len(standin.requests) == 1 and res.outcome == "failed" and res.attempts == 1
    msg = res.messages[0]
    assert "501" in msg and "tools are not supported by this server & model" in msg
    assert "<" not in msg and "color: red" not in msg  # no markup, no style sheet


@pytest.mark.parametrize(
    ("status", "body", "said"),
    [
        (400, {"error": {"code": 400, "message": "tools param requires --jinja flag", "type": "x"}}, None),
        (404, {"error": {"message": "model 'standin-vlm' not found"}}, None),
        (422, {"detail": "messages.1.content: field required"}, None),
        (429, {"error": "rate limit: 3 requests per minute"}, None),
        (404, "<html><body><h1>404</h1> <b>no route</b> /v1/chat/completions</body></html>", "no route"),
    ],
)
def test_a_4xx_is_answered_once_with_the_servers_own_message(standin, skills, status, body, said):
    standin.script = [Scripted(status, body), tool_calls_answer(("StopRobot", {}))]
    res = make_agent(standin, skills).say("pour", scene=SCENE)
    assert len(standin.requests) == 1, "a 4xx is not transient: it must not be retried"
    expected = said or (
        body.get("detail") or (body["error"] if isinstance(body["error"], str) else body["error"]["message"])
    )
    assert str(status) in res.messages[0] and expected in res.messages[0]
    assert "{" not in res.messages[0] and "<" not in res.messages[0]


def test_a_502_page_is_retried_and_quoted_without_html(standin, skills):
    page = "<html><head><title>502 Bad Gateway</title></head><body><center>nginx</center></body></html>"
    standin.script = [Scripted(502, page, content_type="text/html")] * 2
    res = make_agent(standin, skills, retries=1).say("pour", scene=SCENE)
    assert len(standin.requests) == 2  # transient: tried again
    assert "502 Bad Gateway nginx" in res.messages[0] and "<" not in res.messages[0]
