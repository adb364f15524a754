# Objects the camera cannot detect, declared with fixed poses in the robot base frame.
# They appear in every scene with source "declared" and confidence 1; the camera's points inside
# them are ignored (so they are never reported as unknown objects).
# pose: [x, y, z, qx, qy, qz, qw] in metres, object frame = bottom-face centre, z up.
objects:
  - name: ring_measurement_unit
    pose: [0.60, 0.30, 0.0, 0.0, 0.0, 0.0, 1.0]
  - name: ring_holder
    pose: [0.45, -0.25, 0.0, 0.0, 0.0, 0.0, 1.0]
