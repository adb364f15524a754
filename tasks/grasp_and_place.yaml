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
# the skill engine's scripted demonstrations of this shape (skillweave skills synth grasp_and_place)
synthetic: place
path:
  # measured against the arm's reach and the box's physics (docs/tasks.md, the path vocabulary)
  waypoints:
    # above the box, fingers across its 72 mm side (the top grasp's yaw, folded to [0, π))
    - {name: above_box, at: cracker_box, reference: top, orientation: top_down, duration: 2.0,
       vary: [approach_height, bulge, yaw]}
    # the grasp 10 mm below the top, the pads' centre line: the depth the skill carries to every
    # object it is used on, the middle of a 20 mm bearing ring lying flat (the palm, 31 mm above,
    # clears the box's top; the pads still cover 14 mm of its sides)
    - {name: grasp, at: cracker_box, reference: top, offset: [0, 0, -0.010], duration: 1.6,
       vary: [grasp_height], gripper: close, settle: true, dwell: 0.6}
    # carried with the box's bottom 24 mm (+ half the approach variation) over the can's top, as
    # the can would stand on the table: higher, cans at the far edge of the reach were out of reach
    - {name: lift, at: cracker_box, z: {from: table, heights: {master_chef_can: 1}, grip: grasp},
       offset: [0, 0, 0.024], duration: 1.4, vary: {approach_height: 0.5}}
    # over the can, the box turned 12–35° on the way (a person carrying it does; any yaw sits on a
    # can: the box's frame is sure of the hand while grasping, of its orientation only then)
    - {name: over_can, at: master_chef_can, z: {from: lift}, orientation: top_down, yaw_of: cracker_box,
       duration: 2.0, vary: {place_offset: 1, bulge: -1, yaw: 1, carry_turn: 1}}
    # the box's bottom 6 mm over the can's top, let go
    - {at: master_chef_can, reference: top, z: {grip: grasp}, offset: [0, 0, 0.006], duration: 1.4,
       vary: [place_offset], gripper: open, settle: true, dwell: 0.5}
    - {at: over_can, offset: [0, 0, 0.05], duration: 1.0}
success:
  demonstration: &placed
    - lifted: {object: cracker_box, min: 0.05}
    - resting_on: {object: cracker_box, support: master_chef_can, max_dz: 0.01, max_dxy: 0.03, label: can}
    - upright: {object: cracker_box, max_deg: 10.0}
  eval: *placed
  live:
    - resting_on: {object: cracker_box, support: master_chef_can, max_dz: 0.01, max_dxy: 0.03, label: can}
    - upright: {object: cracker_box, max_deg: 10.0}
