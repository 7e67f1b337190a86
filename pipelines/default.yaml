# The recommended pipeline: the thesis' stages with the weaknesses of DESIGN.md section 3
# fixed. Offline it smooths the whole session; with --mode live every stage is causal.
schema: 1
name: default
description: Recommended offline fusion (estimated alignment and latency, bias states, RTS).
stages:
  # The Kalman filter does the Kinect smoothing; a 2 Hz low-pass would round the corners.
  - lowpass: {acc_cutoff_hz: 15.0, gyro_cutoff_hz: 15.0, kinect_cutoff_hz: 0.0}
  # Gyro bias from the profile, or from a still start when there is one.
  - calibrate: {gyro_bias: still_start, gyro_bias_samples: 100}
  # Start from the tilt the accelerometer sees: no 30-s static wait. A gentle gain while
  # writing (trust the gyroscope), a firm one whenever the sensor rests (relevels it fast
  # after a flip the gyroscope could not follow).
  - madgwick: {beta_rad_per_s: 0.01, init: accelerometer, rest_beta_rad_per_s: 0.5,
               gyro_bias_gain_rad_per_s2: 0.05}
  - gravity: {}
  # IMU-earth -> Kinect rotation and the Kinect's latency, fitted to the data. The Kinect
  # track is differentiated after a band-pass (a spline through noisy 30-Hz frames invents
  # more motion than slow desk writing has: the demo's rectangle fitted 0.35 instead of 0.88).
  # In sessions over 2 minutes the heading is re-fitted minute by minute: it drifted ~100 deg
  # in a simulated half hour (outage error in the last 6 minutes 0.71x -> 0.27x hold).
  - axes: {mapping: estimate, heading_window_s: 60.0, kinect_derivative: linear}
  # The latency checked by the filter itself over candidate delays; where the motion pins
  # none down (a slowly drawn rectangle) a typical 50 ms is assumed, not none: the corners
  # then come out where they were drawn (simulated rectangles 0.8 -> 0.25 cm off the truth
  # without the Kinect's own slow error).
  - latency: {}
  # Kinect noise estimated robustly from the whole track; variance from tracking state.
  - sync: {sigma: robust, inferred_factor: 9.0}
  # [p, v, accelerometer bias] per axis, IMU-driven, jump-gated, RTS-smoothed. The IMU's
  # acceleration trusted more than the stage's defaults say (0.5 m/s^2 + 15 % of |a|, bias
  # walk 0.05): inside the bench's 1-s outages 0.177x -> 0.171x hold, UTD-MHAD's 0.4-s gaps
  # 0.665x -> 0.619x cubic, pen-down samples 0.588x -> 0.585x hold (docs/accuracy.md).
  - kalman: {model: bias, smoother: true, acc_sigma_mps2: 0.2, acc_sigma_fraction: 0.2,
             bias_sigma_mps2_per_sqrt_s: 0.03}
  # The writing from the hand's first movement to its last: the resting hand does not tilt
  # the plane, and the first and last words are in it (simulated air words, 3 words, seeds
  # 0-19: lowest pen-down F1 0.89 -> 0.96). The middle half of the session where that does
  # not pin a plane down, or for an arm drawing in the air.
  - plane: {normal: fit, fit_middle_share: 0.5}
  - pen: {}
  # The pen-down layer's slow height wander (the Kinect's slow error along the plane's
  # normal) taken out of the track; air drawing is left as it is.
  - flatten: {window_s: 1.0}
