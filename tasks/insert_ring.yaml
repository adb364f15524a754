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
# the skill engine's scripted demonstrations of this shape (skillweave skills synth insert_ring)
synthetic: insert
path:
  # offsets in the unit's frame about the seat (x towards the plate, z up); the side grip points
  # the gripper along the unit's +x and pinches the ring across its horizontal diameter, so the
  # palm stays behind the ring, clear of the contacts above it and the pin below it
  waypoints:
    # held still 9 s where it was picked (a person takes hold of the arm, then moves): the unit's
    # frame is unsure of the hand for the first half of the motion, sure of it in the insertion,
    # which lets another skill's grasp take the first half of a combination (docs/skills.md)
    - {at: start, orientation: start, duration: 0.3, dwell: 9.0}
    - {at: start, offset: [0, 0, 0.05], orientation: start, duration: 1.2, vary: {approach_height: 0.3}}
    # 10 cm above the approach pose, still flat in the hand (gripper down, fingers along the side
    # grip's line); the turn into the side grip happens on the way down from there, in front of the
    # unit (turned while carried, or in place up there, the wrist met joint 6's limit)
    - {at: ring_measurement_unit, reference: {point: &seat [0.020, 0.0, 0.13]}, offset: [-0.092, 0, 0.13],
       axes: object, orientation: down, yaw_deg: -90, duration: 2.6,
       vary: {approach_height: [-0.3, 0, 0.2], bulge: 1}}
    - {at: ring_measurement_unit, reference: {point: *seat}, offset: [-0.092, 0, 0.03], axes: object,
       orientation: side, duration: 2.8, vary: {approach_height: [-0.3, 0, 0.2]}}
    # the two-stage insertion: over the pin's front part in front of the contacts, press the
    # spring-loaded pin down, slip under the contacts, rise onto them, let go, back off
    - {at: ring_measurement_unit, reference: {point: *seat}, offset: [-0.022, 0, 0.013], axes: object,
       orientation: side, duration: 1.4, settle: true}
    - {at: ring_measurement_unit, reference: {point: *seat}, offset: [-0.022, 0, -0.012], axes: object,
       duration: 1.2, settle: true}
    - {at: ring_measurement_unit, reference: {point: *seat}, offset: [0, 0, -0.012], axes: object,
       duration: 1.4, settle: true}
    - {at: ring_measurement_unit, reference: {point: *seat}, offset: [0, 0, 0.001], axes: object,
       duration: 0.8, gripper: open, settle: true, dwell: 0.5}
    - {at: ring_measurement_unit, reference: {point: *seat}, offset: [-0.08, 0, 0.001], axes: object,
       duration: 1.0}
    - {at: ring_measurement_unit, reference: {point: *seat}, offset: [-0.12, 0, 0.12], axes: object,
       duration: 1.0}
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
        seat: *seat
        point: [0.0, 0.0, 0.010]
        axis: x
        max_offset: 0.006
        max_axis_deg: 10.0
        label: ring
        of: unit
