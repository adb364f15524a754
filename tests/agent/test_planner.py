"""The offline planner against the thesis' prompts (Tables 5.1, 5.2) and their variations.

Each test states the detected objects and the outcome a person would want; counts of
correct outcomes over whole prompt families are asserted, not single lucky cases.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from services.agent.library import load_library
from services.agent.planner import OfflinePlanner

from .conftest import make_scene

BOX_COFFEE = make_scene("cracker_box", "master_chef_can")
BOX_TWO_CANS = make_scene("cracker_box", "master_chef_can", "potted_meat_can")
RING = make_scene("bearing_ring", "ring_measurement_unit")
KITCHEN = make_scene("cracker_box", "master_chef_can", "potted_meat_can", "bowl", "mug")

PLACE = ("SkillGraspAndPlace", {"object_to_grasp": "cracker_box", "object_to_place": "master_chef_can"})
POUR = ("SkillGraspAndPour", {"object_to_grasp": "cracker_box", "target_container": "master_chef_can"})
RING_COMBO = {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}


def calls(plan):  # type: ignore[no-untyped-def]
    return [(c.name, c.arguments) for c in plan.calls]


# Table 5.1 ----------------------------------------------------------------------------------------

TERSE = load_library(Path(__file__).parent / "skills_terse", strict=True)


@pytest.fixture(params=["worded", "terse"])
def any_skills(request, skills):  # type: ignore[no-untyped-def]
    """The thesis skills with two different wordings of their schemas."""
    return skills if request.param == "worded" else TERSE


@pytest.mark.parametrize(
    ("prompt", "scene", "expected"),
    [
        ("Grasp and place the box on the can", BOX_COFFEE, PLACE),
        ("Pour the crackers into the can", BOX_TWO_CANS, POUR),
        ("I want cracker on the coffee", BOX_COFFEE, PLACE),
        ("I want some cracker in the can", BOX_TWO_CANS, POUR),
    ],
)
def test_table_5_1_task_prompts_choose_the_desired_skill_and_objects(
    planner, skills, prompt, scene, expected
):
    plan = planner.plan(prompt, skills, scene)
    assert plan.outcome == "motion"
    assert calls(plan) == [expected]


@pytest.mark.parametrize("prompt", ["Prepare breakfast", "Organize the workspace"])
def test_table_5_1_goal_prompts_get_no_skill_and_a_question(planner, any_skills, prompt):
    plan = planner.plan(prompt, any_skills, BOX_TWO_CANS)
    assert plan.outcome == "no_skill"
    assert [c.name for c in plan.calls] == ["NoToolsAvailable"]
    assert "?" in plan.calls[0].arguments["why_cannot_do_anything"]  # it asks what is meant


# Table 5.2 ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "prompt",
    [
        "Combine the SkillGraspAndPlace and SkillInsertRing, using the 'object to grasp' and the "
        "'measurement unit'.",
        "Pick up the ring and do a quality check. If no matching skill exists combine fitting ones.",
        "Measure the ring",
    ],
)
def test_table_5_2_prompts_combine_grasp_with_ring_insertion(planner, any_skills, prompt):
    plan = planner.plan(prompt, any_skills, RING)
    assert plan.outcome == "combination"
    assert calls(plan) == [("CombineSkills", {"combination_dict": RING_COMBO})]
    assert list(plan.calls[0].arguments["combination_dict"]) == list(RING_COMBO)  # frame order


def test_combination_with_the_frames_named_in_reverse_order_keeps_the_persons_order(planner, skills):
    plan = planner.plan(
        "combine SkillInsertRing and SkillGraspAndPlace using the measurement unit and then "
        "the object to grasp",
        skills,
        RING,
    )
    assert list(plan.calls[0].arguments["combination_dict"].items()) == [
        ("SkillInsertRing", "self.measurement_unit"),
        ("SkillGraspAndPlace", "self.object_to_grasp"),
    ]


def test_side_grasp_then_place_combines_pour_grasp_with_place_target(planner, skills):
    plan = planner.plan("Grasp the box from the side and then place it on the bowl", skills, KITCHEN)
    assert calls(plan) == [
        (
            "CombineSkills",
            {
                "combination_dict": {
                    "SkillGraspAndPour": "self.object_to_grasp",
                    "SkillGraspAndPlace": "self.object_to_place",
                }
            },
        )
    ]


def test_an_unknown_skill_name_in_a_combination_request_is_questioned(planner, skills):
    plan = planner.plan("Combine the SkillStackObjects and SkillInsertRing", skills, RING)
    assert plan.outcome == "clarification"
    assert "SkillStackObjects" in plan.calls[0].arguments["message"]


# robustness to wording (thesis 5.3.2) -------------------------------------------------------------

PLACE_VARIANTS = [
    "Put the box on the can",
    "Place the box on top of the can",
    "Stack the box on the can",
    "put the cracker box onto the coffee can",
    "Could you put the crackers on the coffee?",
    "can you set the cheez-it box on the can please",
    "I'd like the box on top of the coffee can",
    "take the box and put it on the can",
    "uh, like, could you plase put the crakers onto the coffe can",
    "um put the bx on teh can",
    "Grasp adn place the box on the can",
    "hey robot, um, the box on the can please",
    "PUT THE BOX ON THE CAN!",
    "So basically just kinda put the red box on the blue can, okay?",
]

POUR_VARIANTS = [
    "Pour the crackers into the coffee can",
    "pour the box into the can",
    "Empty the cracker box into the coffee can",
    "fill the coffee can with the crackers",
    "tip the crackers into the can",
    "pur the crackers into the can",
    "pour teh crakers in the coffe can please",
    "uhm could you maybe pour some crackers into the big can",
]


def test_place_paraphrases_misspellings_and_fillers(planner, any_skills):
    got = [calls(planner.plan(p, any_skills, BOX_COFFEE)) for p in PLACE_VARIANTS]
    wrong = [(p, g) for p, g in zip(PLACE_VARIANTS, got, strict=True) if g != [PLACE]]
    assert len(wrong) <= 1, wrong  # at least 13 of 14


def test_pour_paraphrases_misspellings_and_fillers(planner, any_skills):
    got = [calls(planner.plan(p, any_skills, BOX_TWO_CANS)) for p in POUR_VARIANTS]
    wrong = [(p, g) for p, g in zip(POUR_VARIANTS, got, strict=True) if g != [POUR]]
    assert len(wrong) <= 1, wrong


def test_object_roles_follow_the_wording_not_the_mention_order(planner, skills):
    plan = planner.plan("put the can on the box", skills, BOX_COFFEE)
    assert calls(plan) == [
        ("SkillGraspAndPlace", {"object_to_grasp": "master_chef_can", "object_to_place": "cracker_box"})
    ]
    plan = planner.plan("fill the bowl with the crackers", skills, KITCHEN)
    assert calls(plan) == [
        ("SkillGraspAndPour", {"object_to_grasp": "cracker_box", "target_container": "bowl"})
    ]


# ambiguity and missing objects ------------------------------------------------------------------


@pytest.mark.parametrize(
    "prompt", ["Put the box on the can", "I want cracker on the can", "stack the crackers on a can"]
)
def test_an_ambiguous_object_gets_a_question_not_a_guess(planner, skills, prompt):
    plan = planner.plan(prompt, skills, BOX_TWO_CANS)
    assert plan.outcome == "clarification"
    assert [c.name for c in plan.calls] == ["TellUserAMessage"]
    msg = plan.calls[0].arguments["message"]
    assert "master_chef_can" in msg and "potted_meat_can" in msg
    assert plan.pending is not None and set(plan.pending.candidates) == {"master_chef_can", "potted_meat_can"}


def test_two_instances_of_one_object_are_ambiguous_until_named(planner, skills):
    scene = make_scene("cracker_box", "master_chef_can", "master_chef_can_2")
    assert planner.plan("put the box on the coffee can", skills, scene).outcome == "clarification"
    plan = planner.plan("put the box on master_chef_can_2", skills, scene)
    assert calls(plan) == [
        ("SkillGraspAndPlace", {"object_to_grasp": "cracker_box", "object_to_place": "master_chef_can_2"})
    ]


def test_an_adjective_or_synonym_resolves_the_ambiguity(planner, skills):
    for prompt, target in [
        ("put the box on the small can", "potted_meat_can"),
        ("put the box on the big can", "master_chef_can"),
        ("put the box on the spam", "potted_meat_can"),
        ("put the box on the coffee", "master_chef_can"),
    ]:
        plan = planner.plan(prompt, skills, BOX_TWO_CANS)
        assert calls(plan) == [
            ("SkillGraspAndPlace", {"object_to_grasp": "cracker_box", "object_to_place": target})
        ], prompt


def test_the_answer_to_a_clarification_completes_the_plan(planner, skills):
    first = planner.plan("Put the box on the can", skills, BOX_TWO_CANS)
    answer = planner.plan("the spam one", skills, BOX_TWO_CANS, pending=first.pending)
    assert calls(answer) == [
        ("SkillGraspAndPlace", {"object_to_grasp": "cracker_box", "object_to_place": "potted_meat_can"})
    ]


def test_an_ambiguous_skill_gets_a_question(planner, skills):
    plan = planner.plan("do something with the box and the coffee can", skills, BOX_COFFEE)
    assert plan.outcome in ("clarification", "no_skill")
    assert not any(c.name.startswith("Skill") for c in plan.calls)


@pytest.mark.parametrize(
    ("prompt", "missing"),
    [
        ("Put the mug on the box", "mug"),
        ("pour the crackers into the bowl", "bowl"),
        ("put the box on the banana", "banana"),
    ],
)
def test_an_undetected_object_gives_a_clear_message_and_no_motion(planner, skills, prompt, missing):
    plan = planner.plan(prompt, skills, BOX_TWO_CANS)
    assert not any(c.name.startswith("Skill") for c in plan.calls)
    msg = plan.calls[0].arguments["message"]
    assert missing in msg and "cracker_box" in msg  # says what is missing and what it can see


# no motion for talk ------------------------------------------------------------------------------

TALK = [
    "hi",
    "Hello there!",
    "good morning robot",
    "what can you do?",
    "tell me about yourself",
    "who are you?",
    "what do you see?",
    "which objects are on the table?",
    "thanks!",
    "How does the pour skill work?",
    "What is SkillInsertRing?",
]


def test_greetings_and_questions_never_call_a_motion_tool(planner, skills):
    plans = [planner.plan(t, skills, BOX_TWO_CANS) for t in TALK]
    assert all(p.calls and p.calls[0].name == "TellUserAMessage" for p in plans), [
        (t, calls(p)) for t, p in zip(TALK, plans, strict=True)
    ]
    assert all(not c.name.startswith("Skill") and c.name != "CombineSkills" for p in plans for c in p.calls)
    seen = planner.plan("what do you see?", skills, BOX_TWO_CANS).calls[0].arguments["message"]
    assert all(n in seen for n in ("cracker_box", "master_chef_can", "potted_meat_can"))


def test_stop_and_start(planner, skills):
    assert calls(planner.plan("stop!", skills, BOX_COFFEE)) == [("StopRobot", {})]
    assert calls(planner.plan("STOP right now", skills, BOX_COFFEE)) == [("StopRobot", {})]
    assert calls(planner.plan("start the robot", skills, BOX_COFFEE)) == [("StartRobot", {})]


def test_no_skill_covers_a_request_for_a_motion_never_taught(planner, skills):
    for prompt in ["hand me the mug", "open the mug", "shake the box", "rotate the can by ninety degrees"]:
        plan = planner.plan(prompt, skills, KITCHEN)
        assert plan.outcome == "no_skill", (prompt, calls(plan))


def test_a_new_skill_is_understood_as_soon_as_its_schema_exists(planner, skills):
    from services.agent.schema_gen import schema_from_description

    handover = schema_from_description(
        "hand over",
        "The robot picks up an object and hands it over to the "
        "person, holding it out until the person takes it.",
        [("object_to_hand_over", "the object to give to the person")],
    )
    assert planner.plan("hand me the mug", skills, KITCHEN).outcome == "no_skill"
    plan = planner.plan("hand me the mug", {**skills, handover.action_name: handover}, KITCHEN)
    assert calls(plan) == [("SkillHandOver", {"object_to_hand_over": "mug"})]


def test_after_combination_the_combined_skill_is_used_directly(planner, skills):
    from services.agent.schema_gen import combine_schemas

    combined = combine_schemas(
        [
            (skills["SkillGraspAndPlace"], "self.object_to_grasp"),
            (skills["SkillInsertRing"], "self.measurement_unit"),
        ]
    )
    library = {**skills, combined.action_name: combined}
    plan = planner.plan("Measure the ring", library, RING)
    assert calls(plan) == [
        (
            combined.action_name,
            {"object_to_grasp": "bearing_ring", "measurement_unit": "ring_measurement_unit"},
        )
    ]


def test_ring_quality_check_alone_uses_the_insert_skill(planner, skills):
    plan = planner.plan("do the quality check now", skills, RING)
    assert calls(plan) == [("SkillInsertRing", {"measurement_unit": "ring_measurement_unit"})]


def test_no_skills_at_all(planner):
    plan = OfflinePlanner(embedder=planner.embedder).plan("put the box on the can", {}, BOX_COFFEE)
    assert plan.outcome == "no_skill"


def test_position_words_pick_among_equal_objects(planner, skills):
    from .conftest import scene_object

    scene = [
        scene_object("cracker_box", x=0.5, y=0.0),
        scene_object("master_chef_can", x=0.45, y=0.3),
        scene_object("master_chef_can_2", "master_chef_can", x=0.7, y=-0.3),
    ]
    for prompt, target in [
        ("put the box on the left can", "master_chef_can"),
        ("put the box on the coffee can on the right", "master_chef_can_2"),
        ("put the box on the nearest can", "master_chef_can"),
        ("put the box on the second coffee can", "master_chef_can_2"),
    ]:
        plan = planner.plan(prompt, skills, scene)
        assert calls(plan) == [
            ("SkillGraspAndPlace", {"object_to_grasp": "cracker_box", "object_to_place": target})
        ], prompt
    # ordinals do not pick between different objects: still a question
    two_kinds = make_scene("cracker_box", "master_chef_can", "potted_meat_can")
    assert planner.plan("put the box on the second can", skills, two_kinds).outcome == "clarification"


@pytest.mark.parametrize(
    "text",
    [
        "",
        "   ",
        "?!...",
        "🤖🤖",
        "asdf qwer zxcv " * 200,
        "Stell die Schachtel auf die Dose",
        "put put put on on on the the",
    ],
)
def test_junk_and_foreign_input_never_moves_the_robot(planner, skills, text):
    plan = planner.plan(text, skills, BOX_TWO_CANS)
    assert plan.calls and not any(c.name.startswith("Skill") or c.name == "CombineSkills" for c in plan.calls)
    assert plan.outcome in ("clarification", "no_skill", "message")


def test_a_held_ring_is_inserted_not_grasped_first(planner, skills):
    # "held" says the robot holds it already, as "holding" does: no grasp is combined in
    plan = planner.plan("insert the held ring into the measurement unit", skills, RING)
    assert calls(plan) == [("SkillInsertRing", {"measurement_unit": "ring_measurement_unit"})]


def test_an_unknown_object_for_a_skills_own_verb_is_said_not_refused_as_no_skill(planner):
    from pathlib import Path

    from services.agent.library import load_library

    renamed = load_library(
        Path(__file__).parents[2] / "benchmarks" / "data" / "libraries" / "renamed", strict=True
    )
    plan = planner.plan("nudge the banana aside", renamed, KITCHEN)
    assert plan.outcome == "message" and "cannot see any banana" in plan.calls[0].arguments["message"]
    # an object it cannot see for an action no skill does stays "no skill"
    assert planner.plan("water the plants", renamed, KITCHEN).outcome == "no_skill"


def test_a_position_word_is_no_unseen_object(planner, skills):
    # "the left" names no object: no skill pushes, so it is no skill (not "I cannot see any left")
    assert planner.plan("push the box to the left", skills, KITCHEN).outcome == "no_skill"
