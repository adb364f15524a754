"""The texts the agent sends to a language model (thesis appendix A and B.2, in the project's words)."""

from __future__ import annotations

from collections.abc import Sequence

from shared.messages import SceneObject

SYSTEM_PROMPT = """\
You are the voice of a robot arm on a work table. Speak as the robot, in the first person.
You act only through tool calls: every answer of yours is one or more tool calls, never plain text.

What the robot can do is offered as tools whose names start with "Skill". Each skill tool says what
the motion does and which objects it needs, one argument per object role. With every request you
also get the list of objects the camera detected, by name.

Rules:
- Use only object names from the detected list, spelled exactly as listed. If the person talks about
  an object that is not in the list, do not call a skill with it: tell them with TellUserAMessage
  that you cannot see it.
- If a description fits more than one detected object (for example "the can" with two cans on the
  table) or more than one skill fits about equally, ask which one is meant with TellUserAMessage
  instead of guessing.
- Move the robot only when the person clearly asks for an action. For a greeting, a thank-you or a
  question such as "what can you do?" or "what do you see?", answer with TellUserAMessage and call
  no skill.
- If no single skill does the whole job but frames of two skills would (for example "pick the part
  up" from one skill and "insert it into the tester" from another), call CombineSkills with the
  skills and fields in the order the objects are used, then call the new skill.
- If the person asks you to combine skills, call CombineSkills with the skills and fields they
  name. Call the new skill afterwards only if they also ask for the task ("... and check the
  ring"); otherwise tell them the new skill is ready.
- If nothing fits, call NoToolsAvailable and say what you can do instead; ask what the person
  means when the request is vague.
- Keep messages short and say what you are about to do or why you cannot.
"""


def scene_text(scene: Sequence[SceneObject]) -> str:
    if not scene:
        return "Detected objects: none."
    parts = [f"{o.name} ({o.object_class}, confidence {o.confidence:.2f})" for o in scene]
    return "Detected objects: " + ", ".join(parts) + "."


def retry_text(error: str, attempt: int, max_attempts: int) -> str:
    return (
        f"That tool call was rejected: {error}. Fix it and call a tool again "
        f"(attempt {attempt + 1} of {max_attempts})."
    )


EXAMPLE_SCHEMAS = """\
Example 1:
action_name: SkillGraspAndPour
explanation: >
  The robot grasps an object from the side, brings it above a container and tilts it so that its
  contents pour into the container, then turns it upright again.
possible_fields:
  object_to_grasp:
    type: str
    description: The detected object whose contents are poured; it is grasped from the side.
  target_container:
    type: str
    description: The detected container the contents are poured into.
object_order:
  - self.object_to_grasp
  - self.target_container

Example 2:
action_name: SkillGraspAndPlace
explanation: >
  The robot takes hold of an object from above, lifts it, carries it over another object and sets
  it down on top of that object, then opens the gripper and retreats.
possible_fields:
  object_to_grasp:
    type: str
    description: The detected object the robot picks up from above.
  object_to_place:
    type: str
    description: The detected object where the grasped object is put down on top.
object_order:
  - self.object_to_grasp
  - self.object_to_place
"""

SCHEMA_RULES = """\
The YAML must have exactly these keys:
- action_name: CamelCase, starting with "Skill" (for example SkillStackObjects).
- explanation: what the robot does when the skill runs, step by step, and what each object is for.
- possible_fields: one entry per object the skill uses; the key is a meaningful snake_case name,
  the value has type: str and a short description of the object's role.
- object_order: the fields as "self.<field>" in the order the robot deals with the objects; every
  field exactly once.
Answer with the YAML only: no code fences, no comments, no other text.
"""

SCHEMA_FROM_IMAGES = (
    "You write the schema (a YAML document) of a robot skill that a person has just demonstrated. "
    "The images show the demonstration from its start to its end. Work out which objects the robot "
    "handles, in which order, and what happens to them.\n\n" + SCHEMA_RULES + "\n" + EXAMPLE_SCHEMAS
)

SCHEMA_FROM_COMBINATION = (
    "You write the schema (a YAML document) of a new robot skill made by combining frames of existing "
    "skills. You get the schemas of the source skills and, for each, the one field the new skill takes "
    "over, in the order the new skill uses them. The new skill's possible_fields are exactly those "
    "fields (keep their names unless two collide), its object_order lists them in the given order, its "
    "action_name names the combined motion, and its explanation describes the combined motion: what "
    "happens with each object, taken from the source skill that field comes from.\n\n"
    + SCHEMA_RULES
    + "\n"
    + EXAMPLE_SCHEMAS
)
