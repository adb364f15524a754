action_name: SkillTransfer
explanation: Moves an item from where it stands and deposits it resting atop the destination.
possible_fields:
  item:
    type: str
    description: Thing that gets carried.
  destination:
    type: str
    description: Surface it ends up sitting on.
object_order:
- self.item
- self.destination
