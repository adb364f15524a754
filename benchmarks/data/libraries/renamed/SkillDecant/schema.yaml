action_name: SkillDecant
explanation: Holds the source by its side over the receptacle and tips it until the contents have run
  out.
possible_fields:
  source:
    type: str
    description: Vessel with the contents, gripped at its side.
  receptacle:
    type: str
    description: Container receiving the contents.
object_order:
- self.source
- self.receptacle
