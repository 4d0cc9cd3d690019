# @package _global_
# UWB localization on real data: per-epoch fixes, a particle filter and a batch smoother
# against the ground truth. dataset=librsf (libRSF: Indoor_UWB for split=dev, the
# pseudoranges of Ranging_UWB for split=eval) or dataset=lias (LIAS planar: the five
# static poses for split=dev, the dynamic run for split=eval). Every setting was chosen
# on the development split (Ranging_UWB's, which has none, from its README); split=eval
# is reported once. See experiments/uwb.py and papers/uwb/README.md.
# Types and ranges: experiments/uwb.py (UwbConfig).
defaults:
  - /schema/root/uwb@_here_
  - _self_
dataset: librsf              # librsf | lias
split: dev                   # dev | eval
num_particles: 8000
experiment:
  name: uwb
  librsf:                    # Indoor_UWB: 4 anchors, one range per 0.128 s epoch, wheels
    default_method: smoother # the best of the three on this (development) log
    speed_std: 1.0           # unused: the wheels move the filter
    dev_stride: 1
    eval_stride: 1
    model:                   # learned on the other half of the run (see experiments/uwb.py)
      range_std: 0.1         # starting values of the fit
      outlier_weight: 0.05
      max_range: 10.0        # outliers uniform on [0, max_range] (m)
      per_link: false        # one offset for all anchors (per anchor overfits half a run)
      steps: 800
      learning_rate: 0.02
      train_stride: 1
    snapshot:
      max_age: 3             # one range per epoch, cycling through 4 anchors
      loss: huber
      loss_scale: 0.1
    pf:
      velocity_alphas: [0.01, 0.005, 0.01, 0.02, 0.005, 0.005]
      ess_threshold: 0.5
    smoother:                # the whole run at once, its own range offset and scale
      window: null
      bias: both
      loss: huber
      loss_scale: 0.1
      range_std: 0.05
      odometry_std: [0.01, 0.01, 0.02]   # per 0.128 s step: x, y (m), theta (rad)
      iterations: 40
  ranging:                   # Ranging_UWB: pseudoranges to 11 modules, no odometry
    default_method: smoother # as on Indoor_UWB
    speed_std: 1.0           # a walking pace (m/s) for the random walk
    dev_stride: 1
    eval_stride: 1
    model:
      range_std: 0.2         # the pseudorange noise: the file's variances reach 0.04 m^2
      outlier_weight: 0.05   # (unused: pseudoranges have no range model to learn here)
      max_range: 30.0
      per_link: false
      steps: 1
      learning_rate: 0.01
      train_stride: 1
    snapshot:
      max_age: 0             # every epoch ranges most modules at once
      loss: huber
      loss_scale: 0.2
    pf:
      velocity_alphas: [0.01, 0.005, 0.01, 0.02, 0.005, 0.005]
      ess_threshold: 0.5
    smoother:                # windows of the random walk, the clock taken out per epoch
      window: 40
      bias: none
      loss: huber
      loss_scale: 0.2
      range_std: 0.2
      odometry_std: [0.01, 0.01, 0.02]   # unused without odometry
      iterations: 20
  lias:                      # 8 anchors x 3 tags at about 100 Hz, no odometry
    default_method: smoother # the best of the three on the static poses
    speed_std: 1.0           # the trolley drives at about 0.5 m/s
    dev_stride: 10           # every 10th of the static runs' 100 Hz epochs
    eval_stride: 1           # every epoch of the dynamic run
    model:                   # learned at the static poses (never the scored one)
      range_std: 0.05
      outlier_weight: 0.02
      max_range: 15.0
      per_link: true         # one offset per anchor-tag link, one scale for all
      steps: 1000
      learning_rate: 0.01
      train_stride: 10
    snapshot:
      max_age: 0             # every epoch ranges all 24 links
      loss: huber
      loss_scale: 0.1
    pf:
      velocity_alphas: [0.01, 0.005, 0.01, 0.02, 0.005, 0.005]
      ess_threshold: 0.5
    smoother:
      window: 40             # epochs per window, half a window apart
      bias: none             # the ranges corrected by the learned per-link model
      loss: huber
      loss_scale: 0.1
      range_std: 0.05
      odometry_std: [0.01, 0.01, 0.01]   # unused without odometry
      iterations: 10
