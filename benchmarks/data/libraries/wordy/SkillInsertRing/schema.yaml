action_name: SkillInsertRing
explanation: 'Quality control step for a bearing ring. Precondition: the ring is already held between
  the fingers. The arm travels to the ring gauging station, slides the ring into the station''s opening
  and releases it there so the station can gauge its dimensions, then backs off.'
possible_fields:
  measurement_unit:
    type: str
    description: The gauging station that checks the ring's dimensions.
object_order:
- self.measurement_unit
