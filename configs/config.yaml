# jaxloc experiments: `python -m experiments.run [experiment=NAME] [key=value ...]`.
# Top-level overrides (a contract): seed, num_particles, max_beams, dataset.
# Types and ranges: the schemas of experiments/config.py (schema/config) and of each
# experiment (schema/experiment/NAME, listed in configs/experiment/NAME.yaml).
defaults:
  - schema/config
  - _self_
  - experiment: default

seed: 0
num_particles: 2000
max_beams: 60
dataset: intel
# Where ../shared/data lives; null = next to the project root.
data_root: null
progress: true
chunk_size: 100
# Particle snapshots in the plots, every this many steps (0: none).
snapshot_every: 200

motion:
  _target_: jaxloc.motion.OdometryMotionModel.create
  alphas: [0.05, 0.05, 0.05, 0.05]

# Scan gaps without any odometry reading (CarmenLog.odometry_missing): a random walk
# of this std (m, m, rad) per step instead of "stood still".
missing_odometry:
  enabled: false
  # Chosen on intel with 50 % of its odometry removed (the robot moves ~0.7 m and
  # ~0.4 rad between scans there).
  walk_std: [0.5, 0.5, 0.6]
  # Guess a missing increment as the last one read (else zero).
  constant_velocity: false

sensor:
  _target_: jaxloc.sensors.LikelihoodFieldModel.create
  z_hit: 0.95
  z_rand: 0.05
  sigma: 0.1
  max_range: 40.0
  min_range: 0.05
  # 1/k tempering for correlated beams (tuned on the development logs intel, aces, csail).
  temperature: 0.3

filter:
  resampler: systematic
  ess_threshold: 0.5
  # Initial spread around the start pose for pose tracking (metres, radians).
  init_std: [0.1, 0.1, 0.05]

recovery:
  enabled: false
  alpha_slow: 0.001
  alpha_fast: 0.1
  # Ceiling on the injected fraction per resampling (1.0: Prob. Rob. table 8.3 as printed).
  max_injection: 0.2

kld:
  enabled: false
  epsilon: 0.05
  delta: 0.01
  bin_size: [0.5, 0.5, 0.1745]
  min_particles: 500

hydra:
  job:
    chdir: false
  run:
    dir: outputs/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${experiment.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
