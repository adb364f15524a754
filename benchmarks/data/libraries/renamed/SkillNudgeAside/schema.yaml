action_name: SkillNudgeAside
explanation: Nudges an object sideways along the table with closed fingers, without lifting it, to clear
  the way.
possible_fields:
  obstacle:
    type: str
    description: Object to shove out of the way.
object_order:
- self.obstacle
