# @package _global_
# Pose tracking on a CARMEN log (dataset=NAME) against its corrected poses.
defaults:
  - /schema/experiment/carmen@experiment
  - _self_
experiment:
  name: carmen
  # Fraction of scan gaps whose odometry is removed (seeded), to study robustness on
  # development logs; 0 = the log as recorded.
  odometry_dropout: 0.0
