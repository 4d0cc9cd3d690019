# Local parallel sweep with joblib (loky processes), one job per CPU core of this
# 2-core machine: python -m experiments.run -m hydra/launcher=local seed=0,1 ...
# Each job is a separate process with its own JAX runtime; the progress bars of
# parallel jobs interleave, so sweeps usually add progress=false.
defaults:
  - joblib

n_jobs: 2
# Print joblib's dispatch messages (0: quiet).
verbose: 0
