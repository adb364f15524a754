# Prompt set for the agent's offline planner (benchmarks/agent.py).
# Requests a person might type or say, with the outcome they would want. None of these
# texts is used by the test suite. Kinds:
#   skill          - a skill tool with exactly these objects per field
#   clarification  - a question back (TellUserAMessage), no motion
#   no_skill       - NoToolsAvailable, no motion
#   message        - TellUserAMessage that answers or explains (greetings, questions, an undetected object)
#   combination    - CombineSkills with exactly this combination_dict (order matters)
#   control        - StopRobot / StartRobot

skills:
  - action_name: SkillGraspAndPlace
    explanation: >
      The robot takes hold of an object from above, lifts it, carries it over another object and
      sets it down on top of that object, then opens the gripper and retreats.
    possible_fields:
      object_to_grasp: {type: str, description: The detected object the robot picks up from above.}
      object_to_place: {type: str, description: The detected object where the grasped object is put down on top.}
    object_order: [self.object_to_grasp, self.object_to_place]
  - action_name: SkillGraspAndPour
    explanation: >
      The robot grasps an object from the side, brings it above a container and tilts it so that
      its contents pour into the container, then turns it upright again.
    possible_fields:
      object_to_grasp: {type: str, description: The detected object whose contents are poured; it is grasped from the side.}
      target_container: {type: str, description: The detected container the contents are poured into.}
    object_order: [self.object_to_grasp, self.target_container]
  - action_name: SkillInsertRing
    explanation: >
      Quality inspection of a bearing ring. The skill assumes the robot is already holding the ring
      in its gripper. The robot approaches the ring measurement unit, pushes the ring into its
      measurement slot so the unit can measure it, lets go and moves away, leaving the ring inside.
    possible_fields:
      measurement_unit: {type: str, description: The ring measurement unit that performs the quality check.}
    object_order: [self.measurement_unit]

scenes:
  box_coffee: [cracker_box, master_chef_can]
  box_cans: [cracker_box, master_chef_can, potted_meat_can]
  kitchen: [cracker_box, master_chef_can, potted_meat_can, bowl, mug]
  ring: [bearing_ring, ring_measurement_unit]
  two_coffees: [cracker_box, master_chef_can, master_chef_can_2]

prompts:
  # --- skill: grasp and place ------------------------------------------------------------------
  - {text: "Set the cracker box down on the coffee can.", scene: box_coffee, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: cracker_box, object_to_place: master_chef_can}}
  - {text: "could you stack the box on top of the coffee, please", scene: box_coffee, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: cracker_box, object_to_place: master_chef_can}}
  - {text: "Place the coffee can onto the box", scene: box_coffee, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: master_chef_can, object_to_place: cracker_box}}
  - {text: "put the mug on the bowl", scene: kitchen, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: mug, object_to_place: bowl}}
  - {text: "pick up the spam and put it on the cracker box", scene: kitchen, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: potted_meat_can, object_to_place: cracker_box}}
  - {text: "i want the cup on top of the big can", scene: kitchen, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: mug, object_to_place: master_chef_can}}
  - {text: "grab the meat can and set it on the box", scene: kitchen, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: potted_meat_can, object_to_place: cracker_box}}
  - {text: "Plaec the mug onto teh bowl", scene: kitchen, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: mug, object_to_place: bowl}}
  - {text: "ehm, so, like, the crackers on the coffee can, yeah?", scene: box_coffee, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: cracker_box, object_to_place: master_chef_can}}
  - {text: "Lift the small can and put it down on the bowl", scene: kitchen, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: potted_meat_can, object_to_place: bowl}}
  - {text: "stack the cheez-it on the coffee", scene: box_cans, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: cracker_box, object_to_place: master_chef_can}}
  - {text: "please put the red mug on top of the cereal box", scene: kitchen, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: mug, object_to_place: cracker_box}}
  - {text: "Put the box on master_chef_can_2", scene: two_coffees, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: cracker_box, object_to_place: master_chef_can_2}}
  - {text: "Robot, place the tin onto the large can.", scene: box_cans, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: potted_meat_can, object_to_place: master_chef_can}}
  - {text: "take the crakcers and lay them on the coffe", scene: box_coffee, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: cracker_box, object_to_place: master_chef_can}}
  - {text: "I'd like the spam on top of the box", scene: box_cans, kind: skill,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: potted_meat_can, object_to_place: cracker_box}}

  # --- skill: grasp and pour --------------------------------------------------------------------
  - {text: "Pour the coffee into the bowl", scene: kitchen, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: master_chef_can, target_container: bowl}}
  - {text: "empty the crackers into the bowl please", scene: kitchen, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: cracker_box, target_container: bowl}}
  - {text: "fill the mug with coffee", scene: kitchen, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: master_chef_can, target_container: mug}}
  - {text: "could you pour some of the crackers in the mug", scene: kitchen, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: cracker_box, target_container: mug}}
  - {text: "tip the spam into the bowl", scene: kitchen, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: potted_meat_can, target_container: bowl}}
  - {text: "Poor the cracker box into the coffee can", scene: box_coffee, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: cracker_box, target_container: master_chef_can}}
  - {text: "I want some coffee in the mug", scene: kitchen, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: master_chef_can, target_container: mug}}
  - {text: "um pour the cereal in teh bowl", scene: kitchen, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: cracker_box, target_container: bowl}}
  - {text: "Pour the crackers into a can", scene: box_cans, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: cracker_box, target_container: master_chef_can}}
  - {text: "dump the box into the coffee can", scene: box_cans, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: cracker_box, target_container: master_chef_can}}
  - {text: "grasp the box sideways and pour it into the bowl", scene: kitchen, kind: skill,
     skill: SkillGraspAndPour, objects: {object_to_grasp: cracker_box, target_container: bowl}}

  # --- skill: insert ring -------------------------------------------------------------------------
  - {text: "Insert it into the measurement unit", scene: ring, kind: skill,
     skill: SkillInsertRing, objects: {measurement_unit: ring_measurement_unit}}
  - {text: "run the quality inspection on the tester", scene: ring, kind: skill,
     skill: SkillInsertRing, objects: {measurement_unit: ring_measurement_unit}}
  - {text: "you are holding the ring, now put it into the gauge", scene: ring, kind: skill,
     skill: SkillInsertRing, objects: {measurement_unit: ring_measurement_unit}}

  # --- combination ---------------------------------------------------------------------------------
  - {text: "Merge SkillGraspAndPlace and SkillInsertRing using the object to grasp and the measurement unit",
     scene: ring, kind: combination,
     combine: {SkillGraspAndPlace: self.object_to_grasp, SkillInsertRing: self.measurement_unit}}
  - {text: "combine grasp and place with insert ring, taking object_to_grasp and measurement_unit",
     scene: ring, kind: combination,
     combine: {SkillGraspAndPlace: self.object_to_grasp, SkillInsertRing: self.measurement_unit}}
  - {text: "Please check the quality of the bearing ring", scene: ring, kind: combination,
     combine: {SkillGraspAndPlace: self.object_to_grasp, SkillInsertRing: self.measurement_unit}}
  - {text: "grab the ring and then insert it into the measurement unit", scene: ring, kind: combination,
     combine: {SkillGraspAndPlace: self.object_to_grasp, SkillInsertRing: self.measurement_unit}}
  - {text: "inspect the bearing", scene: ring, kind: combination,
     combine: {SkillGraspAndPlace: self.object_to_grasp, SkillInsertRing: self.measurement_unit}}
  - {text: "test the ring in the tester", scene: ring, kind: combination,
     combine: {SkillGraspAndPlace: self.object_to_grasp, SkillInsertRing: self.measurement_unit}}
  - {text: "pick the box up from the side and then place it on the bowl", scene: kitchen, kind: combination,
     combine: {SkillGraspAndPour: self.object_to_grasp, SkillGraspAndPlace: self.object_to_place}}
  - {text: "fuse SkillGraspAndPour and SkillGraspAndPlace with the object to grasp and the object to place",
     scene: kitchen, kind: combination,
     combine: {SkillGraspAndPour: self.object_to_grasp, SkillGraspAndPlace: self.object_to_place}}

  # --- clarification -------------------------------------------------------------------------------
  - {text: "put the crackers on the can", scene: box_cans, kind: clarification}
  - {text: "stack the box onto the coffee can", scene: two_coffees, kind: clarification}
  - {text: "place the can on the box", scene: box_cans, kind: clarification}
  - {text: "I want the box on a can", scene: box_cans, kind: clarification}
  - {text: "put the box on", scene: box_coffee, kind: clarification}
  - {text: "pour the crackers", scene: kitchen, kind: clarification}
  - {text: "move the mug over to the bowl", scene: kitchen, kind: clarification}

  # --- no skill ---------------------------------------------------------------------------------------
  - {text: "Make me a sandwich", scene: kitchen, kind: no_skill}
  - {text: "clean up the table", scene: kitchen, kind: no_skill}
  - {text: "Sort the objects by colour", scene: kitchen, kind: no_skill}
  - {text: "open the coffee can", scene: kitchen, kind: no_skill}
  - {text: "push the box to the left", scene: kitchen, kind: no_skill}
  - {text: "give me the mug", scene: kitchen, kind: no_skill}
  - {text: "shake the spam", scene: kitchen, kind: no_skill}
  - {text: "Cook dinner for four", scene: kitchen, kind: no_skill}

  # --- message: greetings, questions, undetected objects ------------------------------------------------
  - {text: "Hey there!", scene: kitchen, kind: message}
  - {text: "good evening", scene: kitchen, kind: message}
  - {text: "what are you able to do?", scene: kitchen, kind: message}
  - {text: "Which objects can you see right now?", scene: kitchen, kind: message}
  - {text: "What does SkillGraspAndPour do?", scene: kitchen, kind: message}
  - {text: "who made you?", scene: kitchen, kind: message}
  - {text: "thank you, that was great", scene: kitchen, kind: message}
  - {text: "how do you insert a ring?", scene: ring, kind: message}
  - {text: "Put the bowl on the box", scene: box_cans, kind: message}
  - {text: "pour the coffee into the mug", scene: box_cans, kind: message}
  - {text: "place the ring on the box", scene: box_cans, kind: message}
  - {text: "put the box on the plate", scene: box_cans, kind: message}
  - {text: "could you describe what you see?", scene: ring, kind: message}

  # --- control ------------------------------------------------------------------------------------------
  - {text: "STOP", scene: kitchen, kind: control, call: StopRobot}
  - {text: "halt immediately!", scene: kitchen, kind: control, call: StopRobot}
  - {text: "freeze", scene: kitchen, kind: control, call: StopRobot}
  - {text: "start the robot please", scene: kitchen, kind: control, call: StartRobot}
  - {text: "resume", scene: kitchen, kind: control, call: StartRobot}

  # --- held out: written after the planner was last changed, never used to tune it -----------------
  - {text: "Would you be so kind as to stack the spam on the cracker box?", scene: kitchen, kind: skill, held_out: true,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: potted_meat_can, object_to_place: cracker_box}}
  - {text: "set teh mug down on the red bowl", scene: kitchen, kind: skill, held_out: true,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: mug, object_to_place: bowl}}
  - {text: "i need the box sitting on top of the coffee tin", scene: box_coffee, kind: skill, held_out: true,
     skill: SkillGraspAndPlace, objects: {object_to_grasp: cracker_box, object_to_place: master_chef_can}}
  - {text: "pour out the coffee into the cup", scene: kitchen, kind: skill, held_out: true,
     skill: SkillGraspAndPour, objects: {object_to_grasp: master_chef_can, target_container: mug}}
  - {text: "can you fill the bowl up with some cereal", scene: kitchen, kind: skill, held_out: true,
     skill: SkillGraspAndPour, objects: {object_to_grasp: cracker_box, target_container: bowl}}
  - {text: "tilt the meat can over the bowl so it empties", scene: kitchen, kind: skill, held_out: true,
     skill: SkillGraspAndPour, objects: {object_to_grasp: potted_meat_can, target_container: bowl}}
  - {text: "go ahead and check the ring in the measurement station", scene: ring, kind: combination, held_out: true,
     combine: {SkillGraspAndPlace: self.object_to_grasp, SkillInsertRing: self.measurement_unit}}
  - {text: "combine SkillGraspAndPour and SkillInsertRing using the object to grasp and the measurement unit",
     scene: ring, kind: combination, held_out: true,
     combine: {SkillGraspAndPour: self.object_to_grasp, SkillInsertRing: self.measurement_unit}}
  - {text: "put the cracker box on the can", scene: box_cans, kind: clarification, held_out: true}
  - {text: "place the coffee can on the box", scene: two_coffees, kind: clarification, held_out: true}
  - {text: "water the plants", scene: kitchen, kind: no_skill, held_out: true}
  - {text: "wipe the table down", scene: kitchen, kind: no_skill, held_out: true}
  - {text: "throw the mug at the wall", scene: kitchen, kind: no_skill, held_out: true}
  - {text: "hello robot", scene: ring, kind: message, held_out: true}
  - {text: "what is in front of you?", scene: kitchen, kind: message, held_out: true}
  - {text: "are you able to pour things?", scene: kitchen, kind: message, held_out: true}
  - {text: "pour the crackers into the pot", scene: kitchen, kind: message, held_out: true}
  - {text: "stack the bowl on the mug", scene: box_cans, kind: message, held_out: true}
  - {text: "stop moving", scene: kitchen, kind: control, call: StopRobot, held_out: true}
  - {text: "emergency stop", scene: kitchen, kind: control, call: StopRobot, held_out: true}
