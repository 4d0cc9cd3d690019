# @package _global_
# Schenderlein, Debes, Koenig & Gross (2007): visual MCL with gradient-orientation
# histograms of omnidirectional panoramas over a topological visual map (references
# ~2 m apart), under a lighting change between map and run and people occluding the
# view; against odometry alone. See experiments/schenderlein2007.py and
# papers/schenderlein2007/README.md. Sizes chosen so that the default run takes a few
# minutes on a 2-core CPU.
defaults:
  - /schema/experiment/schenderlein2007@experiment
  - _self_
num_particles: 1000           # per filter run
experiment:
  name: schenderlein2007
  # The outdoor campus (jaxloc.sim.building_world): 2 blocks of 30 m x 30 m, 60 m x 30 m
  # in all (the paper's places: 60 m x 18 m and 90 m x 35 m).
  world:
    num_regions: 2
    regions_per_row: 2
    region_size: 30.0
    buildings_per_region: 6
    building_size: [5.0, 10.0]
    building_height: [6.0, 20.0]
  camera:
    height: 32                # panorama rows (elevation +40 .. -40 degrees)
    width: 120                # panorama columns (3 degrees each)
  features:
    bins: 16                  # orientation bins (the paper: 16)
    segments: 6               # segments per panorama (the paper: 6)
  map:
    spacing: 2.0              # reference places on a 2 m lattice (the paper: >= 2 m)
    clearance: 0.5            # metres from walls
  # Test runs: seeded random drives on lanes half-way between the reference rows.
  runs: 12
  steps: 300                  # filter steps per run (150 m at the defaults)
  speed: 1.0                  # m/s
  dt: 0.5                     # s per step (one panorama each)
  tour:
    spacing: 2.0              # lane lattice (offset half a spacing from the references)
    clearance: 1.0            # metres from walls
    straight_probability: 0.6 # keep going straight at a crossing
  # Odometry: the motion model's noise plus a systematic drift (wheel-radius error and
  # a heading bias per metre driven).
  odometry:
    alphas: [0.005, 0.002, 0.005, 0.002]
    scale_error: 0.02
    heading_drift_deg_per_m: 0.3
  # The run's light differs from the map's: the sun has moved and each run has its own
  # exposure gain and colour cast (jaxloc.sim.sample_lighting), shadows in every frame.
  lighting_change:
    sun_rotation_deg: 120.0
    strength: 0.6
    num_shadows: 2
  occlusions: [0.0, 0.25, 0.5]  # fraction of the view hidden by people
  noise_std: 0.01             # camera noise of the queries
  sensor:
    temperature: 0.1          # tau of exp(-d / tau) for the k-smallest rule (hand-set)
    k: 3                      # smallest segment distances summed (the paper: 3 of 6)
    # The all-segments rule uses tau * segments / k (the same tau per summed segment).
    bandwidth: 1.0            # interpolated variant: Gaussian kernel width (m)
    num_neighbours: 4         # interpolated variant: references interpolated
  filter:
    alphas: [0.02, 0.01, 0.02, 0.01]
    init_std: [0.5, 0.5, 0.1] # around the known start (m, m, rad)
    ess_threshold: 0.5
  interpolated: true          # also run the kernel-interpolated sensor model
  rotation_estimate: true     # heading from panorama rotation against the nearest node
  # Learn tau and the rank weights of the kept segments on separate training drives.
  calibration:
    enabled: true
    # likelihood: the measurement likelihood at the known poses, normalised over
    #   candidate poses drawn around each true pose (deterministic, full batch);
    # tracking: the tracking loss through the filter with soft resampling.
    loss: likelihood
    runs: 3                   # training drives (occlusion levels cycled)
    steps: 120                # frames (filter steps) per training drive
    iterations: 100           # Adam steps
    learning_rate: 0.05
    candidates: 64            # likelihood: candidate poses per frame ...
    candidate_std: [1.0, 1.0, 0.2]  # ... drawn around the true pose (m, m, rad)
    num_particles: 200        # tracking: particles per training drive
    soft_alpha: 0.5           # tracking: soft resampling mixture weight
