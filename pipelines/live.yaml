# The causal pipeline used while recording: every output row depends only on input up to
# its own time (forward filters only, block-wise estimates from past data).
schema: 1
name: live
description: Strictly causal fusion for live display.
stages:
  # 20 Hz on both: a causal filter delays what it passes (22 ms at 10 Hz, 11 at 20 Hz), and
  # the same delay on the gyroscope keeps the orientation in step with the acceleration it
  # turns. Against 10 Hz and 15 Hz, with the kalman acc_sigma_mps2 below: UTD-MHAD 0.4-s
  # gaps 0.58x -> 0.57x hold, simulated 1-s outages (ninety sessions) 0.553x -> 0.545x,
  # 5-s losses at the end (forty) 0.83x -> 0.80x; without a still start 0.84x -> 0.85x.
  - lowpass: {acc_cutoff_hz: 20.0, gyro_cutoff_hz: 20.0, kinect_cutoff_hz: 0.0}
  # The gyro bias from a still start, applied once the start is over (or the profile).
  - calibrate: {gyro_bias: still_start, gyro_bias_samples: 100}
  # No firm gain at rest here (the default has one): without a calibration profile it pulls
  # the tilt onto the accelerometer's offset at every pause, and the forward filter then
  # carries the changed gravity leak through an outage (live outage error 0.44x -> 0.54x
  # hold). The LiveFuser streams the rule when a pipeline sets it.
  # Where the gyro bias is known (a still start, a profile) half the gain: the gyroscope
  # holds the tilt, and the hand's own acceleration pulls it less (simulated 1-s outages,
  # 90 sessions: 0.60x -> 0.57x hold; pen-down 0.78x -> 0.77x). Where the bias is learnt
  # while writing, the gain it needs.
  - madgwick: {beta_rad_per_s: 0.01, beta_gyro_known_rad_per_s: 0.005, init: accelerometer,
               gyro_bias_gain_rad_per_s2: 0.4}
  - gravity: {}
  # Fits from 1 s of data on; a fit counts only when the IMU and the Kinect saw about the same
  # amount of motion; the latency is fixed once two successive fits agree on it, fitted on
  # accelerations below 3 Hz (slow strokes such as a rectangle's show no latency above); a
  # firmer level-camera prior steadies the first fits from a second of motion. After 2
  # minutes each block's heading comes from the latest minute (the heading drifts).
  - axes: {mapping: estimate, heading_window_s: 60.0, kinect_derivative: linear,
           live_first_fit_s: 1.0, live_refit_s: 10.0, live_edge_s: 0.1, min_score: 0.5,
           min_energy_ratio: 0.7, max_energy_ratio: 1.6, live_latency_after_s: 1.0,
           live_latency_agree_s: 0.01,
           lag_fit_low_hz: 0.3, lag_fit_high_hz: 3.0, level_prior: 0.3}
  - sync: {sigma: robust, inferred_factor: 9.0}
  # Until the IMU is aligned the filter follows the Kinect closely (high coasting noise): a
  # sluggish Kinect-only track lags more than holding the last frame does. When the IMU is
  # first aligned the filter replays the time before it on the IMU (live_replay_s, 10 s),
  # so an outage soon after starts with the accelerometer bias learnt (inside simulated
  # 1-s outages, ninety sessions: 0.64x -> 0.60x hold). In an outage the track follows the
  # IMU alone for at most live_imu_only_max_s (1 s), then holds; a writing hand is held at
  # once while the filter still does not know the accelerometer bias, or while the
  # alignment fit scores below live_imu_only_min_score (0.8: a recording whose fit scored
  # 0.66 ran up to 32 cm off in its 2-s outages, held at most 5; simulated 1-s outages, ninety
  # sessions, 0.545x -> 0.542x hold; UTD-MHAD, whose arm is fast, unchanged). Where a
  # still start gave the gyro bias, the accelerometer bias walks slower: inside simulated
  # 1-s outages 0.62x -> 0.54x hold; without a still start (the gyro bias learnt while
  # writing) the walk of 0.05 is kept, a slower one cost 0.88x -> 0.94x on pen-down samples.
  # The live IMU's acceleration error is below the default's 0.5 m/s^2 (simulated words:
  # 0.06-0.12 m/s^2 per axis besides its slow part, which the bias states take, once the
  # low-pass delay is allowed for): at 0.25 the filter learns velocity and bias from more of
  # the IMU, inside simulated 1-s outages (ninety sessions) 0.570x -> 0.553x hold. Pen-down
  # samples 0.766x -> 0.775x over twenty sessions; with the 20-Hz low-pass above, 0.795x
  # -> 0.796x over eighty.
  - kalman: {model: bias, smoother: false, coast_sigma_mps2: 20.0, coast_decay_s: 0.25,
             acc_sigma_mps2: 0.25, bias_sigma_gyro_known_mps2_per_sqrt_s: 0.01}
  # Live the plane is refitted from past samples; fit_middle_share is for the live page,
  # drawn from the whole run so far as offline (with the approach and retreat in the fit,
  # the plane of simulated words seed 9 tilted until the pen lifts read as dips).
  # A fit is drawn towards level (the IMU's up) as if the writing spread 2 cm less along
  # any tilt: a line of words hardly shows how the paper tilts across it, and PCA alone
  # put simulated desks 4-15 degrees off. Causal rows' pen-down F1, simulated words
  # (seeds 0-9): 0.75 -> 0.77 (3 cm: 0.79); on a board sloping 20 degrees (0-7) 0.76 ->
  # 0.78 (3 cm: 0.78, but such a board of 20 cm is then fitted 4 degrees too level).
  - plane: {normal: fit, fit_middle_share: 0.5, live_level_m: 0.02}
  - pen: {}
