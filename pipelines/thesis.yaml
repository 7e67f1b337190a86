# The thesis as written (Le, "An Efficient Sensor Fusion Scheme for Human Hand Trajectory
# Reconstruction Using IMU and Kinect Camera"), stage by stage. Known weaknesses are kept
# on purpose: see DESIGN.md section 3 and pipelines/default.yaml for the fixes.
schema: 1
name: thesis
description: The thesis' fusion scheme exactly, including its hand-tuning.
stages:
  # Stage 1: 2nd-order Butterworth, cutoffs 6 Hz (acc), 6 Hz (gyro), 2 Hz (Kinect); run
  # forwards and backwards (zero phase: the thesis does not say; docs/pipelines.md).
  - lowpass: {acc_cutoff_hz: 6.0, gyro_cutoff_hz: 6.0, kinect_cutoff_hz: 2.0, order: 2}
  # Stage 2: a = S (v - O) from the profile (Frosio); gyro bias = mean of the first 200
  # samples, which assumes the sensor is static then.
  - calibrate: {gyro_bias: first_samples, gyro_bias_samples: 200}
  # Stage 3: Madgwick 6-DOF from the identity quaternion (the thesis waits 30 s static for
  # it to converge). Gain 0.1, Madgwick's usual value; the thesis does not print one.
  - madgwick: {beta_rad_per_s: 0.1, init: identity}
  # Stage 4: eqs. 5-6 (rotate to the IMU earth frame, subtract 1 g on z) ...
  - gravity: {}
  # ... and eqs. 7-9: x_K = -x_E, y_K = z_E, z_K = y_E; the user keeps the axes parallel.
  # (The thesis prints y_K = -z_E for an earth z pointing down; eq. 6 and Madgwick have it
  # up, where that sign would turn the Kinect's y upside down: pipelines/stages/axes.py.)
  - axes: {mapping: thesis}
  # Stage 5: zero-order hold of the 30 Hz Kinect onto the 200 Hz IMU; held and occluded
  # samples get an infinite variance. Kinect sigma from the first 200 samples. Hand-tuning
  # (Results chapter): the Kinect variance is set "much lower than the IMU's" while tracked:
  # the measured variance is scaled by 0.01.
  - sync: {sigma: first_samples, sigma_samples: 200, tracked_factor: 0.01, use_inferred: true,
           inferred_factor: 1.0}
  # Stage 6: per-axis Kalman filter x = [p, v, a], H = [[1,0,0],[0,0,1]], Q from the IMU
  # sigma (first 200 samples), R = diag(sigma_kinect^2, sigma_acc^2), x0 = [p0, 0, 0],
  # P0 = I. No smoother.
  - kalman: {model: thesis, sigma_samples: 200, smoother: false}
  # The thesis draws on the Kinect xz plane (a level desk) and has no pen detection.
  - plane: {normal: y}
