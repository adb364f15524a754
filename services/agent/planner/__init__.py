"""The embedded offline planner: plain language -> tool calls, with no model server.

It reads a request the way the thesis' VLM was asked to (appendix A), with small parts that
can be checked one by one:

1. words: fillers dropped, typos repaired against the words that matter (:mod:`services.agent.text`);
2. intent: greetings and questions are answered with TellUserAMessage and never move the
   robot; "stop" / "start" map to StopRobot / StartRobot;
3. skill: every skill is scored by how much of the request's action words its own schema
   covers (concepts weighted by how rare they are among the skills) plus the cosine
   similarity of MiniLM sentence embeddings of the request and the schema's texts, and by
   whether its object roles can be filled; two skills within a margin -> a question;
4. roles: "put X on Y", "pour X into Y", "fill Y with X", "I want X on Y" split the request
   into the moved object and the target; fields are filled in that order and by what their
   descriptions say (a "container" field prefers a detected container);
5. grounding: names, synonyms and attributes of detected objects (:mod:`services.agent.grounding`); two
   fitting objects -> a question, an object that was not detected -> a clear message;
6. combination: an explicit "combine A and B using ..." request, or a request whose actions
   no single skill covers but frames of two skills do (e.g. "pick up the ring and do a quality
   check", or a skill that assumes the robot already holds the object the person mentions),
   gives CombineSkills.

One module per step: :mod:`.intent` (2), :mod:`.ranking` (3), :mod:`.roles` (4),
:mod:`.dialog` (questions, and answers to them), :mod:`.combination` (6); :mod:`.plans`
holds what a plan is and :mod:`.core` the :class:`OfflinePlanner` that runs the steps in
order. Import from ``services.agent.planner``.
"""

from __future__ import annotations

from .core import OfflinePlanner
from .plans import Outcome, Pending, Plan
from .ranking import SkillProfile, skill_profile
from .roles import Assignment, FieldRole, field_roles

__all__ = [
    "Assignment",
    "FieldRole",
    "OfflinePlanner",
    "Outcome",
    "Pending",
    "Plan",
    "SkillProfile",
    "field_roles",
    "skill_profile",
]
