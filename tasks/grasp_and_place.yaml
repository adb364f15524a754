# Grasp-and-place: a top grasp of the cracker box, set it down on the coffee can (thesis 5.2.1).
# The file format and the vocabulary: docs/tasks.md.
name: grasp_and_place
skill: SkillGraspAndPlace
description: >-
  The robot takes hold of an object from above, lifts it, carries it over another object and sets
  it down on top of that object, then opens the gripper and retreats.
fields:
  object_to_grasp: The detected object the robot picks up from above.
  object_to_place: The detected object where the grasped object is put down on top.
demonstrations: 4
objects:
  frames: [cracker_box, master_chef_can]
  world: [potted_meat_can]
scene:
  sampler: uniform
  x: [0.42, 0.68]
  y: [-0.30, 0.30]
eval_layout: box_cans
path:
  # a measured planner (services/sim/task_paths.py): the carry height depends on the can's height
  # and the grasp depth together, which the generic vocabulary does not express
  planner: grasp_and_place
success:
  demonstration: &placed
    - lifted: {object: cracker_box, min: 0.05}
    - resting_on: {object: cracker_box, support: master_chef_can, max_dz: 0.01, max_dxy: 0.03, label: can}
    - upright: {object: cracker_box, max_deg: 10.0}
  eval: *placed
  live:
    - resting_on: {object: cracker_box, support: master_chef_can, max_dz: 0.01, max_dxy: 0.03, label: can}
    - upright: {object: cracker_box, max_deg: 10.0}
