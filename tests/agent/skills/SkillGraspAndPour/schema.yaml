action_name: SkillGraspAndPour
explanation: >
  The robot grasps an object from the side, brings it above a container and tilts it so that
  its contents pour into the container, then turns it upright again.
possible_fields:
  object_to_grasp:
    type: str
    description: The detected object whose contents are poured; it is grasped from the side.
  target_container:
    type: str
    description: The detected container the contents are poured into.
object_order:
  - self.object_to_grasp
  - self.target_container
