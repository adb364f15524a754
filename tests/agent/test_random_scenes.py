"""Many randomised scenes and wordings: the planner picks the right skill and objects, asks when
an object is ambiguous (a second instance), and refuses when an object is missing.

Scenes draw 2-5 catalogue objects, sometimes a second instance of one (``name_2``); requests
fill templates with everyday names. The expected outcome follows from the scene alone.
"""

from __future__ import annotations

import random

from .conftest import make_scene

NAMES = {
    "cracker_box": ["cracker box", "crackers", "cheez-it box", "red box"],
    "master_chef_can": ["coffee can", "coffee", "chef can"],
    "potted_meat_can": ["spam", "meat can", "potted meat"],
    "bowl": ["bowl", "dish"],
    "mug": ["mug", "cup"],
}
CONTAINERS = ["bowl", "mug", "master_chef_can"]
PLACE = [
    "put the {a} on the {b}",
    "place the {a} on top of the {b}",
    "stack the {a} onto the {b}",
    "I want the {a} on the {b}",
    "take the {a} and set it on the {b}",
    "um, could you put the {a} on the {b}?",
]
POUR = [
    "pour the {a} into the {b}",
    "empty the {a} into the {b}",
    "fill the {b} with the {a}",
    "could you pour some {a} in the {b} please",
]


def _case(rng: random.Random) -> tuple[str, list[str], str, tuple[str, dict[str, str]] | None]:
    pour = rng.random() < 0.4
    b = rng.choice(CONTAINERS) if pour else rng.choice(list(NAMES))
    a = rng.choice([n for n in NAMES if n != b])
    others = [n for n in NAMES if n not in (a, b)]
    scene = [a, b] + rng.sample(others, rng.randint(0, len(others)))
    roll = rng.random()
    if roll < 0.15:
        scene.remove(rng.choice([a, b]))  # the person names something the camera did not see
    elif roll < 0.35:
        scene.append(rng.choice([a, b]) + "_2")  # a second instance: ambiguous
    rng.shuffle(scene)
    template = rng.choice(POUR if pour else PLACE)
    text = template.format(a=rng.choice(NAMES[a]), b=rng.choice(NAMES[b]))
    if a not in scene or b not in scene:
        return text, scene, "message", None
    if f"{a}_2" in scene or f"{b}_2" in scene:
        return text, scene, "clarification", None
    if pour:
        return text, scene, "motion", ("SkillGraspAndPour", {"object_to_grasp": a, "target_container": b})
    return text, scene, "motion", ("SkillGraspAndPlace", {"object_to_grasp": a, "object_to_place": b})


def test_randomised_scenes_and_wordings(planner, skills):
    rng = random.Random(20261214)
    cases = [_case(rng) for _ in range(150)]
    wrong = []
    moved_wrongly = 0
    for text, names, outcome, call in cases:
        plan = planner.plan(text, skills, make_scene(*names))
        got = [(c.name, c.arguments) for c in plan.calls]
        ok = plan.outcome == outcome and (call is None or got == [call])
        if not ok:
            wrong.append((text, names, outcome, plan.outcome, got))
        if outcome != "motion" and any(n.startswith("Skill") for n, _ in got):
            moved_wrongly += 1
    kinds = {k: sum(1 for c in cases if c[2] == k) for k in ("motion", "clarification", "message")}
    assert min(kinds.values()) >= 20, kinds  # every kind is well represented
    assert moved_wrongly == 0, wrong  # never a motion where the person must be asked or told
    print(f"{len(cases) - len(wrong)}/{len(cases)} right; kinds {kinds}")
    assert len(wrong) <= 3, wrong  # >= 98 % of 150 right
