"""The public models refuse wrong shapes and dtypes at trace time, with one-line messages.

Every case is a call a user can make by mistake (a pose without its heading, a scan
whose angles do not match its ranges, a control of the wrong length, an integer
particle set); each must raise a ``ValueError`` that names the argument, at trace time,
so also under ``jit`` and ``vmap``. Well-formed input keeps working under both.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import maps
from jaxloc._validation import check_shape
from jaxloc.motion import (
    LinearGaussianMotionModel,
    MissingOdometryMotionModel,
    OdometryMotionModel,
    VelocityMotionModel,
)
from jaxloc.sensors import (
    AoAModel,
    AppearanceModel,
    BeamModel,
    LaserScan,
    LikelihoodFieldModel,
    LinearGaussianSensor,
    Tempered,
    VisualMap,
    WallTextureMap,
    WallTextureModel,
    WallTextureObservation,
    beam_endpoints,
    histogram_log_likelihood,
    select_beams,
)

N, M = 5, 8
KEY = jax.random.key(0)
POSES = jnp.tile(jnp.array([[0.6, 0.5, 0.3]]), (N, 1))
ANGLES = jnp.linspace(-1.5, 1.5, M)
SCAN = LaserScan(jnp.full((M,), 0.4), ANGLES, jnp.ones((M,), bool))
CONTROL = jnp.array([0.1, 0.0, 0.05])
ANCHORS = jnp.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
POSE_NOTE = "(x, y, theta)"


def _grid(height=12, width=12):
    data = np.zeros((height, width), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return maps.OccupancyGrid.create(data, 0.1)


GRID = _grid()


def _wall_world():
    return WallTextureMap(
        start=jnp.array([[0.0, 0.0]]),
        direction=jnp.array([[1.0, 0.0]]),
        length=jnp.array([4.0]),
        strip=jnp.zeros((1, 4, 40)),
        strip_valid=jnp.ones((1, 40), bool),
        spacing=jnp.asarray(0.1),
    )


def _wall_observation(descriptors=4):
    return WallTextureObservation(
        line_angle=jnp.zeros(2),
        line_offset=jnp.ones(2),
        line_valid=jnp.ones(2, bool),
        texture_angle=jnp.zeros(1),
        texture_offset=jnp.ones(1),
        features=jnp.zeros((1, descriptors, 6)),
        column_valid=jnp.ones((1, 6), bool),
        column_along=jnp.zeros((1, 6)),
        column_ranges=jnp.ones((1, 6)),
        strength=jnp.ones(1),
        texture_valid=jnp.ones(1, bool),
    )


def _visual_map():
    rng = np.random.default_rng(0)
    return VisualMap.create(rng.uniform(0, 2, (4, 3)), rng.uniform(0, 1, (4, 12, 16)))


LF = LikelihoodFieldModel.create()
BEAM = BeamModel.create(max_range=3.0)
ODOMETRY = OdometryMotionModel.create()
VELOCITY = VelocityMotionModel.create()
LINEAR_MOTION = LinearGaussianMotionModel.create(np.eye(2), 0.1)
LINEAR_SENSOR = LinearGaussianSensor.create(np.eye(2), 0.5)
MISSING = MissingOdometryMotionModel.create(ODOMETRY)
WALL = WallTextureModel.create()

# (call, the exact message). Each call gets the one bad argument its name says.
CASES = {
    "likelihood field poses [N, 2]": (
        lambda: LF.log_likelihood(SCAN, POSES[:, :2], GRID),
        f"poses must have shape [N, 3] {POSE_NOTE}, got (5, 2)",
    ),
    "likelihood field one pose [3]": (
        lambda: LF.log_likelihood(SCAN, POSES[0], GRID),
        f"poses must have shape [N, 3] {POSE_NOTE}, got (3,)",
    ),
    "likelihood field integer poses": (
        lambda: LF.log_likelihood(SCAN, jnp.ones((N, 3), jnp.int32), GRID),
        "poses must be floating-point, got dtype int32",
    ),
    "likelihood field beam_angles [M - 1]": (
        lambda: LF.log_likelihood(LaserScan(SCAN.ranges, ANGLES[:-1], SCAN.mask), POSES, GRID),
        "observation.beam_angles must have shape [M] with M = 8 (as observation.ranges), got (7,)",
    ),
    "likelihood field float mask": (
        lambda: LF.log_likelihood(LaserScan(SCAN.ranges, ANGLES, jnp.ones(M)), POSES, GRID),
        "observation.mask must be boolean, got dtype float32",
    ),
    "likelihood field observation a tuple": (
        lambda: LF.log_likelihood((SCAN.ranges, SCAN.beam_angles, SCAN.mask), POSES, GRID),
        "observation must be a LaserScan (select_beams(ranges, beam_angles, max_beams)), got tuple",
    ),
    "likelihood field world None": (
        lambda: LF.log_likelihood(SCAN, POSES, None),
        "world must be an OccupancyGrid (OccupancyGrid.create or from_ros_yaml), got NoneType",
    ),
    "likelihood field table of another grid": (
        lambda: LF.precompute(_grid(10, 10)).log_likelihood(SCAN, POSES, GRID),
        "LikelihoodFieldModel table has shape (100,) but world is 12 x 12 cells "
        "(build it with precompute(world))",
    ),
    "likelihood field stacked grids": (
        lambda: LF.log_likelihood(
            SCAN, POSES, jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), GRID)
        ),
        "world.data must have shape [H, W], got (2, 12, 12)",
    ),
    "tempered likelihood field poses [N, 2]": (
        lambda: Tempered.create(LF).log_likelihood(SCAN, POSES[:, :2], GRID),
        f"poses must have shape [N, 3] {POSE_NOTE}, got (5, 2)",
    ),
    "beam model poses [N, 2]": (
        lambda: BEAM.log_likelihood(SCAN, POSES[:, :2], GRID),
        f"poses must have shape [N, 3] {POSE_NOTE}, got (5, 2)",
    ),
    "beam model mask [M - 1]": (
        lambda: BEAM.log_likelihood(LaserScan(SCAN.ranges, ANGLES, SCAN.mask[:-1]), POSES, GRID),
        "observation.mask must have shape [M] with M = 8 (as observation.ranges), got (7,)",
    ),
    "beam model expected_ranges poses [N, 4]": (
        lambda: BEAM.expected_ranges(jnp.ones((N, 4)), ANGLES, GRID),
        f"poses must have shape [N, 3] {POSE_NOTE}, got (5, 4)",
    ),
    "beam model z and z_star": (
        lambda: BEAM.beam_log_density(jnp.ones(3), jnp.ones(4)),
        "z and z_star must broadcast together, got shapes (3,) and (4,)",
    ),
    "beam_endpoints sensor_poses [N, 2]": (
        lambda: beam_endpoints(POSES[:, :2], SCAN.ranges, ANGLES),
        f"sensor_poses must have shape [N, 3] {POSE_NOTE}, got (5, 2)",
    ),
    "select_beams beam_angles [B - 1]": (
        lambda: select_beams(jnp.ones(10), jnp.linspace(-1, 1, 9), 4),
        "beam_angles must have shape [B] with B = 10 (as ranges), got (9,)",
    ),
    "select_beams integer ranges": (
        lambda: select_beams(jnp.ones(10, jnp.int32), jnp.linspace(-1, 1, 10), 4),
        "ranges must be floating-point, got dtype int32",
    ),
    "odometry sample poses [N, 2]": (
        lambda: ODOMETRY.sample(KEY, POSES[:, :2], CONTROL),
        f"poses must have shape [N, 3] {POSE_NOTE}, got (5, 2)",
    ),
    "odometry sample control [2]": (
        lambda: ODOMETRY.sample(KEY, POSES, CONTROL[:2]),
        "control must have shape [3] (dx, dy, dtheta), got (2,)",
    ),
    "odometry sample control [4]": (
        lambda: ODOMETRY.sample(KEY, POSES, jnp.ones(4)),
        "control must have shape [3] (dx, dy, dtheta), got (4,)",
    ),
    "odometry log_prob new_poses [N, 2]": (
        lambda: ODOMETRY.log_prob(POSES[:, :2], POSES, CONTROL),
        f"new_poses must have shape [N, 3] {POSE_NOTE}, got (5, 2)",
    ),
    "odometry log_prob poses of another N": (
        lambda: ODOMETRY.log_prob(POSES, POSES[:4], CONTROL),
        "poses must have shape [N, 3] with N = 5 (as new_poses), or [1, 3] for one start "
        "pose, got (4, 3)",
    ),
    "velocity sample control [2]": (
        lambda: VELOCITY.sample(KEY, POSES, CONTROL[:2]),
        "control must have shape [3] (v, omega, dt), got (2,)",
    ),
    "velocity log_prob poses [N, 4]": (
        lambda: VELOCITY.log_prob(POSES, jnp.ones((N, 4)), CONTROL),
        f"poses must have shape [N, 3] {POSE_NOTE}, got (5, 4)",
    ),
    "linear motion particles of another dimension": (
        lambda: LINEAR_MOTION.sample(KEY, jnp.ones((N, 3)), jnp.ones(2)),
        "particles must have shape [N, 2] (the state dimension is 2), got (5, 3)",
    ),
    "linear sensor particles of another dimension": (
        lambda: LINEAR_SENSOR.log_likelihood(jnp.ones(2), jnp.ones((N, 3))),
        "particles must have shape [N, 2] (the state dimension is 2), got (5, 3)",
    ),
    "missing odometry control without the flag": (
        lambda: MISSING.sample(KEY, POSES, CONTROL),
        "control must be a pair (increment [3], missing []) for the missing-odometry model, "
        "got an array of shape (3,)",
    ),
    "missing odometry flag per particle": (
        lambda: MISSING.sample(KEY, POSES, (CONTROL, jnp.ones(N, bool))),
        "control missing must have shape [] (one flag per step), got (5,)",
    ),
    "AoA particles [N, 2]": (
        lambda: AoAModel.create().log_likelihood(jnp.zeros(3), POSES[:, :2], ANCHORS),
        f"particles must have shape [N, 3] {POSE_NOTE}, got (5, 2)",
    ),
    "appearance integer poses": (
        lambda: AppearanceModel.create().log_likelihood(
            _visual_map().column_histograms[0], jnp.ones((N, 3), jnp.int32), _visual_map()
        ),
        "poses must be floating-point, got dtype int32",
    ),
    "histogram_log_likelihood log_temperature [2]": (
        lambda: histogram_log_likelihood(jnp.ones(5), jnp.ones(2)),
        "log_temperature must have shape [], got (2,)",
    ),
    "wall texture poses [N, 2]": (
        lambda: WALL.log_likelihood(_wall_observation(), POSES[:, :2], _wall_world()),
        f"poses must have shape [N, 3] {POSE_NOTE}, got (5, 2)",
    ),
    "wall texture descriptors of another size": (
        lambda: WALL.log_likelihood(_wall_observation(descriptors=3), POSES, _wall_world()),
        "observation.features must have shape [J, D, M] with D = 4 (as world.strip), got (1, 3, 6)",
    ),
    "raycast poses [3]": (
        lambda: maps.raycast(GRID, POSES[0], ANGLES, 3.0),
        f"poses must have shape [N, 3] {POSE_NOTE}, got (3,)",
    ),
    "raycast beam_angles [B, 1]": (
        lambda: maps.raycast(GRID, POSES, ANGLES[:, None], 3.0),
        "beam_angles must have shape [B], got (8, 1)",
    ),
    "raycast_differentiable poses [N, 2]": (
        lambda: maps.raycast_differentiable(GRID, POSES[:, :2], ANGLES, 3.0),
        f"poses must have shape [N, 3] {POSE_NOTE}, got (5, 2)",
    ),
    "raycast a bare array as the grid": (
        lambda: maps.raycast(np.asarray(GRID.data), POSES, ANGLES, 3.0),
        "grid must be an OccupancyGrid (OccupancyGrid.create or from_ros_yaml), got ndarray",
    ),
    "lookup_distance points [N, 3]": (
        lambda: maps.lookup_distance(GRID, POSES),
        "points must have shape [..., 2] (x, y), got (5, 3)",
    ),
    "world_to_grid points [N, 3]": (
        lambda: maps.world_to_grid(GRID, POSES),
        "points must have shape [..., 2] (x, y), got (5, 3)",
    ),
    "distance_field occupied [H, W, 2]": (
        lambda: maps.distance_field(jnp.zeros((5, 5, 2), bool), 0.1, 1.0),
        "distance_field occupied must have shape [H, W], got (5, 5, 2)",
    ),
    "distance_field ROS values instead of a mask": (
        lambda: maps.distance_field(GRID.data, 0.1, 1.0),
        "distance_field occupied must be boolean, got dtype int8",
    ),
    "sample_free_poses fractional num": (
        lambda: maps.sample_free_poses(KEY, GRID, 2.5),
        "sample_free_poses num must be an integer >= 0, got 2.5",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_raises_a_one_line_error_naming_the_argument(case):
    call, message = CASES[case]
    with pytest.raises(ValueError) as info:
        call()
    assert str(info.value) == message


def _first_line(info) -> str:
    """Our message (JAX appends a note on its filtered traceback under jit and vmap)."""
    return str(info.value).splitlines()[0]


def test_the_checks_run_at_trace_time_under_jit():
    with pytest.raises(ValueError) as info:
        jax.jit(LF.log_likelihood)(SCAN, POSES[:, :2], GRID)
    assert _first_line(info) == f"poses must have shape [N, 3] {POSE_NOTE}, got (5, 2)"
    with pytest.raises(ValueError) as info:
        jax.jit(ODOMETRY.sample)(KEY, POSES, CONTROL[:2])
    assert _first_line(info) == "control must have shape [3] (dx, dy, dtheta), got (2,)"


def test_under_vmap_the_checks_see_one_example():
    """A batch of particle sets ``[B, N, 3]`` mapped by vmap: each call gets ``[N, 3]``;
    a batch of ``[N, 2]`` sets is refused with the per-example shape."""
    batch = jnp.stack([POSES, POSES + 0.1])
    with pytest.raises(ValueError) as info:
        jax.vmap(LF.log_likelihood, in_axes=(None, 0, None))(SCAN, batch[..., :2], GRID)
    assert _first_line(info) == f"poses must have shape [N, 3] {POSE_NOTE}, got (5, 2)"
    controls = jnp.stack([CONTROL, 2 * CONTROL])
    with pytest.raises(ValueError) as info:
        jax.vmap(ODOMETRY.sample, in_axes=(None, None, 0))(KEY, POSES, controls[:, :2])
    assert _first_line(info) == "control must have shape [3] (dx, dy, dtheta), got (2,)"


@pytest.fixture(scope="module")
def laser_references():
    """The laser models' values for two particle sets, one call per set (no vmap)."""
    batch = jnp.stack([POSES, POSES + jnp.array([[0.2, 0.1, -0.4]])])
    table = LF.precompute(GRID)
    models = {"field": LF, "table": table, "beam": BEAM}
    return (
        batch,
        models,
        {
            name: np.stack(
                [np.asarray(jax.jit(model.log_likelihood)(SCAN, p, GRID)) for p in batch]
            )
            for name, model in models.items()
        },
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", ["field", "table", "beam"])
def test_well_formed_laser_input_works_under_jit_and_vmap(laser_references, name):
    batch, models, reference = laser_references
    model = models[name]
    vmapped = jax.jit(jax.vmap(model.log_likelihood, in_axes=(None, 0, None)))(SCAN, batch, GRID)
    np.testing.assert_allclose(np.asarray(vmapped), reference[name], rtol=1e-6, atol=1e-6)
    assert np.all(np.isfinite(reference[name]))
    # The precomputed table scores exactly as the field it caches.
    if name == "table":
        np.testing.assert_allclose(reference["table"], reference["field"], rtol=1e-5, atol=1e-5)


@pytest.mark.slow
def test_well_formed_motion_input_works_under_jit_and_vmap():
    keys = jax.random.split(KEY, 3)
    controls = jnp.stack([CONTROL, 2 * CONTROL, -CONTROL])
    for model in (ODOMETRY, VELOCITY):
        velocity_like = controls.at[:, 2].set(0.5) if model is VELOCITY else controls
        mapped = jax.jit(jax.vmap(model.sample, in_axes=(0, None, 0)))(keys, POSES, velocity_like)
        one_by_one = [
            jax.jit(model.sample)(k, POSES, u) for k, u in zip(keys, velocity_like, strict=True)
        ]
        np.testing.assert_allclose(mapped, np.stack(one_by_one), rtol=1e-6, atol=1e-6)
        # One start pose [1, 3] for all particles is the same as that pose repeated.
        log_prob = jax.jit(model.log_prob)(mapped[0], POSES[:1], velocity_like[0])
        repeated = jax.jit(model.log_prob)(mapped[0], POSES, velocity_like[0])
        np.testing.assert_allclose(log_prob, repeated, rtol=1e-6)
    flag = (CONTROL, jnp.bool_(False))
    np.testing.assert_allclose(
        jax.jit(MISSING.sample)(KEY, POSES, flag),
        jax.jit(ODOMETRY.sample)(jax.random.split(KEY)[0], POSES, CONTROL),
        rtol=1e-6,
    )


def test_check_shape_binds_named_sizes_across_arguments():
    sizes = {}
    assert check_shape("a", np.zeros((4, 2)), "N 2", sizes=sizes) == (4, 2)
    assert sizes == {"N": (4, "a")}
    assert check_shape("b", np.zeros((7, 4, 2)), "... N 2", sizes=sizes) == (7, 4, 2)
    with pytest.raises(ValueError) as info:
        check_shape("c", np.zeros(3), "N", sizes=sizes)
    assert str(info.value) == "c must have shape [N] with N = 4 (as a), got (3,)"
    # Lists and numbers are read as arrays; things that are no array are named.
    assert check_shape("d", [[1.0, 2.0]], "1 2") == (1, 2)
    assert check_shape("e", 0.5, "") == ()
    with pytest.raises(ValueError) as info:
        check_shape("f", None, "N 3")
    assert str(info.value) == "f must be an array of shape [N, 3], got NoneType"
    # A list of traced values is measured without being converted.
    shapes = []
    jax.jit(lambda a: shapes.append(check_shape("g", [a, a, a], "3")) or a)(1.0)
    assert shapes == [(3,)]


@pytest.mark.parametrize(
    "dtype, good, bad, words",
    [
        ("float", np.float32, np.int32, "floating-point"),
        ("bool", np.bool_, np.float32, "boolean"),
        ("int", np.int8, np.float32, "an integer array"),
        ("real", np.int32, np.bool_, "real numbers (integer or floating-point)"),
    ],
)
def test_check_shape_dtype_kinds(dtype, good, bad, words):
    check_shape("x", np.zeros(2, good), "2", dtype=dtype)
    with pytest.raises(ValueError) as info:
        check_shape("x", np.zeros(2, bad), "2", dtype=dtype)
    assert str(info.value) == f"x must be {words}, got dtype {np.dtype(bad)}"


def test_an_empty_scan_selects_no_beam_and_scores_zero():
    """A scan with no beams at all (B = 0) gives M masked slots, and a log-likelihood of 0
    (nothing observed), the same as a scan whose beams are all invalid."""
    scan = select_beams(jnp.zeros((0,)), jnp.zeros((0,)), 4, 0.0, 10.0)
    assert scan.ranges.shape == scan.beam_angles.shape == scan.mask.shape == (4,)
    assert not bool(scan.mask.any())
    invalid = select_beams(jnp.full((6,), jnp.nan), jnp.linspace(-1, 1, 6), 4, 0.0, 10.0)
    assert np.array_equal(np.asarray(scan.mask), np.asarray(invalid.mask))
    assert np.array_equal(np.asarray(LF.log_likelihood(scan, POSES, GRID)), np.zeros(N))


def test_calibration_entries_refuse_what_would_give_nan_or_ascent():
    """An along-wall fit with a learning rate that is not positive (Adam would climb the
    loss or stand still) and a field fit on no logs (a NaN per-beam NLL)."""
    from jaxloc import calibration

    for rate in (0.0, -0.05, "fast"):
        with pytest.raises(ValueError, match="^learning_rate must be"):
            calibration.fit_along_wall(WallTextureModel.create(), [], rate, 5)
    with pytest.raises(ValueError, match=r"^logs must hold at least one \(observations, poses"):
        calibration.fit_field_at_poses(LF, [], None, 5)
