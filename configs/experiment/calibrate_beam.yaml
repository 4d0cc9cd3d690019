# @package _global_
# Learn beam-model (and motion / likelihood-field) parameters on simulated runs whose
# "true" parameters are known: gradient descent vs the classical EM baseline.
# Types and ranges: experiments/calibration.py (CalibrateBeamExperiment).
defaults:
  - /schema/experiment/calibrate_beam@experiment
  - _self_
experiment:
  name: calibrate_beam
  world:
    rooms_per_side: 3
    room_width: 4.0
    room_depth: 4.0
    corridor_width: 2.0
    resolution: 0.05
  speed: 0.5
  dt: 0.2
  num_beams: 90
  # The parameters that generate the data (to be recovered).
  true_motion_alphas: [0.05, 0.02, 0.05, 0.02]
  true_beam:
    z_hit: 0.75
    z_short: 0.12
    z_max: 0.05
    z_rand: 0.08
    sigma_hit: 0.1
    lambda_short: 1.0
    max_range: 15.0
  # Where both estimators start (deliberately wrong).
  start_beam:
    z_hit: 0.4
    z_short: 0.2
    z_max: 0.2
    z_rand: 0.2
    sigma_hit: 0.4
    lambda_short: 3.0
    max_range: 15.0
  gd:
    steps: 600
    learning_rate: 0.05
  em:
    iterations: 500
    tol: 1.0e-7
  # Recovery criterion: within 5 % relative, or 0.01 absolute for the mixture weights.
  tolerance:
    relative: 0.05
    weight_absolute: 0.01
  # Pose tracking with the start and the learned beam model (N particles), averaged
  # over paired seeds (single runs differ by ~0.01 m from resampling alone).
  tracking_particles: 500
  tracking_seeds: 4
  # Odometry alphas learned by maximising the filter log-evidence (stop-gradient
  # resampling), the scans scored by a bilinear likelihood field (differentiable in
  # the pose, so the pathwise gradient through the particles is kept).
  motion_fit:
    enabled: true
    start_alphas: [0.3, 0.3, 0.3, 0.3]
    steps: 60
    learning_rate: 0.1
    num_particles: 128
    # The first num_steps scans, every beam_stride-th beam.
    num_steps: 100
    beam_stride: 3
    # Independent filter runs averaged per gradient step.
    batch: 2
  # End-to-end: likelihood-field sigma and weights learned by the tracking error
  # through the filter with soft resampling (alpha).
  end_to_end:
    enabled: true
    start_sigma: 0.5
    steps: 40
    learning_rate: 0.05
    num_particles: 128
    num_steps: 100
    beam_stride: 3
    alpha: 0.5
sensor:
  max_range: 15.0
max_beams: 90
