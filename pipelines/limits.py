"""Sizes no sensor, hand or Kinect comes near. A pipeline setting beyond one runs without
an error to a blank page, an alignment that fails or a scan that never ends, so the stages
refuse it (``param(..., at_most=...)``)."""

ACC_MPS2 = 1000.0  # 100 g: beyond any wrist accelerometer's range
SPEED_MPS = 100.0  # far beyond a hand's speed
KINECT_RANGE_M = 10.0  # the Kinect's depth range ends at about 8 m
LATENCY_S = 2.0  # no Kinect stream lags its IMU by seconds; each candidate costs a scan
GAIN = 10.0  # a Madgwick gain (rad/s, rad/s^2): 100 times the thesis' beta
VARIANCE_FACTOR = 1e6  # a Kinect variance multiplier beyond it leaves the frames unused
# A filter's band edge below it passes nothing a session shows (a 100-s time scale), and
# at 1e-9 Hz the Butterworth design is singular in floating point (a traceback).
MIN_CUTOFF_HZ = 0.01
WINDOW_S = 600.0  # a window over ten minutes of samples: 1e6 s ran out of memory
