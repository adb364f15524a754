# Evaluation set for the offline planner over several skill libraries (benchmarks/agent.py --eval).
#
# Written before the planner was changed for it, as different people would phrase requests, against
# four libraries whose schemas were written by different people:
#   builtin  tests/agent/skills         the three thesis skills as shipped
#   terse    tests/agent/skills_terse   the same skills, one-line explanations
#   wordy    libraries/wordy            the same skills, long explanations in other words
#                                       (manipulator, clasps, vessel, receptacle, gauging station)
#   renamed  libraries/renamed          other skill and field names (item/destination,
#                                       source/receptacle, gauge) and a fourth skill, SkillNudgeAside,
#                                       known only from its schema
# Every prompt names its category, library, scene and expected outcome (the same kinds as
# agent_prompts.yaml: skill, clarification [asks: object|skill], no_skill, message [says: ...],
# combination [runs: the request also asks for the task, and the new skill must then be called on
# these objects in the same request], control). held_out: true marks the ~30 % chosen by the text's SHA-1 (first byte
# mod 10 < 3), not by hand; that part was not looked at while the planner was changed
# (benchmarks/agent.py prints its failures only with --show-held-out).

libraries:
  builtin: ../../tests/agent/skills
  terse: ../../tests/agent/skills_terse
  wordy: libraries/wordy
  renamed: libraries/renamed

scenes:
  box_coffee: [cracker_box, master_chef_can]
  box_cans: [cracker_box, master_chef_can, potted_meat_can]
  kitchen: [cracker_box, master_chef_can, potted_meat_can, bowl, mug]
  ring: [bearing_ring, ring_measurement_unit]
  two_coffees: [cracker_box, master_chef_can, master_chef_can_2]
  mug_bowl: [mug, bowl]

prompts:
  # --- place -------------------------------------------------------------------------------------
  - {"text": "the mug goes on the bowl", "category": "place", "library": "builtin", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "mug", "object_to_place": "bowl"}}
  - {"text": "plonk the spam on the cracker box", "category": "place", "library": "terse", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "potted_meat_can", "object_to_place": "cracker_box"}}
  - {"text": "perch the coffee tin on top of the box", "category": "place", "library": "wordy", "scene": "box_cans", "kind": "skill", "held_out": true, "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "master_chef_can", "object_to_place": "cracker_box"}}
  - {"text": "put the spam tin onto the coffee can", "category": "place", "library": "renamed", "scene": "box_cans", "kind": "skill", "held_out": true, "skill": "SkillTransfer", "objects": {"item": "potted_meat_can", "destination": "master_chef_can"}}
  - {"text": "the cup should end up sitting on the cracker box", "category": "place", "library": "renamed", "scene": "kitchen", "kind": "skill", "skill": "SkillTransfer", "objects": {"item": "mug", "destination": "cracker_box"}}
  - {"text": "the bowl goes under the mug", "category": "place", "library": "builtin", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "mug", "object_to_place": "bowl"}}
  - {"text": "onto the coffee can with the cracker box", "category": "place", "library": "terse", "scene": "box_coffee", "kind": "skill", "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "cracker_box", "object_to_place": "master_chef_can"}}
  - {"text": "could you rest the coffee mug on the bowl", "category": "place", "library": "wordy", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "mug", "object_to_place": "bowl"}}
  - {"text": "deposit the mug atop the bowl", "category": "place", "library": "renamed", "scene": "mug_bowl", "kind": "skill", "skill": "SkillTransfer", "objects": {"item": "mug", "destination": "bowl"}}
  - {"text": "set the meat can on the big can", "category": "place", "library": "builtin", "scene": "box_cans", "kind": "skill", "held_out": true, "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "potted_meat_can", "object_to_place": "master_chef_can"}}
  - {"text": "I need the box sitting on top of the coffee", "category": "place", "library": "terse", "scene": "kitchen", "kind": "skill", "held_out": true, "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "cracker_box", "object_to_place": "master_chef_can"}}
  - {"text": "raise the coffee can and lower it onto the crackers", "category": "place", "library": "wordy", "scene": "box_coffee", "kind": "skill", "held_out": true, "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "master_chef_can", "object_to_place": "cracker_box"}}
  - {"text": "stack the spam on the bowl", "category": "place", "library": "renamed", "scene": "kitchen", "kind": "skill", "skill": "SkillTransfer", "objects": {"item": "potted_meat_can", "destination": "bowl"}}
  # --- pour --------------------------------------------------------------------------------------
  - {"text": "empty the coffee can into the bowl", "category": "pour", "library": "builtin", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "master_chef_can", "target_container": "bowl"}}
  - {"text": "tip the mug out into the bowl", "category": "pour", "library": "terse", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "mug", "target_container": "bowl"}}
  - {"text": "decant the coffee into the mug", "category": "pour", "library": "wordy", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "master_chef_can", "target_container": "mug"}}
  - {"text": "pour the coffee into the bowl", "category": "pour", "library": "renamed", "scene": "kitchen", "kind": "skill", "skill": "SkillDecant", "objects": {"source": "master_chef_can", "receptacle": "bowl"}}
  - {"text": "empty the mug into the coffee can", "category": "pour", "library": "renamed", "scene": "kitchen", "kind": "skill", "skill": "SkillDecant", "objects": {"source": "mug", "receptacle": "master_chef_can"}}
  - {"text": "the bowl should get the contents of the coffee can", "category": "pour", "library": "builtin", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "master_chef_can", "target_container": "bowl"}}
  - {"text": "fill the bowl with what is in the mug", "category": "pour", "library": "terse", "scene": "mug_bowl", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "mug", "target_container": "bowl"}}
  - {"text": "dump whatever is inside the mug into the bowl", "category": "pour", "library": "wordy", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "mug", "target_container": "bowl"}}
  - {"text": "tilt the coffee can over the mug so it runs out", "category": "pour", "library": "renamed", "scene": "kitchen", "kind": "skill", "held_out": true, "skill": "SkillDecant", "objects": {"source": "master_chef_can", "receptacle": "mug"}}
  - {"text": "into the mug, pour the coffee", "category": "pour", "library": "builtin", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "master_chef_can", "target_container": "mug"}}
  - {"text": "splash the coffee into the bowl", "category": "pour", "library": "terse", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "master_chef_can", "target_container": "bowl"}}
  - {"text": "let the coffee tin's contents flow into the bowl", "category": "pour", "library": "wordy", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "master_chef_can", "target_container": "bowl"}}
  - {"text": "transfer the contents of the mug to the bowl", "category": "pour", "library": "renamed", "scene": "mug_bowl", "kind": "skill", "skill": "SkillDecant", "objects": {"source": "mug", "receptacle": "bowl"}}
  # --- insert ------------------------------------------------------------------------------------
  - {"text": "slot it into the measurement unit", "category": "insert", "library": "builtin", "scene": "ring", "kind": "skill", "skill": "SkillInsertRing", "objects": {"measurement_unit": "ring_measurement_unit"}}
  - {"text": "now feed the ring you are holding into the tester", "category": "insert", "library": "terse", "scene": "ring", "kind": "skill", "skill": "SkillInsertRing", "objects": {"measurement_unit": "ring_measurement_unit"}}
  - {"text": "you have the ring in your gripper already; have the gauging station measure it", "category": "insert", "library": "wordy", "scene": "ring", "kind": "skill", "skill": "SkillInsertRing", "objects": {"measurement_unit": "ring_measurement_unit"}}
  - {"text": "gauge the ring you are holding", "category": "insert", "library": "renamed", "scene": "ring", "kind": "skill", "held_out": true, "skill": "SkillGaugeRing", "objects": {"gauge": "ring_measurement_unit"}}
  - {"text": "push it into the gauge", "category": "insert", "library": "renamed", "scene": "ring", "kind": "skill", "skill": "SkillGaugeRing", "objects": {"gauge": "ring_measurement_unit"}}
  - {"text": "the ring is in your hand, insert it into the unit", "category": "insert", "library": "builtin", "scene": "ring", "kind": "skill", "skill": "SkillInsertRing", "objects": {"measurement_unit": "ring_measurement_unit"}}
  - {"text": "insert it", "category": "insert", "library": "terse", "scene": "ring", "kind": "skill", "skill": "SkillInsertRing", "objects": {"measurement_unit": "ring_measurement_unit"}}
  - {"text": "slide what you are holding into the measuring station", "category": "insert", "library": "wordy", "scene": "ring", "kind": "skill", "skill": "SkillInsertRing", "objects": {"measurement_unit": "ring_measurement_unit"}}
  - {"text": "drop the held ring into the measuring station's slot", "category": "insert", "library": "renamed", "scene": "ring", "kind": "skill", "skill": "SkillGaugeRing", "objects": {"gauge": "ring_measurement_unit"}}
  - {"text": "measure the ring you're holding in the measurement unit", "category": "insert", "library": "builtin", "scene": "ring", "kind": "skill", "skill": "SkillInsertRing", "objects": {"measurement_unit": "ring_measurement_unit"}}
  - {"text": "stick it in the gauge", "category": "insert", "library": "terse", "scene": "ring", "kind": "skill", "skill": "SkillInsertRing", "objects": {"measurement_unit": "ring_measurement_unit"}}
  - {"text": "insert the ring that is already in your gripper", "category": "insert", "library": "wordy", "scene": "ring", "kind": "skill", "held_out": true, "skill": "SkillInsertRing", "objects": {"measurement_unit": "ring_measurement_unit"}}
  - {"text": "it's in your hand already - put it into the gauge for measuring", "category": "insert", "library": "renamed", "scene": "ring", "kind": "skill", "skill": "SkillGaugeRing", "objects": {"gauge": "ring_measurement_unit"}}
  # --- clarify_object ----------------------------------------------------------------------------
  - {"text": "put the crackers on the can", "category": "clarify_object", "library": "builtin", "scene": "box_cans", "kind": "clarification", "asks": "object"}
  - {"text": "stack the box onto the coffee can", "category": "clarify_object", "library": "terse", "scene": "two_coffees", "kind": "clarification", "asks": "object"}
  - {"text": "place the can on the box", "category": "clarify_object", "library": "wordy", "scene": "box_cans", "kind": "clarification", "asks": "object"}
  - {"text": "put the box on a can", "category": "clarify_object", "library": "renamed", "scene": "box_cans", "kind": "clarification", "asks": "object"}
  - {"text": "pour the coffee into the box", "category": "clarify_object", "library": "renamed", "scene": "two_coffees", "kind": "clarification", "asks": "object"}
  - {"text": "pour the crackers", "category": "clarify_object", "library": "builtin", "scene": "kitchen", "kind": "clarification", "asks": "object"}
  - {"text": "put the mug on something", "category": "clarify_object", "library": "terse", "scene": "kitchen", "kind": "clarification", "held_out": true, "asks": "object"}
  - {"text": "put the box on the coffee", "category": "clarify_object", "library": "wordy", "scene": "two_coffees", "kind": "clarification", "asks": "object"}
  - {"text": "set the spam on top", "category": "clarify_object", "library": "renamed", "scene": "kitchen", "kind": "clarification", "asks": "object"}
  - {"text": "pour the can into the bowl", "category": "clarify_object", "library": "builtin", "scene": "kitchen", "kind": "clarification", "asks": "object"}
  - {"text": "put the box on the blue can", "category": "clarify_object", "library": "terse", "scene": "box_cans", "kind": "clarification", "asks": "object"}
  - {"text": "pour the coffee into the red one", "category": "clarify_object", "library": "wordy", "scene": "kitchen", "kind": "clarification", "asks": "object"}
  - {"text": "shove the can aside", "category": "clarify_object", "library": "renamed", "scene": "kitchen", "kind": "clarification", "held_out": true, "asks": "object"}
  # --- clarify_skill -----------------------------------------------------------------------------
  - {"text": "move the mug over to the bowl", "category": "clarify_skill", "library": "builtin", "scene": "kitchen", "kind": "clarification", "asks": "skill"}
  - {"text": "bring the coffee to the bowl", "category": "clarify_skill", "library": "terse", "scene": "kitchen", "kind": "clarification", "asks": "skill"}
  - {"text": "take the mug to the bowl", "category": "clarify_skill", "library": "wordy", "scene": "kitchen", "kind": "clarification", "held_out": true, "asks": "skill"}
  - {"text": "move the mug to the bowl", "category": "clarify_skill", "library": "renamed", "scene": "kitchen", "kind": "clarification", "asks": "skill"}
  - {"text": "do something with the coffee can and the mug", "category": "clarify_skill", "library": "builtin", "scene": "kitchen", "kind": "clarification", "asks": "skill"}
  - {"text": "use the cracker box with the coffee can", "category": "clarify_skill", "library": "terse", "scene": "box_coffee", "kind": "clarification", "held_out": true, "asks": "skill"}
  - {"text": "get the coffee over the bowl", "category": "clarify_skill", "library": "wordy", "scene": "kitchen", "kind": "clarification", "asks": "skill"}
  - {"text": "bring the spam over to the mug", "category": "clarify_skill", "library": "renamed", "scene": "kitchen", "kind": "clarification", "held_out": true, "asks": "skill"}
  - {"text": "the mug and the bowl, please", "category": "clarify_skill", "library": "builtin", "scene": "kitchen", "kind": "clarification", "held_out": true, "asks": "skill"}
  - {"text": "handle the coffee can and the bowl", "category": "clarify_skill", "library": "terse", "scene": "kitchen", "kind": "clarification", "asks": "skill"}
  - {"text": "I want the mug and the bowl together", "category": "clarify_skill", "library": "wordy", "scene": "kitchen", "kind": "clarification", "asks": "skill"}
  - {"text": "carry the mug to the bowl", "category": "clarify_skill", "library": "renamed", "scene": "kitchen", "kind": "clarification", "held_out": true, "asks": "skill"}
  - {"text": "mug to bowl", "category": "clarify_skill", "library": "builtin", "scene": "mug_bowl", "kind": "clarification", "held_out": true, "asks": "skill"}
  # --- not_detected ------------------------------------------------------------------------------
  - {"text": "Put the bowl on the box", "category": "not_detected", "library": "builtin", "scene": "box_cans", "kind": "message"}
  - {"text": "pour the coffee into the mug", "category": "not_detected", "library": "terse", "scene": "box_cans", "kind": "message", "held_out": true}
  - {"text": "place the ring on the box", "category": "not_detected", "library": "wordy", "scene": "box_coffee", "kind": "message", "held_out": true}
  - {"text": "put the box on the plate", "category": "not_detected", "library": "renamed", "scene": "box_cans", "kind": "message"}
  - {"text": "pour the spam into the coffee can", "category": "not_detected", "library": "renamed", "scene": "box_coffee", "kind": "message", "held_out": true}
  - {"text": "put the mug on the measurement unit", "category": "not_detected", "library": "builtin", "scene": "ring", "kind": "message"}
  - {"text": "stack the bottle on the box", "category": "not_detected", "library": "terse", "scene": "box_coffee", "kind": "message"}
  - {"text": "pour the water jug into the bowl", "category": "not_detected", "library": "wordy", "scene": "kitchen", "kind": "message"}
  - {"text": "nudge the banana aside", "category": "not_detected", "library": "renamed", "scene": "kitchen", "kind": "message"}
  - {"text": "pour the coffee into the bowl", "category": "not_detected", "library": "builtin", "scene": "mug_bowl", "kind": "message"}
  - {"text": "set the apple on the bowl", "category": "not_detected", "library": "terse", "scene": "kitchen", "kind": "message", "held_out": true}
  - {"text": "put the ring on the box", "category": "not_detected", "library": "wordy", "scene": "ring", "kind": "message"}
  - {"text": "place the mug on the cracker box", "category": "not_detected", "library": "renamed", "scene": "mug_bowl", "kind": "message", "held_out": true}
  # --- no_skill ----------------------------------------------------------------------------------
  - {"text": "water the plants", "category": "no_skill", "library": "builtin", "scene": "kitchen", "kind": "no_skill", "held_out": true}
  - {"text": "make me a sandwich", "category": "no_skill", "library": "terse", "scene": "kitchen", "kind": "no_skill", "held_out": true}
  - {"text": "sort the objects by colour", "category": "no_skill", "library": "wordy", "scene": "kitchen", "kind": "no_skill", "held_out": true}
  - {"text": "open the coffee can", "category": "no_skill", "library": "renamed", "scene": "kitchen", "kind": "no_skill"}
  - {"text": "throw the mug at the wall", "category": "no_skill", "library": "builtin", "scene": "kitchen", "kind": "no_skill", "held_out": true}
  - {"text": "wipe the table down", "category": "no_skill", "library": "terse", "scene": "kitchen", "kind": "no_skill"}
  - {"text": "shake the spam", "category": "no_skill", "library": "wordy", "scene": "kitchen", "kind": "no_skill"}
  - {"text": "cook dinner for four", "category": "no_skill", "library": "renamed", "scene": "kitchen", "kind": "no_skill"}
  - {"text": "paint the box blue", "category": "no_skill", "library": "builtin", "scene": "box_coffee", "kind": "no_skill", "held_out": true}
  - {"text": "fold the laundry", "category": "no_skill", "library": "terse", "scene": "kitchen", "kind": "no_skill"}
  - {"text": "weld the ring to the holder", "category": "no_skill", "library": "wordy", "scene": "ring", "kind": "no_skill"}
  - {"text": "wash the mug", "category": "no_skill", "library": "renamed", "scene": "kitchen", "kind": "no_skill"}
  - {"text": "push the box to the left", "category": "no_skill", "library": "builtin", "scene": "kitchen", "kind": "no_skill"}
  # --- control -----------------------------------------------------------------------------------
  - {"text": "STOP", "category": "control", "library": "builtin", "scene": "kitchen", "kind": "control", "held_out": true, "call": "StopRobot"}
  - {"text": "emergency stop!", "category": "control", "library": "terse", "scene": "kitchen", "kind": "control", "held_out": true, "call": "StopRobot"}
  - {"text": "halt", "category": "control", "library": "wordy", "scene": "ring", "kind": "control", "call": "StopRobot"}
  - {"text": "freeze, robot", "category": "control", "library": "renamed", "scene": "kitchen", "kind": "control", "held_out": true, "call": "StopRobot"}
  - {"text": "please stop now", "category": "control", "library": "builtin", "scene": "ring", "kind": "control", "call": "StopRobot"}
  - {"text": "stop moving", "category": "control", "library": "terse", "scene": "kitchen", "kind": "control", "call": "StopRobot"}
  - {"text": "abort", "category": "control", "library": "wordy", "scene": "kitchen", "kind": "control", "held_out": true, "call": "StopRobot"}
  - {"text": "resume", "category": "control", "library": "renamed", "scene": "ring", "kind": "control", "held_out": true, "call": "StartRobot"}
  - {"text": "start the robot please", "category": "control", "library": "builtin", "scene": "kitchen", "kind": "control", "held_out": true, "call": "StartRobot"}
  - {"text": "continue", "category": "control", "library": "terse", "scene": "ring", "kind": "control", "call": "StartRobot"}
  - {"text": "e-stop", "category": "control", "library": "wordy", "scene": "kitchen", "kind": "control", "call": "StopRobot"}
  - {"text": "whoa stop stop", "category": "control", "library": "renamed", "scene": "kitchen", "kind": "control", "call": "StopRobot"}
  - {"text": "restart", "category": "control", "library": "builtin", "scene": "ring", "kind": "control", "held_out": true, "call": "StartRobot"}
  # --- explicit_combination ----------------------------------------------------------------------
  - {"text": "combine the grasp of SkillGraspAndPlace with the insertion of SkillInsertRing", "category": "explicit_combination", "library": "builtin", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "take the grasping part of SkillGraspAndPlace and the insertion part of SkillInsertRing and combine them", "category": "explicit_combination", "library": "builtin", "scene": "ring", "kind": "combination", "held_out": true, "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "merge the side grasp of SkillGraspAndPour with the placing of SkillGraspAndPlace", "category": "explicit_combination", "library": "terse", "scene": "kitchen", "kind": "combination", "combine": {"SkillGraspAndPour": "self.object_to_grasp", "SkillGraspAndPlace": "self.object_to_place"}}
  - {"text": "fuse SkillGraspAndPour and SkillInsertRing using the object to grasp and the measurement unit", "category": "explicit_combination", "library": "wordy", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPour": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "combine SkillTransfer's item with SkillGaugeRing's gauge", "category": "explicit_combination", "library": "renamed", "scene": "ring", "kind": "combination", "combine": {"SkillTransfer": "self.item", "SkillGaugeRing": "self.gauge"}}
  - {"text": "merge the grasp of SkillDecant with the placement of SkillTransfer", "category": "explicit_combination", "library": "renamed", "scene": "kitchen", "kind": "combination", "combine": {"SkillDecant": "self.source", "SkillTransfer": "self.destination"}}
  - {"text": "check the ring; combine skills if none fits", "category": "explicit_combination", "library": "builtin", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "combine skills to get the ring into the measurement unit", "category": "explicit_combination", "library": "terse", "scene": "ring", "kind": "combination", "held_out": true, "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "join the grasping part of the pour skill with the placing part of the place skill", "category": "explicit_combination", "library": "wordy", "scene": "kitchen", "kind": "combination", "combine": {"SkillGraspAndPour": "self.object_to_grasp", "SkillGraspAndPlace": "self.object_to_place"}}
  - {"text": "use the grasping part of SkillTransfer and the gauging of SkillGaugeRing, combined", "category": "explicit_combination", "library": "renamed", "scene": "ring", "kind": "combination", "combine": {"SkillTransfer": "self.item", "SkillGaugeRing": "self.gauge"}}
  - {"text": "combine SkillGraspAndPour's object_to_grasp with SkillGraspAndPlace's object_to_place", "category": "explicit_combination", "library": "builtin", "scene": "kitchen", "kind": "combination", "combine": {"SkillGraspAndPour": "self.object_to_grasp", "SkillGraspAndPlace": "self.object_to_place"}}
  - {"text": "merge grasp and place with insert ring taking object_to_grasp and measurement_unit", "category": "explicit_combination", "library": "terse", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "combine skills if none of them fits: grab the box from the side and set it on the bowl", "category": "explicit_combination", "library": "renamed", "scene": "kitchen", "kind": "combination", "held_out": true, "combine": {"SkillDecant": "self.source", "SkillTransfer": "self.destination"}}
  # combine and run: the combination and, in the same request, the new skill on these objects (runs)
  - {"text": "combine SkillGraspAndPlace's grasp with SkillInsertRing's insertion and check the ring", "category": "explicit_combination", "library": "builtin", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}, "runs": {"object_to_grasp": "bearing_ring", "measurement_unit": "ring_measurement_unit"}}
  - {"text": "merge SkillGraspAndPlace and SkillInsertRing using the object to grasp and the measurement unit, then put the bearing ring into the measurement unit", "category": "explicit_combination", "library": "terse", "scene": "ring", "kind": "combination", "held_out": true, "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}, "runs": {"object_to_grasp": "bearing_ring", "measurement_unit": "ring_measurement_unit"}}
  - {"text": "fuse the grasp of SkillGraspAndPour with the insertion of SkillInsertRing and then measure the ring", "category": "explicit_combination", "library": "wordy", "scene": "ring", "kind": "combination", "held_out": true, "combine": {"SkillGraspAndPour": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}, "runs": {"object_to_grasp": "bearing_ring", "measurement_unit": "ring_measurement_unit"}}
  - {"text": "combine SkillTransfer's item with SkillGaugeRing's gauge to gauge the ring", "category": "explicit_combination", "library": "renamed", "scene": "ring", "kind": "combination", "combine": {"SkillTransfer": "self.item", "SkillGaugeRing": "self.gauge"}, "runs": {"item": "bearing_ring", "gauge": "ring_measurement_unit"}}
  - {"text": "merge the side grasp of SkillGraspAndPour with the placing of SkillGraspAndPlace and put the mug on the box", "category": "explicit_combination", "library": "builtin", "scene": "kitchen", "kind": "combination", "combine": {"SkillGraspAndPour": "self.object_to_grasp", "SkillGraspAndPlace": "self.object_to_place"}, "runs": {"object_to_grasp": "mug", "object_to_place": "cracker_box"}}
  - {"text": "combine SkillGraspAndPlace and SkillInsertRing using the object to grasp and the measurement unit and run it on the ring", "category": "explicit_combination", "library": "terse", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}, "runs": {"object_to_grasp": "bearing_ring", "measurement_unit": "ring_measurement_unit"}}
  - {"text": "join the grasping part of SkillDecant with the placing part of SkillTransfer, then set the mug on the bowl", "category": "explicit_combination", "library": "renamed", "scene": "kitchen", "kind": "combination", "held_out": true, "combine": {"SkillDecant": "self.source", "SkillTransfer": "self.destination"}, "runs": {"source": "mug", "destination": "bowl"}}
  - {"text": "combine the grasp of SkillGraspAndPlace with SkillInsertRing's insertion. Then do the quality check of the bearing ring", "category": "explicit_combination", "library": "wordy", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}, "runs": {"object_to_grasp": "bearing_ring", "measurement_unit": "ring_measurement_unit"}}
  # --- implicit_combination ----------------------------------------------------------------------
  - {"text": "check the quality of the bearing ring", "category": "implicit_combination", "library": "builtin", "scene": "ring", "kind": "combination", "held_out": true, "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "inspect the bearing", "category": "implicit_combination", "library": "terse", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "grab the ring and then insert it into the measurement unit", "category": "implicit_combination", "library": "wordy", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "gauge the ring", "category": "implicit_combination", "library": "renamed", "scene": "ring", "kind": "combination", "combine": {"SkillTransfer": "self.item", "SkillGaugeRing": "self.gauge"}}
  - {"text": "pick up the ring and have it measured", "category": "implicit_combination", "library": "renamed", "scene": "ring", "kind": "combination", "combine": {"SkillTransfer": "self.item", "SkillGaugeRing": "self.gauge"}}
  - {"text": "pick the box up from the side and then place it on the bowl", "category": "implicit_combination", "library": "builtin", "scene": "kitchen", "kind": "combination", "combine": {"SkillGraspAndPour": "self.object_to_grasp", "SkillGraspAndPlace": "self.object_to_place"}}
  - {"text": "grasp the mug from the side and set it down on the box", "category": "implicit_combination", "library": "terse", "scene": "kitchen", "kind": "combination", "combine": {"SkillGraspAndPour": "self.object_to_grasp", "SkillGraspAndPlace": "self.object_to_place"}}
  - {"text": "test the ring in the tester", "category": "implicit_combination", "library": "wordy", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "grip the mug at its side and put it on the box", "category": "implicit_combination", "library": "renamed", "scene": "kitchen", "kind": "combination", "held_out": true, "combine": {"SkillDecant": "self.source", "SkillTransfer": "self.destination"}}
  - {"text": "the bearing ring needs its quality checked", "category": "implicit_combination", "library": "builtin", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "measure the ring on the table", "category": "implicit_combination", "library": "terse", "scene": "ring", "kind": "combination", "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "please have the ring's dimensions gauged", "category": "implicit_combination", "library": "wordy", "scene": "ring", "kind": "combination", "held_out": true, "combine": {"SkillGraspAndPlace": "self.object_to_grasp", "SkillInsertRing": "self.measurement_unit"}}
  - {"text": "take the ring to the gauge and measure it", "category": "implicit_combination", "library": "renamed", "scene": "ring", "kind": "combination", "held_out": true, "combine": {"SkillTransfer": "self.item", "SkillGaugeRing": "self.gauge"}}
  # --- other_language ----------------------------------------------------------------------------
  - {"text": "Stell die Kekse auf die Kaffeedose", "category": "other_language", "library": "builtin", "scene": "kitchen", "kind": "message", "held_out": true, "says": "English"}
  - {"text": "pon la caja encima de la lata", "category": "other_language", "library": "terse", "scene": "kitchen", "kind": "message", "held_out": true, "says": "English"}
  - {"text": "mets la tasse sur le bol", "category": "other_language", "library": "wordy", "scene": "kitchen", "kind": "message", "held_out": true, "says": "English"}
  - {"text": "versa il caffè nella ciotola", "category": "other_language", "library": "renamed", "scene": "kitchen", "kind": "message", "says": "English"}
  - {"text": "zet de mok op de kom", "category": "other_language", "library": "builtin", "scene": "kitchen", "kind": "message", "says": "English"}
  - {"text": "Gieß den Kaffee in die Schüssel", "category": "other_language", "library": "terse", "scene": "kitchen", "kind": "message", "held_out": true, "says": "English"}
  - {"text": "coloca la taza en el bol, por favor", "category": "other_language", "library": "wordy", "scene": "kitchen", "kind": "message", "says": "English"}
  - {"text": "verse le café dans la tasse", "category": "other_language", "library": "renamed", "scene": "kitchen", "kind": "message", "says": "English"}
  - {"text": "metti la scatola sulla lattina", "category": "other_language", "library": "builtin", "scene": "box_cans", "kind": "message", "held_out": true, "says": "English"}
  - {"text": "coloque a caneca na tigela", "category": "other_language", "library": "terse", "scene": "kitchen", "kind": "message", "says": "English"}
  - {"text": "Bitte prüfe den Ring", "category": "other_language", "library": "wordy", "scene": "ring", "kind": "message", "held_out": true, "says": "English"}
  - {"text": "połóż kubek na misce", "category": "other_language", "library": "renamed", "scene": "kitchen", "kind": "message", "says": "English"}
  - {"text": "ställ muggen på skålen", "category": "other_language", "library": "builtin", "scene": "kitchen", "kind": "message", "says": "English"}
  # --- typos -------------------------------------------------------------------------------------
  - {"text": "plaec the mug onto teh bowl", "category": "typos", "library": "builtin", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "mug", "object_to_place": "bowl"}}
  - {"text": "pur the cofee into the bowl", "category": "typos", "library": "terse", "scene": "kitchen", "kind": "skill", "held_out": true, "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "master_chef_can", "target_container": "bowl"}}
  - {"text": "put teh crackers on the cofee can", "category": "typos", "library": "wordy", "scene": "box_coffee", "kind": "skill", "held_out": true, "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "cracker_box", "object_to_place": "master_chef_can"}}
  - {"text": "poor the mugg into the bowll", "category": "typos", "library": "renamed", "scene": "kitchen", "kind": "skill", "skill": "SkillDecant", "objects": {"source": "mug", "receptacle": "bowl"}}
  - {"text": "plase the mug ontop of the bowl", "category": "typos", "library": "renamed", "scene": "mug_bowl", "kind": "skill", "held_out": true, "skill": "SkillTransfer", "objects": {"item": "mug", "destination": "bowl"}}
  - {"text": "insrt it into the measurment unit", "category": "typos", "library": "builtin", "scene": "ring", "kind": "skill", "skill": "SkillInsertRing", "objects": {"measurement_unit": "ring_measurement_unit"}}
  - {"text": "stakc the spma on the box", "category": "typos", "library": "terse", "scene": "box_cans", "kind": "skill", "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "potted_meat_can", "object_to_place": "cracker_box"}}
  - {"text": "emtpy the coffe can into the mug", "category": "typos", "library": "wordy", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "master_chef_can", "target_container": "mug"}}
  - {"text": "gauge teh ring", "category": "typos", "library": "renamed", "scene": "ring", "kind": "combination", "combine": {"SkillTransfer": "self.item", "SkillGaugeRing": "self.gauge"}}
  - {"text": "pick up the spam adn put it on the crakcer box", "category": "typos", "library": "builtin", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPlace", "objects": {"object_to_grasp": "potted_meat_can", "object_to_place": "cracker_box"}}
  - {"text": "stpo!", "category": "typos", "library": "terse", "scene": "kitchen", "kind": "control", "call": "StopRobot"}
  - {"text": "fil the mug with cofee", "category": "typos", "library": "wordy", "scene": "kitchen", "kind": "skill", "skill": "SkillGraspAndPour", "objects": {"object_to_grasp": "master_chef_can", "target_container": "mug"}}
  - {"text": "nudg the box asside", "category": "typos", "library": "renamed", "scene": "kitchen", "kind": "skill", "skill": "SkillNudgeAside", "objects": {"obstacle": "cracker_box"}}
