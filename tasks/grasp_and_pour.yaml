# Grasp-and-pour: a side grasp of the cracker box, pour over the coffee can, set it back (5.2.2).
name: grasp_and_pour
skill: SkillGraspAndPour
description: >-
  The robot grasps an object from the side, brings it above a container and tilts it so that its
  contents pour into the container, then turns it upright again and puts it back.
fields:
  object_to_grasp: The detected object whose contents are poured; it is grasped from the side.
  target_container: The detected container the contents are poured into.
demonstrations: 4
objects:
  frames: [cracker_box, master_chef_can]
  world: [potted_meat_can]
scene:
  # box turned roughly sideways with a free corridor for the hand, shown on both sides in turn;
  # ranges in m and rad (services/sim/scenes.py, side_grasp_pour)
  sampler: side_grasp_pour
  params:
    box_x: [0.45, 0.62]
    box_abs_y: [0.06, 0.16]
    box_yaw: [0.06, 0.40]
    container_x: [0.40, 0.68]
    container_abs_y: [0.22, 0.36]
    tries: 100
eval_layout: pour
path:
  planner: grasp_and_pour
success:
  demonstration:
    - lifted: {object: cracker_box, min: 0.05}
    - tilted: {object: cracker_box, min_deg: 60.0, label: poured}
    - upright: {object: cracker_box, max_deg: 10.0}
    - above: {object: cracker_box, min_z: -0.005, label: box}
    - not_moved: {object: master_chef_can, max: 0.02, label: can}
  eval:
    - lifted: {object: cracker_box, min: 0.05}
    - upright: {object: cracker_box, max_deg: 10.0}
    - above: {object: cracker_box, min_z: -0.005, label: box}
    - not_moved: {object: master_chef_can, max: 0.02, label: can}
    - tilted_over: {object: cracker_box, over: master_chef_can, min_deg: 90.0, radius: 0.12, label: can}
  live:
    - tilted_over: {object: cracker_box, over: master_chef_can, min_deg: 90.0, radius: 0.12, label: can}
