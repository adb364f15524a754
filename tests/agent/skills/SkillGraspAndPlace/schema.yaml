action_name: SkillGraspAndPlace
explanation: >
  The robot takes hold of an object from above, lifts it, carries it over another object and
  sets it down on top of that object, then opens the gripper and retreats.
possible_fields:
  object_to_grasp:
    type: str
    description: The detected object the robot picks up from above.
  object_to_place:
    type: str
    description: The detected object where the grasped object is put down on top.
object_order:
  - self.object_to_grasp
  - self.object_to_place
