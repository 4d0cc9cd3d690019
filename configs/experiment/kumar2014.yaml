# @package _global_
# Kumar, Gil, Katabi, Rus, "Ubicarse" (MobiCom 2014): a twisted 2-antenna device as a
# synthetic circular array (SAR) -> AoA to each Wi-Fi AP -> position + heading. Simulated
# library floor (2-D); see experiments/kumar2014.py and papers/kumar2014/README.md.
# Sizes chosen so that the default run takes a few minutes on a 2-core CPU.
defaults:
  - /schema/experiment/kumar2014@experiment
  - _self_
experiment:
  name: kumar2014
  floor:
    width: 40.0                # metres (x)
    height: 25.0               # metres (y)
    margin: 1.0                # devices at least this far from the walls
  access_points:               # 5 APs at known positions (the paper: 5 APs in a library)
    - [2.0, 2.0]
    - [20.0, 0.5]
    - [38.0, 3.0]
    - [36.0, 23.0]
    - [6.0, 24.0]
  radio:
    wavelength_m: 0.06         # 5 GHz Wi-Fi
    separation_m: 0.06         # antennas 1-2 (the SAR pair): separation = SAR radius (one wavelength)
    baseline_separation_m: 0.03  # antennas 1-3 (the 2-antenna baseline pair): lambda / 2, unambiguous up to front/back
    phase_offset_rad: 0.7      # hardware phase offset of antenna 2 (known after calibration)
    noise_std: 0.1             # complex noise RMS per sample (direct path amplitude 1: 20 dB SNR)
    num_paths: 4               # direct path + 3 reflections
    reflection_gain: [0.2, 0.6]
    extra_path_m: [0.5, 5.0]
    blocked_probability: 0.1   # per AP and device: direct path attenuated to blocked_gain
    blocked_gain: 0.1
  twist:
    num_snapshots: 200         # channel measurements (packets) over the twist
    duration_s: 4.0
    rotation_extent_deg: 270.0
    translation_std_m: 0.05    # hand wobble, RMS per axis
    gyro_noise_std_rad: 0.001  # random-walk increment per snapshot
    gyro_drift_rad_per_s: 0.05
  spectrum:
    azimuth_step_deg: 1.0
    num_peaks: 3               # candidates per AP for the multipath-aware fix
    min_peak_separation_deg: 15.0
    drift_azimuth_step_deg: 4.0  # coarser grid for the sharpness search (peak refined there)
    drift_range: [-0.2, 0.2]   # rad/s
    num_drifts: 41
  pose:
    residual_std_deg: 5.0      # bearing residual scale of the MAP peak combination
    # Score of leaving an AP out (its direct path blocked: no right peak at all); 4.5
    # drops an AP whose best residual is beyond ~3 residual_std. null: every AP is used.
    outlier_cost: 4.5
  num_trials: 400
  batch_size: 20               # devices per jitted batch
  sweeps:
    num_trials: 100
    rotation_extent_deg: [120.0, 180.0, 270.0, 360.0]
    num_paths: [1, 2, 4, 8]
    gyro_drift_rad_per_s: [0.0, 0.05, 0.1, 0.2]
    separation_m: [0.03, 0.06, 0.09]   # SAR pair only (lambda / 2, lambda, 1.5 lambda)
  drift_methods:               # gyroscope drift by grid search vs gradient ascent (optax), same twists
    num_trials: 100
    gyro_drift_rad_per_s: [0.0, 0.05, 0.1, 0.2]
    gradient_steps: 150        # Adam steps from drift 0
    learning_rate: 0.02        # radians of accumulated drift per step
  calibration:
    num_trials: 32             # twists with known AoA (5 APs each)
    num_eval_trials: 64        # held-out twists
    steps: 200
    learning_rate: 0.02
    separation_start_m: 0.08   # wrong start values (true: radio.separation_m)
    phase_offset_start_rad: 0.0
