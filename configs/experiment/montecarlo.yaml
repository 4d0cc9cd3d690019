# @package _global_
# Monte Carlo study of global localization: `runs` independent runs (own start pose,
# trajectory, odometry noise, scans, particles and filter randomness; run r draws
# everything from fold_in(fold_in(key(seed), 1), r)) in one jitted vmap, the batch sharded over
# the local devices. Filter: augmented MCL as in the default experiment's global run.
# Sizes chosen so that the default (1,024 runs) takes a few minutes on a 2-core CPU.
# Types and ranges: experiments/montecarlo.py (MontecarloConfig, MontecarloExperiment).
defaults:
  - /schema/root/montecarlo@_here_
  - _self_
runs: 1024
num_particles: 1000   # per run, uniform over the free space at the start
max_beams: 30         # beams scored per scan (of experiment.num_beams simulated)
chunk_size: 25        # filter steps per jitted call (one progress-bar tick)
recovery:
  enabled: true
experiment:
  name: montecarlo
  # The world of the default experiment (the same generator and sizes; world key
  # fold_in(key(seed), 0)).
  world:
    rooms_per_side: 3
    room_width: 4.0
    room_depth: 4.0
    corridor_width: 2.0
    resolution: 0.05
  speed: 0.5
  dt: 0.2
  steps: 150            # filter steps per run (30 s, 15 m of the tour)
  num_beams: 61         # simulated beams per scan over 180 degrees
  true_motion_alphas: [0.02, 0.02, 0.02, 0.02]
  true_beam:
    z_hit: 0.85
    z_short: 0.08
    z_max: 0.02
    z_rand: 0.05
    sigma_hit: 0.05
    lambda_short: 0.5
    max_range: 20.0
  # Success: within both tolerances at the last step and from some step on.
  success:
    position_m: 0.5
    heading_deg: 15.0
sensor:
  max_range: 20.0
