# @package _global_
# Gradient bias of each resampler: d log Z_hat / d log q on a 1-D linear-Gaussian model
# (T = 10), the mean over num_seeds filter runs against the Kalman filter's exact value.
# See experiments/gradient_bias.py and papers/calibration/README.md, section 1.
# Types and ranges: experiments/gradient_bias.py (GradientBiasExperiment).
defaults:
  - /schema/experiment/gradient_bias@experiment
  - _self_
seed: 42                # keys the filter runs (split into num_seeds keys)
experiment:
  name: gradient_bias
  num_particles: 256
  num_seeds: 400
