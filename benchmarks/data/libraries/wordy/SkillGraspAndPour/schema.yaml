action_name: SkillGraspAndPour
explanation: The manipulator clasps a vessel around its side, raises it over an open receptacle and turns
  it over so that whatever is inside flows out into the receptacle; finally it rights the vessel again
  and keeps holding it.
possible_fields:
  object_to_grasp:
    type: str
    description: Vessel whose contents flow out; it is clasped around its side.
  target_container:
    type: str
    description: Open receptacle that catches what flows out of the vessel.
object_order:
- self.object_to_grasp
- self.target_container
