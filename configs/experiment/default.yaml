# @package _global_
# Simulated indoor world: pose tracking, then global localization over several seeds.
defaults:
  - /schema/experiment/default@experiment
  - _self_
experiment:
  name: default
  world:
    rooms_per_side: 3
    room_width: 4.0
    room_depth: 4.0
    corridor_width: 2.0
    resolution: 0.05
  speed: 0.5
  dt: 0.2
  num_beams: 181
  # The "true" models that generate the data.
  true_motion_alphas: [0.02, 0.02, 0.02, 0.02]
  true_beam:
    z_hit: 0.85
    z_short: 0.08
    z_max: 0.02
    z_rand: 0.05
    sigma_hit: 0.05
    lambda_short: 0.5
    max_range: 20.0
  global_seeds: 4
  global_num_particles: 8000
sensor:
  max_range: 20.0
