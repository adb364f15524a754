action_name: SkillGaugeRing
explanation: With the ring already in hand, feeds it into the gauge's slot and leaves it there to be measured.
possible_fields:
  gauge:
    type: str
    description: Measuring station for rings.
object_order:
- self.gauge
