action_name: SkillInsertRing
explanation: Pushes the ring held in the gripper into the measurement unit for its quality check.
possible_fields:
  measurement_unit: {type: str, description: The measurement unit.}
object_order: [self.measurement_unit]
