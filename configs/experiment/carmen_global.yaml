# @package _global_
# Global localization on a CARMEN log: uniform over free space, seeds batched with vmap.
defaults:
  - /schema/experiment/carmen_global@experiment
  - _self_
experiment:
  name: carmen_global
  num_seeds: 5
num_particles: 20000
recovery:
  enabled: true
