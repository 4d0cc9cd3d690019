# @package _global_
# Pose tracking on a CARMEN log (dataset=NAME) against its corrected poses.
experiment:
  name: carmen
