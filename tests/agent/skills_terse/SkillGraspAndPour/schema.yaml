action_name: SkillGraspAndPour
explanation: Takes an object from the side and pours what is in it into a container.
possible_fields:
  object_to_grasp: {type: str, description: What to pour from.}
  target_container: {type: str, description: The container to pour into.}
object_order: [self.object_to_grasp, self.target_container]
