action_name: SkillGraspAndPlace
explanation: In this skill the manipulator approaches whichever item you name, closes its fingers around
  it from above, raises it clear of the table, transports it to a second item and lowers it until it rests
  on that second item's upper surface. Afterwards the fingers release and the arm withdraws to where it
  started.
possible_fields:
  object_to_grasp:
    type: str
    description: Name of the item the manipulator closes its fingers around and raises.
  object_to_place:
    type: str
    description: Name of the item whose upper surface receives the carried item.
object_order:
- self.object_to_grasp
- self.object_to_place
