action_name: SkillInsertRing
explanation: >
  Quality inspection of a bearing ring. The skill assumes the robot is already holding the ring
  in its gripper. The robot approaches the ring measurement unit, pushes the ring into its
  measurement slot so the unit can measure it, lets go and moves away, leaving the ring inside.
possible_fields:
  measurement_unit:
    type: str
    description: The ring measurement unit that performs the quality check.
object_order:
  - self.measurement_unit
