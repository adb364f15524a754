# Insert-ring: the bearing ring, already in the gripper, seated in the measurement unit (5.2.3).
name: insert_ring
skill: SkillInsertRing
description: >-
  Quality inspection of a bearing ring. The skill assumes the robot is already holding the ring in
  its gripper. The robot approaches the ring measurement unit, pushes the ring into its measurement
  slot so the unit can measure it, lets go and moves away, leaving the ring inside.
fields:
  measurement_unit: The ring measurement unit that performs the quality check.
demonstrations: 6
objects:
  frames: [ring_measurement_unit]
  held: bearing_ring
scene:
  # the plate faces the robot's centre line from either side (m, rad; services/sim/scenes.py)
  sampler: ring_unit
  params:
    x: [0.48, 0.60]
    abs_y: [0.08, 0.22]
    yaw_jitter: [-0.25, 0.25]
    tries: 30
  # the ring held flat as just picked up in front of the unit (unit frame about the seat, m, rad)
  held_start: ring_pick
  held_params:
    x: [-0.24, -0.16]
    y: [-0.08, 0.08]
    z: [0.10, 0.16]
    yaw: [-1.05, 1.05]
eval_layout: ring_in_gripper
path:
  planner: insert_ring
# the three-point measurement: on the pin (a physics contact), the rim pressed against one contact
# pin and within 0.4 mm of the other, over their length (services/sim/scenes.py ring_contacts)
measure: [ring_contacts]
success:
  demonstration:
    - touching: {object: bearing_ring, other: ring_measurement_unit/pin_tip, label: ring on the pin}
    - fact: {name: min_contact_gap, max: 0.0, label: nearest contact gap}
    - fact: {name: max_contact_gap, max: 0.0004, label: farthest contact gap}
    - fact: {name: contact_depth, min: 0.005, label: over the contacts, scale: 1000.0, unit: mm}
  live:
    - seated_in:
        object: bearing_ring
        in: ring_measurement_unit
        seat: [0.020, 0.0, 0.13]
        point: [0.0, 0.0, 0.010]
        axis: x
        max_offset: 0.006
        max_axis_deg: 10.0
        label: ring
        of: unit
