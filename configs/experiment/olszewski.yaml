# @package _global_
# Olszewski, Siemiatkowska et al.: laser wall lines + omnicamera wall texture (DCT) give
# the displacement along a corridor wall that a laser alone cannot observe. Simulated
# 30 x 2 m corridor; see experiments/olszewski.py and papers/olszewski/README.md.
# Sizes chosen so that the default run takes a few minutes on a 2-core CPU.
defaults:
  - /schema/experiment/olszewski@experiment
  - _self_
experiment:
  name: olszewski
  corridor:
    length: 30.0
    width: 2.0
    contrast: 1.0              # texture contrast of doors and posters (0 = plain walls)
    door_probability: 0.35
    poster_probability: 0.35
    plain_length: [0.5, 2.5]   # metres of plain wall between features
  camera:                      # rendered panorama (grey), rows linear in elevation
    height: 48
    width: 512                 # 0.7 degrees per column
    elevation_max_deg: 40.0
    elevation_min_deg: 40.0
    noise_std: 0.02            # camera noise per pixel (intensity in [0, 1])
  window:                      # wall image (inverse perspective) and DCT features
    width_m: 3.2
    num_columns: 64            # 5 cm per column
    num_rows: 16
    height_range_m: [-0.4, 0.4]  # relative to the camera (1 m above the floor)
    num_coefficients: 8        # the paper keeps 8 DCT coefficients
  laser:                       # a 240-degree, 4 m scanner (Hokuyo URG-04LX class)
    num_beams: 241
    field_of_view_deg: 240.0
    max_range: 4.0
    sigma: 0.01                # range noise (m)
    resolution: 0.02           # occupancy grid cell for ray casting (m)
    max_lines: 4
    min_points: 10
    inlier_threshold: 0.05
  displacement:                # (a) matcher accuracy
    distances: [0.5, 1.0, 1.5] # distance to the wall (the paper's three)
    contrasts: [0.0, 0.1, 0.3, 1.0]
    contrast_distance: 1.0
    num_pairs: 64
    max_displacement: 0.5      # |true displacement| <= 0.5 m
    heading_std_deg: 3.0
    max_shift: 16              # columns (0.8 m)
    min_distinctness: 0.4
  run:                         # (b) corridor drive
    start_x: 1.5
    end_x: 25.5                # > laser max_range before the far end wall
    weave: [0.6, 1.4]          # y of the weaving drive (wall distances 0.6-1.4 m)
    num_weaves: 4
    speed: 0.5
    dt: 0.4                    # 0.2 m per step
    odometry_alphas: [0.01, 0.01, 0.01, 0.01]   # true odometry noise
    odometry_scale_error: 0.02                  # wheel-scale error (2 %)
    filter_alphas: [0.02, 0.02, 0.02, 0.02]     # the filter's motion model
    init_std: [0.05, 0.05, 0.02]
    num_particles: 500
    num_runs: 3
    mapping_step: 0.25         # mapping run along the centre line, every 0.25 m
  model:                       # WallTextureModel (readable values)
    angle_std_deg: 2.0
    offset_std: 0.03
    line_outlier: 0.05
    temperature: 0.05          # energy scale of the texture likelihood (before calibration)
    range_weight: 1.0          # a_m = 1 + beta R_m^2 (the paper: beta = 1)
    texture_outlier: 0.05
    min_texture_strength: 0.03 # below: "no measurement" (camera noise alone ~0.014)
    num_texture_walls: 2
    max_texture_distance: 2.5
  calibration:                 # (c) on other corridors
    num_runs: 2
    steps: 100
    learning_rate: 0.05
    num_candidates: 41
    candidate_range_m: 1.0
