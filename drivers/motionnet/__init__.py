"""MotionNet wrist IMU: wire protocol v1 (DESIGN.md section 6) and its serial / HID drivers."""
