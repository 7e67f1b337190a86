# The bundled default profile: the identity calibration for any board ("*").
schema_version: 1
name: default
description: identity calibration (no offset, unit scale, no gyro bias)
devices:
  "*":
    - date: "2026-01-01T00:00:00Z"
      model: identity
      poses: 0
      accelerometer:
        offset_g: [0.0, 0.0, 0.0]
        scale: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
      gyroscope:
        bias_dps: [0.0, 0.0, 0.0]
