action_name: SkillGraspAndPlace
explanation: Picks an object up from above and sets it onto another object.
possible_fields:
  object_to_grasp: {type: str, description: What to pick up.}
  object_to_place: {type: str, description: What to set it onto.}
object_order: [self.object_to_grasp, self.object_to_place]
