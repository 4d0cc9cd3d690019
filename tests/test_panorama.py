"""Synthetic panoramas: analytic geometry, the column/row conventions, rotation as a
column shift, batching, image changes, world builders and input checks."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import sim
from jaxloc.sim import panorama as pn

H, W = 24, 96
E_MAX, E_MIN = 40.0, 40.0
STEP = math.radians(E_MAX + E_MIN) / H
CAMERA_HEIGHT = 1.2
WALL = (0.8, 0.2, 0.1)
GROUND = (0.1, 0.6, 0.2)
HORIZON = (0.5, 0.5, 0.9)


def make_world(segments, heights, colours=None, **kwargs):
    """Walls of one colour, a uniform sky, a plain ground, no shading or haze."""
    settings = dict(
        ground_colour=GROUND,
        sky_horizon=HORIZON,
        sky_zenith=HORIZON,
        camera_height=CAMERA_HEIGHT,
    )
    settings.update(kwargs)
    count = np.asarray(segments).shape[0]
    colours = np.tile(WALL, (count, 1)) if colours is None else colours
    return pn.PanoramaWorld.create(segments, heights, colours, **settings)


def render(world, pose, **kwargs):
    return np.asarray(pn.render_panorama(world, jnp.asarray(pose, jnp.float32), H, W, **kwargs))


def row_of(elevation):
    """Continuous row coordinate of an elevation: row centres at integers."""
    return (math.radians(E_MAX) - elevation) / STEP - 0.5


def column_of(bearing):
    return int(round((bearing % (2 * math.pi)) / (2 * math.pi) * W)) % W


@pytest.fixture(scope="module")
def campus():
    return pn.building_world(jax.random.key(0), num_regions=2, regions_per_row=2)


# --------------------------------------------------------------------------- geometry


def test_helpers_follow_the_conventions():
    bearings = np.asarray(pn.panorama_column_bearings(W))
    np.testing.assert_allclose(bearings, 2 * np.pi * np.arange(W) / W, atol=1e-6)
    elevations = np.asarray(pn.panorama_elevations(H, E_MAX, E_MIN))
    expected = math.radians(E_MAX) - (np.arange(H) + 0.5) * STEP
    np.testing.assert_allclose(elevations, expected, atol=1e-6)
    assert elevations[0] > 0 > elevations[-1]  # row 0 is the top


@pytest.mark.parametrize("distance", [2.0, 4.0, 7.0])
def test_wall_straight_ahead_matches_the_analytic_edges(distance):
    wall_height = 3.0
    world = make_world([[distance, -10.0, distance, 10.0]], wall_height)
    image = render(world, [0.0, 0.0, 0.0])
    labels = pn.panorama_labels(world, jnp.zeros(3), H, W)
    is_wall = np.all(np.isclose(image, WALL, atol=1e-6), axis=-1)  # [H, W]
    column = is_wall[:, 0]
    assert column.any()
    top = math.atan((wall_height - CAMERA_HEIGHT) / distance)
    bottom = math.atan(-CAMERA_HEIGHT / distance)
    rows = np.flatnonzero(column)
    assert np.array_equal(rows, np.arange(rows[0], rows[-1] + 1))  # one contiguous run
    # First wall row: the first row centre at or below the top edge (within a pixel).
    assert abs(rows[0] - math.ceil(row_of(top))) <= 1
    if bottom > -math.radians(E_MIN):
        assert abs(rows[-1] - math.floor(row_of(bottom))) <= 1
        np.testing.assert_allclose(image[-1, 0], GROUND, atol=1e-6)  # ground below
    if top < math.radians(E_MAX):
        np.testing.assert_allclose(image[0, 0], HORIZON, atol=1e-6)  # sky above
    # The distance of a wall pixel is the ray length to the wall, d / cos(phi).
    np.testing.assert_allclose(np.asarray(labels.distance)[rows, 0], distance, rtol=1e-5)
    assert np.all(np.asarray(labels.segment)[rows, 0] == 0)
    # Behind the robot there is no wall: sky above the horizon, ground below.
    behind = W // 2
    assert not is_wall[:, behind].any()
    np.testing.assert_allclose(image[: H // 2, behind], np.tile(HORIZON, (H // 2, 1)), atol=1e-6)
    np.testing.assert_allclose(image[H // 2 :, behind], np.tile(GROUND, (H // 2, 1)), atol=1e-6)
    # The wall spans bearings |phi| <= atan(10 / d) at the horizon rows.
    horizon_row = H // 2 - 1
    half_span = math.atan(10.0 / distance)
    phi = (np.arange(W) * 2 * np.pi / W + np.pi) % (2 * np.pi) - np.pi
    clear = np.abs(np.abs(phi) - half_span) > 2 * np.pi / W
    np.testing.assert_array_equal(is_wall[horizon_row, clear], np.abs(phi[clear]) < half_span)


def test_ground_distance_is_camera_height_over_tan_depression():
    world = make_world([[50.0, -1.0, 50.0, 1.0]], 1.0)
    labels = pn.panorama_labels(world, jnp.array([0.0, 0.0, 0.3]), H, W)
    elevations = np.asarray(pn.panorama_elevations(H, E_MAX, E_MIN))
    below = elevations < 0
    column = W // 2
    assert np.all(np.asarray(labels.segment)[below, column] == -2)
    assert np.all(np.asarray(labels.segment)[~below, column] == -1)
    np.testing.assert_allclose(
        np.asarray(labels.distance)[below, column],
        CAMERA_HEIGHT / np.tan(-elevations[below]),
        rtol=1e-5,
    )
    assert np.all(np.isinf(np.asarray(labels.distance)[~below, column]))


@pytest.mark.parametrize("side, expected", [(1.0, W // 4), (-1.0, 3 * W // 4)])
def test_a_wall_on_the_left_is_at_a_quarter_turn(side, expected):
    world = make_world([[-10.0, 3.0 * side, 10.0, 3.0 * side]], 2.5)
    labels = np.asarray(pn.panorama_labels(world, jnp.zeros(3), H, W).segment)
    horizon_row = H // 2
    assert labels[horizon_row, expected] == 0
    assert labels[horizon_row, (expected + W // 2) % W] == -2  # the other side is open
    # The same wall seen from a robot turned left by 90 degrees is straight ahead (+y).
    turned = np.asarray(pn.panorama_labels(world, jnp.array([0.0, 0.0, side * np.pi / 2]), H, W))
    assert turned[0][horizon_row, 0] == 0


def test_texture_coordinates_run_along_the_wall_and_up_from_its_bottom():
    # Two texels along (dark where u < 5 m, i.e. y < 0 right of the robot) and two up
    # (darker on the lower half, below 1.5 m of a 3 m tile).
    texture = np.ones((1, 2, 2, 3))
    texture[0, :, 0] *= 0.2
    texture[0, 1, :] *= 0.5
    world = make_world([[4.0, -5.0, 4.0, 5.0]], 3.0, textures=texture, texture_sizes=[[10.0, 3.0]])
    image = render(world, [0.0, 0.0, 0.0])[..., 0]
    upper = int(math.ceil(row_of(math.atan((2.9 - CAMERA_HEIGHT) / 4.0))))
    lower = int(math.floor(row_of(math.atan((0.1 - CAMERA_HEIGHT) / 4.0))))
    left, right = 3, W - 3  # bearings +11 and -11 degrees
    np.testing.assert_allclose(image[upper, left], WALL[0], rtol=1e-5)
    np.testing.assert_allclose(image[upper, right], WALL[0] * 0.2, rtol=1e-5)
    np.testing.assert_allclose(image[lower, left], WALL[0] * 0.5, rtol=1e-5)
    np.testing.assert_allclose(image[lower, right], WALL[0] * 0.1, rtol=1e-5)


def test_a_low_wall_hides_only_the_lower_part_of_a_tall_one():
    world = make_world([[3.0, -5.0, 3.0, 5.0], [6.0, -5.0, 6.0, 5.0]], [0.5, 4.0])
    segment = np.asarray(pn.panorama_labels(world, jnp.zeros(3), H, W).segment)[:, 0]
    low_top = row_of(math.atan((0.5 - CAMERA_HEIGHT) / 3.0))
    tall_top = row_of(math.atan((4.0 - CAMERA_HEIGHT) / 6.0))
    rows = np.arange(H)
    np.testing.assert_array_equal(segment[(rows > tall_top + 0.5) & (rows < low_top - 0.5)], 1)
    low_bottom = row_of(math.atan(-CAMERA_HEIGHT / 3.0))
    np.testing.assert_array_equal(segment[(rows > low_top + 0.5) & (rows < low_bottom - 0.5)], 0)
    np.testing.assert_array_equal(segment[rows > low_bottom + 0.5], -2)
    # With one layer the tall wall's visible part above the low one becomes sky.
    single = np.asarray(pn.panorama_labels(world, jnp.zeros(3), H, W, max_layers=1).segment)
    assert not np.any(single[:, 0] == 1)


def test_sun_shading_and_haze():
    segments = [[4.0, -10.0, 4.0, 10.0]]  # the visible face looks along -x
    lit = make_world(segments, 3.0, sun_direction=(-1.0, 0.0), ambient=0.3)
    unlit = make_world(segments, 3.0, sun_direction=(1.0, 0.0), ambient=0.3)
    row = H // 2
    np.testing.assert_allclose(render(lit, [0, 0, 0])[row, 0], WALL, atol=1e-6)
    np.testing.assert_allclose(render(unlit, [0, 0, 0])[row, 0], 0.3 * np.array(WALL), atol=1e-6)
    hazy = make_world(segments, 3.0, haze=0.1)
    keep = math.exp(-0.1 * 4.0)
    expected = keep * np.array(WALL) + (1 - keep) * np.array(HORIZON)
    np.testing.assert_allclose(render(hazy, [0, 0, 0])[row, 0], expected, atol=1e-6)


def test_turning_left_by_k_columns_rolls_the_panorama_left(campus):
    # Column j of the turned robot looks along theta + 2 pi k / W + phi_j, the bearing of
    # column j + k before the turn: P'[:, j] = P[:, j + k] = roll(P, -k).
    world = campus.world
    pose = np.array([12.3, 7.9, 0.4])
    base = render(world, pose)
    for k in (1, 7, W - 5):
        turned = render(world, pose + np.array([0.0, 0.0, 2 * np.pi * k / W]))
        different = np.any(np.abs(turned - np.roll(base, -k, axis=1)) > 1e-5, axis=-1)
        assert different.sum() == 0, (k, np.argwhere(different))
    assert not np.allclose(base, np.roll(base, -1, axis=1))


@pytest.mark.slow
def test_jit_and_vmap_equal_single_calls(campus):
    world = campus.world
    xy = pn.sample_free_positions(jax.random.key(3), campus, 5, clearance=1.0)
    poses = jnp.concatenate([xy, jnp.linspace(-3.0, 3.0, 5)[:, None]], axis=1)
    single = np.stack([render(world, pose) for pose in poses])
    batched = np.asarray(pn.render_panoramas(world, poses, H, W))
    chunked = np.asarray(pn.render_panoramas(world, poses, H, W, batch_size=2))
    jitted = jax.jit(lambda w, p: pn.render_panorama(w, p, H, W))
    mapped = np.asarray(jax.vmap(jitted, in_axes=(None, 0))(world, poses))
    assert batched.shape == (5, H, W, 3) and batched.dtype == np.float32
    for other in (batched, chunked, mapped, np.asarray(jitted(world, poses[2]))[None]):
        reference = single if other.shape[0] == 5 else single[2:3]
        np.testing.assert_allclose(other, reference, atol=1e-5)
    assert 0.0 <= batched.min() and batched.max() <= 1.0


def test_gradient_with_respect_to_colours_counts_the_pixels_of_each_wall():
    # Untextured, unshaded, unhazed: the image is linear in the wall colours, and
    # d sum(image[..., c]) / d colours[s, c] is the number of pixels that show wall s.
    world = make_world([[4.0, -2.0, 4.0, 2.0], [-3.0, -5.0, -3.0, 5.0]], [2.0, 3.0])
    pose = jnp.array([0.0, 0.0, 0.2])

    def total(colours):
        return jnp.sum(pn.render_panorama(world.replace(colours=colours), pose, H, W))

    gradient = np.asarray(jax.grad(total)(world.colours))
    segment = np.asarray(pn.panorama_labels(world, pose, H, W).segment)
    counts = np.array([(segment == s).sum() for s in range(2)], dtype=np.float32)
    assert np.all(counts > 0)
    np.testing.assert_allclose(gradient, np.repeat(counts[:, None], 3, axis=1))


# --------------------------------------------------------------------------- image changes


def test_gain_cast_and_shadows():
    image = jax.random.uniform(jax.random.key(0), (H, W, 3), maxval=0.5)
    key = jax.random.key(1)
    brighter = pn.apply_lighting(key, image, gain=1.6)
    np.testing.assert_allclose(brighter, 1.6 * image, rtol=1e-6)
    saturated = pn.apply_lighting(key, image + 0.45, gain=2.0)
    assert float(saturated.max()) == 1.0
    cast = pn.apply_lighting(key, image, cast=(1.2, 1.0, 0.5))
    np.testing.assert_allclose(cast, np.asarray(image) * np.array([1.2, 1.0, 0.5]), rtol=1e-6)
    shadowed = pn.apply_lighting(key, image, shadow_strength=0.5)
    mask = np.asarray(pn.shadow_mask(key, H, W))
    assert 0 < mask.mean() < 1
    expected = np.where(mask[..., None], 0.5 * np.asarray(image), np.asarray(image))
    np.testing.assert_allclose(shadowed, expected, rtol=1e-6)
    # Each shadow reaches the bottom row: a column in shadow stays in shadow below.
    assert np.all(mask[1:] >= mask[:-1])


def test_sampled_lighting():
    none = pn.sample_lighting(jax.random.key(0), strength=0.0)
    assert float(none.gain) == 1.0 and float(none.shadow_strength) == 0.0
    np.testing.assert_allclose(none.cast, 1.0)
    conditions = jax.vmap(lambda k: pn.sample_lighting(k, 1.0))(
        jax.random.split(jax.random.key(1), 200)
    )
    assert 0.5 <= float(conditions.gain.min()) < 0.7 and 1.4 < float(conditions.gain.max()) <= 2.0
    np.testing.assert_allclose(np.prod(conditions.cast, axis=1), 1.0, rtol=1e-5)
    image = jnp.full((H, W, 3), 0.3)
    a = pn.random_lighting(jax.random.key(2), image, 0.5)
    np.testing.assert_array_equal(a, pn.random_lighting(jax.random.key(2), image, 0.5))
    assert not np.allclose(a, pn.random_lighting(jax.random.key(3), image, 0.5))


@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.25, 0.5])
def test_occlusion_covers_the_requested_fraction_of_columns(fraction):
    image = jnp.full((H, W, 3), 0.7)
    strip = 4
    occluded, mask = pn.occlude(jax.random.key(5), image, fraction, strip_width=strip)
    mask = np.asarray(mask)
    columns = mask.any(axis=0)
    assert abs(columns.sum() - fraction * W) <= strip / 2
    # People stand on the ground: an occluded column is covered from some row down.
    assert np.all(mask[-1] == columns) and np.all(mask[1:] >= mask[:-1])
    unchanged = np.all(np.asarray(occluded) == 0.7, axis=-1)
    assert np.all(unchanged[~mask])
    again, mask_again = pn.occlude(jax.random.key(5), image, fraction, strip_width=strip)
    np.testing.assert_array_equal(again, occluded)
    np.testing.assert_array_equal(mask_again, mask)
    if fraction > 0:
        _, other = pn.occlude(jax.random.key(6), image, fraction, strip_width=strip)
        assert not np.array_equal(np.asarray(other), mask)


def test_occlusion_under_jit_with_a_traced_fraction():
    image = jnp.full((H, W, 3), 0.7)
    run = jax.jit(lambda key, f: pn.occlude(key, image, f)[1])
    for fraction in (0.2, 0.4):
        counts = run(jax.random.key(0), fraction).any(axis=0).sum()
        assert abs(int(counts) - fraction * W) <= W / 24 / 2


def test_noise():
    image = jnp.full((64, 64, 3), 0.5)
    noisy = pn.add_noise(jax.random.key(0), image, 0.05)
    assert abs(float(jnp.std(noisy - image)) - 0.05) < 0.003
    np.testing.assert_array_equal(noisy, pn.add_noise(jax.random.key(0), image, 0.05))
    clipped = pn.add_noise(jax.random.key(1), image, 2.0)
    assert float(clipped.min()) == 0.0 and float(clipped.max()) == 1.0


# --------------------------------------------------------------------------- builders


@pytest.mark.slow
def test_building_world_regions_and_free_positions(campus):
    assert campus.region_boxes.shape == (2, 4)
    np.testing.assert_array_equal(pn.region_of(campus, campus.region_centres), [0, 1])
    assert pn.region_of(campus, jnp.array([[-5.0, -5.0]]))[0] == -1
    xy = np.asarray(pn.sample_free_positions(jax.random.key(1), campus, 200, clearance=0.5))
    assert xy.shape == (200, 2)
    assert np.all(np.asarray(pn.region_of(campus, xy)) >= 0)
    solid = np.asarray(campus.obstacles)
    inside = (xy[:, None, 0] > solid[:, 0]) & (xy[:, None, 0] < solid[:, 2])
    inside &= (xy[:, None, 1] > solid[:, 1]) & (xy[:, None, 1] < solid[:, 3])
    assert not inside.any()
    only_one = pn.sample_free_positions(jax.random.key(1), campus, 20, region=1)
    assert np.all(np.asarray(pn.region_of(campus, only_one)) == 1)
    same = pn.building_world(jax.random.key(0), num_regions=2, regions_per_row=2)
    np.testing.assert_array_equal(same.world.colours, campus.world.colours)
    other = pn.building_world(jax.random.key(1), num_regions=2, regions_per_row=2)
    assert not np.array_equal(np.asarray(other.world.segments), np.asarray(campus.world.segments))
    grid = np.asarray(pn.free_grid_positions(campus, spacing=3.0))
    assert len(grid) > 50 and np.all(np.asarray(pn.free_space_mask(campus, grid)))


@pytest.mark.slow
def test_room_world_regions_are_rooms():
    scene = pn.room_world(jax.random.key(2), num_rooms=6, rooms_per_row=3)
    assert scene.region_boxes.shape == (6, 4)
    np.testing.assert_array_equal(pn.region_of(scene, scene.region_centres), np.arange(6))
    xy = pn.sample_free_positions(jax.random.key(0), scene, 50)
    assert np.all(np.asarray(pn.region_of(scene, xy)) >= 0)
    poses = jnp.concatenate([xy, jnp.zeros((50, 1))], axis=1)
    images = pn.render_panoramas(scene.world, poses, H, W)
    assert images.shape == (50, H, W, 3) and bool(jnp.all(jnp.isfinite(images)))
    # A room's walls enclose it: from its centre every horizontal ray meets a wall
    # within the room's diagonal (doors show the neighbour's walls, a bit further).
    labels = pn.panorama_labels(scene.world, jnp.append(scene.region_centres[0], 0.0), H, W)
    horizon = np.asarray(labels.distance)[H // 2 - 1]
    assert np.all(horizon < 2 * math.hypot(5.0, 4.0))


def test_room_world_uniform_decor_shares_colours_per_hue():
    key = jax.random.key(3)
    plain = pn.room_world(key, num_rooms=6, rooms_per_row=3, num_hues=2)
    alike = pn.room_world(key, num_rooms=6, rooms_per_row=3, num_hues=2, uniform_decor=True)

    def distinct(world):
        return len(np.unique(np.round(np.asarray(world.colours), 6), axis=0))

    # Per hue one wall shade, one furniture colour, one picture colour; plus the door
    # frames: at most 2 * 3 + 1 colours, where each room decorated alone has dozens.
    assert distinct(alike.world) <= 7 < distinct(plain.world)
    # Same doors and furniture layout draws are not promised, but the same regions are.
    np.testing.assert_array_equal(alike.region_boxes, plain.region_boxes)
    with pytest.raises(ValueError, match="num_hues"):
        pn.room_world(key, uniform_decor=True)


def test_corridor_contrast_and_textureless_option():
    textured = pn.corridor_world(jax.random.key(0), length=12.0)
    plain = pn.corridor_world(jax.random.key(0), length=12.0, contrast=0.0)
    assert textured.world.segments.shape[0] > 4  # doors and posters beyond the 4 walls
    np.testing.assert_allclose(plain.world.textures[:-1], 1.0)  # all but the floor plain
    colours = np.asarray(plain.world.colours)
    np.testing.assert_allclose(colours[4:], np.broadcast_to(colours[0], colours[4:].shape))
    assert not np.allclose(textured.world.textures[1], 1.0)
    pose = jnp.array([6.0, 1.0, 0.0])
    flat = np.asarray(pn.render_panorama(plain.world, pose, H, W))
    rich = np.asarray(pn.render_panorama(textured.world, pose, H, W))
    side_wall = flat[4:10, W // 4 - 8 : W // 4 + 8]  # the wall to the left, above the floor
    assert np.ptp(side_wall, axis=1).max() < 1e-6  # constant along the textureless wall
    assert np.ptp(rich[:, W // 8 : 3 * W // 8], axis=1).max() > 0.05


# --------------------------------------------------------------------------- bad input


def test_bad_inputs_raise_value_errors(campus):
    world = campus.world
    image = jnp.full((H, W, 3), 0.5)
    key = jax.random.key(0)
    cases = [
        (lambda: pn.render_panorama(world, jnp.zeros(2)), "pose must have shape"),
        (lambda: pn.render_panorama(world, jnp.zeros((4, 3))), "render_panoramas"),
        (lambda: pn.render_panoramas(world, jnp.zeros((4, 2))), "poses must have shape"),
        (lambda: pn.render_panorama(world, jnp.zeros(3), height=0), "height"),
        (lambda: pn.render_panorama(world, jnp.zeros(3), width=-4), "width"),
        (lambda: pn.render_panorama(world, jnp.zeros(3), max_layers=0), "max_layers"),
        (
            lambda: pn.render_panorama(
                world, jnp.zeros(3), elevation_max_deg=-10.0, elevation_min_deg=5.0
            ),
            "field of view",
        ),
        (lambda: pn.render_panorama("world", jnp.zeros(3)), "PanoramaWorld"),
        (lambda: pn.PanoramaWorld.create(np.zeros((0, 4)), 1.0, np.zeros((0, 3))), "empty"),
        (lambda: pn.PanoramaWorld.create([[0, 0, 1, 0]], -1.0, [WALL]), "heights"),
        (lambda: pn.PanoramaWorld.create([[0, 0, 0, 0]], 1.0, [WALL]), "zero length"),
        (lambda: pn.PanoramaWorld.create([[0, 0, 1, 0]], 1.0, [WALL], camera_height=0), "camera"),
        (lambda: pn.PanoramaWorld.create([[0, 0, 1, 0]], 1.0, [WALL], texture_ids=[3]), "texture"),
        (lambda: pn.PanoramaWorld.create([[0, 0, 1, 0, 2]], 1.0, [WALL]), "segments"),
        (lambda: pn.occlude(key, image, 1.5), "fraction"),
        (lambda: pn.occlude(key, image, -0.1), "fraction"),
        (lambda: pn.occlude(key, image[0], 0.2), "panorama"),
        (lambda: pn.add_noise(key, image, -1.0), "std"),
        (lambda: pn.apply_lighting(key, image, gain=-1.0), "gain"),
        (lambda: pn.apply_lighting(key, image, shadow_strength=2.0), "shadow_strength"),
        (lambda: pn.apply_lighting(key, image, cast=(1.0, 1.0)), "cast"),
        (lambda: pn.building_world(key, num_regions=0), "num_regions"),
        (lambda: pn.building_world(key, building_size=(5.0, 40.0)), "building_size"),
        (lambda: pn.room_world(key, room_size=(-5.0, 4.0)), "room_size"),
        (lambda: pn.room_world(key, furniture_per_room=5), "furniture_per_room"),
        (lambda: pn.corridor_world(key, length=-1.0), "length"),
        (lambda: pn.corridor_world(key, contrast=2.0), "contrast"),
    ]
    for call, message in cases:
        with pytest.raises(ValueError, match=message):
            call()


def test_exported_from_sim():
    assert sim.render_panoramas is pn.render_panoramas
    assert sim.PanoramaWorld is pn.PanoramaWorld
