# @package _global_
# Robust quadrilaterals against plain trilateration (Moore, Leonard, Rus and Teller,
# SenSys 2004): anchor-free localization of random range networks at several range
# noise levels. See experiments/moore2004.py and papers/moore2004/README.md.
# Types and ranges: experiments/moore2004.py (Moore2004Experiment).
defaults:
  - /schema/experiment/moore2004@experiment
  - _self_
seed: 0                  # keys the networks (the same layouts at every noise level)
experiment:
  name: moore2004
  num_networks: 30
  num_nodes: 100
  side_cm: 1330.0        # a square this wide gives a mean degree of about 17
  max_range_cm: 350.0
  noise_cm: [1, 3, 5]    # sigma_d of the robust-quad conditions
  plain_noise_cm: 5.0    # sigma_d of plain trilateration (no robustness test)
  d_min_sigmas: 3.0      # d_min = 3 sigma_d
  iterations: 10         # Gauss-Newton steps of each trilateration
  refine_iterations: 0   # Phase II Levenberg-Marquardt steps per cluster (0: none)
