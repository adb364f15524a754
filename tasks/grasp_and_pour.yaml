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
# the skill engine's scripted demonstrations of this shape (skillweave skills synth grasp_and_pour)
synthetic: pour
path:
  # the hand always takes the same narrow face of the box in its task frame (frame: task, the
  # frame's −y: of the two equal-looking faces the canonical frame picks one, so every
  # demonstration approaches the same way in the frame the skill is learned in); the scene sampler
  # keeps the box where that face can be reached (services/sim/task_paths.py pour_reachable)
  waypoints:
    # 7 cm (+ 30 % of the approach variation) out from the face, 62 % up the box
    - {name: pre, at: cracker_box, frame: task, reference: {size: [0, 0.5, 0.62]}, offset: [0, 0.07, 0],
       axes: object, orientation: side, approach_deg: -90, duration: 2.4,
       vary: {approach_height: [0, 0.3, 0], grasp_height: 1, yaw: 1, bulge: 1}}
    # the site 25 mm in from the edge: the palm (31 mm behind it) stays clear of the box
    - {name: grasp, at: cracker_box, frame: task, reference: {size: [0, 0.5, 0.62]},
       offset: [0, -0.025, 0], axes: object, duration: 1.6, vary: [grasp_height], gripper: close,
       settle: true, dwell: 0.6}
    - {name: lift, at: grasp, z: {from: table, heights: {master_chef_can: 1, cracker_box: 0.4}},
       offset: [0, 0, 0.07], duration: 1.4, vary: {approach_height: 0.5}}
    # the hand over the can's centre (the same place in the can's frame whatever the box's yaw)
    - {name: over, at: master_chef_can, z: {from: lift}, duration: 2.0, vary: {place_offset: 1, bulge: -1}}
    # tilted 100–120° about the approach direction (past the vertical, as one empties a box); the
    # box's centre stays within ~65 mm of the can's axis
    - {at: over, offset: [0, 0, 0.02], orientation: same, yaw_of: cracker_box, frame: task,
       tilt: {axis: [0, -1, 0]}, duration: 1.8, dwell: 0.6, vary: [tilt]}
    - {at: over, orientation: same, duration: 1.6}
    - {at: lift, orientation: same, duration: 2.0}
    # lowered until the box stands (it may have slipped a little), let go, back off
    - {name: down, at: grasp, offset: [0, 0, 0.004], orientation: same, duration: 1.4, dwell: 0.4}
    - {at: down, orientation: same, duration: 0.3, gripper: open, dwell: 0.5}
    - {at: pre, offset: [0, 0, 0.004], orientation: same, duration: 1.2}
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
