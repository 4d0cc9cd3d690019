# @package _global_
# Global localization on a Wean Hall log (no ground truth: convergence and consistency).
defaults:
  - /schema/experiment/wean@experiment
  - _self_
experiment:
  name: wean
  log: robotdata1
  num_seeds: 5
  # Particle spread (sqrt of the position covariance trace) below which a run counts as converged.
  converged_spread_m: 0.5
num_particles: 20000
recovery:
  enabled: true
sensor:
  max_range: 40.0
  laser_pose: [0.25, 0.0, 0.0]
  # Global localization over the 80 m x 80 m Wean map with sparse particles needs a
  # flatter likelihood than tracking does (chosen on robotdata1, a development log):
  # at temperature 0.3 / sigma 0.1 the seeds collapse early onto different places.
  sigma: 0.2
  temperature: 0.05
