"""Requests to stop the robot, recognised before any backend is asked.

Stopping is not a model's decision: a small model may answer "stop!" with a skill call (one
did: ``SkillInsertRing(measurement_unit="Cracker_box")``), a server may be slow or down, and
perception may fail. :func:`is_stop_request` therefore decides, with no model and no scene,
whether a request's whole intent is to stop; :class:`~.agent.Agent` then calls ``StopRobot``
at once under every backend.

The classifier is conservative in one direction only: it says yes when every word of the
request is a stop word, an address, a filler or an object of the stop ("stop the robot",
"halt!", "emergency stop", "freeze, robot", "please stop now", "stop moving"), and no as soon
as the request negates ("don't stop pouring") or says anything else ("stop pouring when the mug
is full", "put the ring on the stop"). Those go to the backend as any request does; the offline
planner still reads a leading "stop" as StopRobot there.
"""

from __future__ import annotations

import re

#: Words whose intent is "stop the robot now".
STOP_VERBS = frozenset({"stop", "halt", "freeze", "abort", "estop"})
#: Words that make a stop an emergency stop ("e-stop", "emergency stop"); alone they count too.
EMERGENCY = frozenset({"emergency", "e"})
#: Negations: "don't stop", "do not stop", "never stop", "no need to stop" -> not a stop.
NEGATIONS = frozenset(
    {"dont", "not", "never", "doesnt", "wont", "cant", "cannot", "shouldnt", "without", "need", "until"}
)
#: Words that may stand around a stop word without changing its intent: addresses, politeness,
#: urgency, and what is stopped ("the robot", "all motion", "what you are doing").
ALLOWED = frozenset(
    """
    please pls now right away immediately at once quick quickly asap fast instantly
    hey hi oi robot robots arm sara you your yourself it that this everything all the a
    motion motions movement movements moving move moves action actions operation operations
    ok okay no oh god whoa woah wait hold just i said say stop stops stopped stopping
    what are is doing youre again
    """.split()
)

_WORD = re.compile(r"[a-z]+")


def _words(text: str) -> list[str]:
    """Lower-case words; apostrophes dropped so "don't" is one word ("dont")."""
    lowered = text.lower().replace("\u2019", "'").replace("'", "")
    return _WORD.findall(lowered)


def is_stop_request(text: str) -> bool:
    """Whether the request's whole intent is to stop the robot (see the module docstring).

    A stop word followed by one "-ing" word ("stop moving", "stop pouring") is still a stop:
    the person wants the motion to end. Anything else beside the allowed words is not.
    """
    toks = _words(text)
    if not toks or len(toks) > 12:
        return False
    if any(t in NEGATIONS for t in toks) or "do" in toks:  # "do not stop", "don't stop"
        return False
    trigger = any(t in STOP_VERBS for t in toks) or (
        "emergency" in toks and all(t in ALLOWED | EMERGENCY for t in toks)
    )
    if not trigger:
        return False
    for i, t in enumerate(toks):
        if t in STOP_VERBS or t in EMERGENCY or t in ALLOWED:
            continue
        if t.endswith("ing") and i > 0 and toks[i - 1] in STOP_VERBS | {"stop"}:
            continue  # "stop pouring": end the motion that is going on
        return False
    return True


#: Greetings, thanks and politeness: a request made only of these asks for no motion.
SMALL_TALK = frozenset(
    """
    hello hi hey hiya howdy greetings morning afternoon evening good day yo hallo
    thanks thank you cheers bye goodbye see later ok okay nice great cool
    there robot sara arm how are doing is it going whats up sup
    """.split()
)


def is_small_talk(text: str) -> bool:
    """Whether the request is only a greeting, thanks or goodbye ("hello!", "good morning,
    robot", "thanks"): then no call may move the robot, whatever a model answers."""
    toks = _words(text)
    return bool(toks) and len(toks) <= 8 and all(t in SMALL_TALK for t in toks)
