"""Seeded, jit/vmap-able simulation: worlds, trajectories, odometry, laser scans."""

from jaxloc.sim.laser import laser_beam_angles, simulate_scans
from jaxloc.sim.panorama import (
    LightingCondition,
    PanoramaLabels,
    PanoramaScene,
    PanoramaWorld,
    add_noise,
    apply_lighting,
    building_world,
    corridor_world,
    free_grid_positions,
    free_space_mask,
    occlude,
    panorama_column_bearings,
    panorama_elevations,
    panorama_labels,
    random_lighting,
    region_of,
    render_panorama,
    render_panoramas,
    room_world,
    sample_free_positions,
    sample_lighting,
    shadow_mask,
)
from jaxloc.sim.trajectories import noisy_odometry, true_increments, waypoint_trajectory
from jaxloc.sim.worlds import IndoorWorld, corridor_grid, indoor_world

__all__ = [
    "IndoorWorld",
    "LightingCondition",
    "PanoramaLabels",
    "PanoramaScene",
    "PanoramaWorld",
    "add_noise",
    "apply_lighting",
    "building_world",
    "corridor_grid",
    "corridor_world",
    "free_grid_positions",
    "free_space_mask",
    "indoor_world",
    "laser_beam_angles",
    "noisy_odometry",
    "occlude",
    "panorama_column_bearings",
    "panorama_elevations",
    "panorama_labels",
    "random_lighting",
    "region_of",
    "render_panorama",
    "render_panoramas",
    "room_world",
    "sample_free_positions",
    "sample_lighting",
    "shadow_mask",
    "simulate_scans",
    "true_increments",
    "waypoint_trajectory",
]

# Random sensor networks with noisy pairwise ranges (network localization).
from jaxloc.sim.networks import RangeNetwork, random_network  # noqa: E402

__all__ += ["RangeNetwork", "random_network"]

# Narrowband RF channels of a twisted device (Kumar et al., "Ubicarse", MobiCom 2014).
from jaxloc.sim.rf import (  # noqa: E402
    WAVELENGTH_2_4GHZ,
    WAVELENGTH_5GHZ,
    TwistPath,
    azimuth_to,
    polar_angle_to,
    rotation_channels,
    twist_path,
)

__all__ += [
    "WAVELENGTH_2_4GHZ",
    "WAVELENGTH_5GHZ",
    "TwistPath",
    "azimuth_to",
    "polar_angle_to",
    "rotation_channels",
    "twist_path",
]

# Simulated laser runs (tour, odometry, scans) for Monte Carlo localization studies.
from jaxloc.sim.laser_world import (  # noqa: E402
    LaserTour,
    LoopRun,
    LoopTour,
    build_indoor_world,
    loop_tour,
    loop_trajectories,
    simulate_laser_tour,
    simulate_loop_run,
    steps_per_lap,
    tour_length,
)

__all__ += [
    "LaserTour",
    "LoopRun",
    "LoopTour",
    "build_indoor_world",
    "loop_tour",
    "loop_trajectories",
    "simulate_laser_tour",
    "simulate_loop_run",
    "steps_per_lap",
    "tour_length",
]

# A hand-held device twisted among Wi-Fi access points (SAR angle-of-arrival studies).
from jaxloc.sim.twisted_device import TwistDraw, TwistScene, simulate_twist  # noqa: E402

__all__ += ["TwistDraw", "TwistScene", "simulate_twist"]

# Random drives on a lane lattice; map and query views of a panorama scene.
from jaxloc.sim.tours import (  # noqa: E402
    LaneLattice,
    drifting_odometry,
    lane_drive,
    lane_drives,
    lane_lattice,
    random_tour,
    usable_moves,
)
from jaxloc.sim.views import (  # noqa: E402
    RevisitView,
    noisy_views,
    random_revisit_view,
    random_revisit_views,
    revisit_features,
    revisit_summary,
    revisit_view,
    sample_region_poses,
    turn_sun,
)

__all__ += [
    "LaneLattice",
    "RevisitView",
    "drifting_odometry",
    "lane_drive",
    "lane_drives",
    "lane_lattice",
    "noisy_views",
    "random_revisit_view",
    "random_revisit_views",
    "random_tour",
    "revisit_features",
    "revisit_summary",
    "revisit_view",
    "sample_region_poses",
    "turn_sun",
    "usable_moves",
]

# A laser and an omnicamera in a panorama world; drives along a corridor.
from jaxloc.sim.corridor_drives import centre_line_poses, weaving_drive  # noqa: E402
from jaxloc.sim.laser_camera import (  # noqa: E402
    DisplacementTrial,
    LaserCameraRig,
    displacement_trial,
)

__all__ += [
    "DisplacementTrial",
    "LaserCameraRig",
    "centre_line_poses",
    "displacement_trial",
    "weaving_drive",
]

# Place-recognition studies: revisit changes and their parts (paired ablations).
from jaxloc.sim.place_recognition import (  # noqa: E402
    RevisitChange,
    nearest_reference,
    render_views,
    revisit_ablation,
    revisit_query_views,
    revisit_record,
)

__all__ += [
    "RevisitChange",
    "nearest_reference",
    "render_views",
    "revisit_ablation",
    "revisit_query_views",
    "revisit_record",
]

# A topological visual map of a panorama scene, and drives seen again later.
from jaxloc.sim.panorama_surveys import (  # noqa: E402
    drive_lighting,
    lattice_reference_poses,
    paired_revisit_features,
    render_drive_views,
    unchanged_lighting,
)

__all__ += [
    "drive_lighting",
    "lattice_reference_poses",
    "paired_revisit_features",
    "render_drive_views",
    "unchanged_lighting",
]

# A laser-camera rig in a corridor world and the texture map of its walls.
from jaxloc.sim.corridor_rig import corridor_rig, corridor_texture_map  # noqa: E402

__all__ += ["corridor_rig", "corridor_texture_map"]

# Monte Carlo trials of the Ubicarse estimators on simulated twisted devices.
from jaxloc.sim.twist_trials import (  # noqa: E402
    DRIFT_METHODS,
    TwistEstimator,
    calibration_twist,
    calibration_twists,
    compare_drift_estimators,
    drift_twist,
    pair_channels,
    run_twist_trials,
    summarise_twist_trials,
    twist_drift_estimate,
    twist_trial,
)

__all__ += [
    "DRIFT_METHODS",
    "TwistEstimator",
    "calibration_twist",
    "calibration_twists",
    "compare_drift_estimators",
    "drift_twist",
    "pair_channels",
    "run_twist_trials",
    "summarise_twist_trials",
    "twist_drift_estimate",
    "twist_trial",
]

# A simulated omnidirectional camera: rendered panoramas, omni images and their masks.
from jaxloc.sim.omni_rig import OmniRig  # noqa: E402

__all__ += ["OmniRig"]

# Repeated drives of a laser-camera rig along known poses (drifting odometry, observations).
from jaxloc.sim.rig_drives import RigDrive, rig_drives  # noqa: E402

__all__ += ["RigDrive", "rig_drives"]
