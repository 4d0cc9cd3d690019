"""Closed-form and least-squares fixes from sensor data: wall lines from laser scans
(:mod:`jaxloc.solvers.lines`), pose fixes from bearings (angles of arrival) to known
anchors (:mod:`jaxloc.solvers.bearings`; compass-convention azimuths in
:mod:`jaxloc.solvers.compass_pose`), position fixes from ranges to anchors
(:mod:`jaxloc.solvers.ranges`), whole trajectories from ranges and odometry
(:mod:`jaxloc.solvers.trajectory`) and the kernels of robust-quadrilateral network
localization (:mod:`jaxloc.solvers.quads`, and the whole network's in
:mod:`jaxloc.solvers.network`), correlative scan matching of a laser scan against a
map or earlier scans (:mod:`jaxloc.solvers.scan_matching`), NCC and CMAD matching of a
local grid against a map grid (:mod:`jaxloc.solvers.grid_matching`), and laser odometry
over a whole log (:mod:`jaxloc.solvers.laser_odometry`).

Example:
    >>> from jaxloc import solvers
    >>> beam_angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 361)
    >>> ranges = jnp.where(beam_angles > 0.1, 1.0 / jnp.sin(jnp.abs(beam_angles) + 1e-3), jnp.inf)
    >>> lines = jax.jit(solvers.fit_wall_lines)(ranges, beam_angles)  # WallLines, [K]
    >>> heading, distance = solvers.wall_heading_and_distance(lines.angle, lines.offset)
    >>> bool(lines.valid[0]), round(float(distance[0]), 2)        # a wall 1 m to the left
    (True, 1.0)
"""

# The public names are each module's __all__, imported by name (F401: re-exported here).
from jaxloc.solvers import (
    bearings,
    grid_matching,
    laser_odometry,
    lines,
    network,
    quads,
    ranges,
    scan_matching,
    trajectory,
    twist_pose,
)
from jaxloc.solvers.bearings import (  # noqa: F401
    BearingFix,
    bearing_pose_fix,
    bearing_pose_fix_candidates,
    bearing_residuals,
    bearings_from_pose,
)

# NCC and CMAD matching of a local grid against a map grid over a window of poses.
from jaxloc.solvers.grid_matching import (  # noqa: F401
    GridMatch,
    GridMatcher,
    GridScore,
    GridScores,
    ValueGrid,
    cmad,
    ncc,
    rasterize_points,
)

# Laser odometry: scan-to-scan or scan-to-local-map increments over a whole log.
from jaxloc.solvers.laser_odometry import (  # noqa: F401
    LASER_SEARCHES,
    LaserIncrements,
    LaserOdometry,
    better_matches,
    relative_pose_errors,
)
from jaxloc.solvers.lines import (  # noqa: F401
    HoughLines,
    WallLines,
    assign_inliers,
    fit_line,
    fit_wall_lines,
    hough_accumulator,
    hough_lines,
    line_residuals,
    lines_to_sensor,
    lines_to_world,
    normalize_lines,
    scan_points,
    wall_heading_and_distance,
)

# Anchor-free network localization with robust quads: host-side searches, JAX numbers.
from jaxloc.solvers.network import (  # noqa: F401
    NetworkFix,
    NetworkPlan,
    aligned_errors,
    aligned_positions,
    localize_network,
    plan_network,
    refine_positions,
    stack_plans,
)

# Robust quadrilaterals (Moore et al. 2004): the robust-triangle test, quad coordinates,
# registration of clusters.
from jaxloc.solvers.quads import (  # noqa: F401
    Registration,
    quad_coordinates,
    register_points,
    robust_quad,
    robust_triangle,
    triangle_robustness,
)

# Position fixes from ranges: two-range closed form, multilateration, robust least squares.
from jaxloc.solvers.ranges import (  # noqa: F401
    LOSSES,
    RANGE_BIASES,
    LinearFix,
    RangeFix,
    TwoRangeFix,
    gdop,
    linear_multilateration,
    nearest_solution,
    range_fix,
    range_residuals,
    third_anchor_solution,
    two_range_fix,
)

# Correlative scan matching of laser scans against a map's or earlier scans' score grid.
from jaxloc.solvers.scan_matching import (  # noqa: F401
    CorrelativeScanMatcher,
    ScanMatch,
    ScoreGrid,
    ScorePyramid,
    local_score_grid,
    map_score_grid,
    score_pyramid,
)

# Whole trajectories from ranges and odometry (batch and windowed), multi-tag pose fixes.
from jaxloc.solvers.trajectory import (  # noqa: F401
    RangeTrajectory,
    arc_increments,
    latest_ranges,
    range_trajectory,
    snapshot_fixes,
    tag_pose_fix,
    windowed_range_trajectory,
)

# Pose of a twisted two-antenna device from SAR peaks, and the static-pair baseline.
from jaxloc.solvers.twist_pose import SarPoseFix, sar_pose_fix, static_pair_pose_fix  # noqa: F401

__all__ = [
    *bearings.__all__,
    *lines.__all__,
    *twist_pose.__all__,
    *ranges.__all__,
    *trajectory.__all__,
    *quads.__all__,
    *network.__all__,
    *scan_matching.__all__,
    *grid_matching.__all__,
    *laser_odometry.__all__,
]
