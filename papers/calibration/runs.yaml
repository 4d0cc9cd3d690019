# Runs quoted by papers/calibration/README.md (python -m experiments.report run NAME).
gradient_bias: [experiment=gradient_bias]
calibrate_beam: [experiment=calibrate_beam]
# Another draw of the simulated tour, its scans and odometry, and of every filter key.
calibrate_beam_seed1: [experiment=calibrate_beam, seed=1]
calibrate_carmen: [experiment=calibrate_carmen]
# Development logs with 93 % of their odometry removed (as much as orebro lacks): the
# missing-odometry random walk, with a zero or a constant-velocity guess, seeds 0 and 1.
dropout93_intel_walk: [experiment=carmen, dataset=intel, experiment.odometry_dropout=0.93, missing_odometry.enabled=true]
dropout93_aces_walk: [experiment=carmen, dataset=aces, experiment.odometry_dropout=0.93, missing_odometry.enabled=true]
dropout93_csail_walk: [experiment=carmen, dataset=csail, experiment.odometry_dropout=0.93, missing_odometry.enabled=true]
dropout93_intel_walk_seed1: [experiment=carmen, dataset=intel, experiment.odometry_dropout=0.93, missing_odometry.enabled=true, seed=1]
dropout93_aces_walk_seed1: [experiment=carmen, dataset=aces, experiment.odometry_dropout=0.93, missing_odometry.enabled=true, seed=1]
dropout93_csail_walk_seed1: [experiment=carmen, dataset=csail, experiment.odometry_dropout=0.93, missing_odometry.enabled=true, seed=1]
dropout93_intel_walk_cv: [experiment=carmen, dataset=intel, experiment.odometry_dropout=0.93, missing_odometry.enabled=true, missing_odometry.constant_velocity=true]
dropout93_aces_walk_cv: [experiment=carmen, dataset=aces, experiment.odometry_dropout=0.93, missing_odometry.enabled=true, missing_odometry.constant_velocity=true]
dropout93_csail_walk_cv: [experiment=carmen, dataset=csail, experiment.odometry_dropout=0.93, missing_odometry.enabled=true, missing_odometry.constant_velocity=true]
dropout93_intel_walk_cv_seed1: [experiment=carmen, dataset=intel, experiment.odometry_dropout=0.93, missing_odometry.enabled=true, missing_odometry.constant_velocity=true, seed=1]
dropout93_aces_walk_cv_seed1: [experiment=carmen, dataset=aces, experiment.odometry_dropout=0.93, missing_odometry.enabled=true, missing_odometry.constant_velocity=true, seed=1]
dropout93_csail_walk_cv_seed1: [experiment=carmen, dataset=csail, experiment.odometry_dropout=0.93, missing_odometry.enabled=true, missing_odometry.constant_velocity=true, seed=1]
