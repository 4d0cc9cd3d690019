"""Tests of jaxloc.io: CARMEN logs, the Wean Hall map and logs, TUM trajectory files.

Real data: only the development logs (carmen intel, aces, csail; wean robotdata1,
robotdata2), read in place from ``../shared/data``. Each loader is checked against an
independent line-by-line reference parser, and every malformed-input path is exercised
on small files written to ``tmp_path``.
"""

from __future__ import annotations

import gzip
import math
import os
import stat
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxloc import io

# README.txt, "dead reckoning error" of the honest odometry (position RMSE, metres).
README_DEAD_RECKONING_RMSE = {"intel": 26.0, "aces": 10.0, "csail": 32.0}
DEV_CARMEN = tuple(README_DEAD_RECKONING_RMSE)


def carmen_file(data_dir, name):
    return os.path.join(data_dir, "carmen", f"{name}-corrected.log.gz")


@pytest.fixture(scope="module")
def carmen_logs(data_dir):
    return {name: io.load_carmen(carmen_file(data_dir, name)) for name in DEV_CARMEN}


def reference_parse(path):
    """Plain line loop, written from the README rules alone (no vectorisation).

    Returns raw ranges, poses, timestamps, honest increments and the naive track (the
    absolute pose of the last ODOM before each FLASER).
    """
    ranges, poses, stamps, honest, naive = [], [], [], [], []
    gap = []  # ODOM poses since the last FLASER
    last_odom = None  # last ODOM pose seen so far
    last_odom_before_previous_scan = None
    with gzip.open(path, "rt") as stream:
        for line in stream:
            tokens = line.split()
            if not tokens:
                continue
            if tokens[0] == "ODOM":
                odom = [float(t) for t in tokens[1:4]]
                gap.append(odom)
                last_odom = odom
            elif tokens[0] == "FLASER":
                n = int(tokens[1])
                pose = [float(t) for t in tokens[2 + n : 5 + n]]
                if not poses:
                    increment = [0.0, 0.0, 0.0]
                else:
                    previous = poses[-1]
                    anchored = bool(gap) and all(
                        abs(a - b) <= 1e-4 for a, b in zip(gap[0], previous, strict=True)
                    )
                    if not gap or (anchored and len(gap) == 1):
                        increment = [0.0, 0.0, 0.0]
                    elif anchored:
                        increment = relative_loop(gap[0], gap[-1])
                    else:
                        start = last_odom_before_previous_scan or gap[0]
                        increment = relative_loop(start, gap[-1])
                ranges.append([float(t) for t in tokens[2 : 2 + n]])
                poses.append(pose)
                stamps.append(float(tokens[-3]))
                honest.append(increment)
                naive.append(last_odom if last_odom is not None else pose)
                last_odom_before_previous_scan = last_odom
                gap = []
    return (
        np.array(ranges),
        np.array(poses),
        np.array(stamps),
        np.array(honest),
        np.array(naive),
    )


def relative_loop(a, b):
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    dtheta = math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2]))
    return [c * dx + s * dy, -s * dx + c * dy, dtheta]


def compose_loop(a, b):
    c, s = math.cos(a[2]), math.sin(a[2])
    return [a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]]


def position_rmse(a, b):
    return float(np.sqrt(np.mean(np.sum((a[:, :2] - b[:, :2]) ** 2, axis=1))))


def wrapped(angle):
    return np.arctan2(np.sin(angle), np.cos(angle))


# --------------------------------------------------------------------------- beam angles


@pytest.mark.parametrize(
    ("num_beams", "step_deg", "last_deg"),
    [(180, 1.0, 89.0), (181, 1.0, 90.0), (360, 0.5, 89.5), (361, 0.5, 90.0), (91, 2.0, 90.0)],
)
def test_carmen_beam_angles_follow_carmen_rule(num_beams, step_deg, last_deg):
    angles = io.carmen_beam_angles(num_beams)
    assert angles.shape == (num_beams,) and angles.dtype == np.float32
    np.testing.assert_allclose(np.rad2deg(angles[0]), -90.0, atol=1e-5)
    np.testing.assert_allclose(np.rad2deg(angles[-1]), last_deg, atol=1e-4)
    np.testing.assert_allclose(np.rad2deg(np.diff(angles)), step_deg, atol=1e-4)
    # The centre beam looks straight ahead when there is one.
    if num_beams % 2:
        np.testing.assert_allclose(angles[num_beams // 2], 0.0, atol=1e-6)


@pytest.mark.parametrize("bad", [0, 1, 2.5, True])
def test_carmen_beam_angles_rejects_bad_count(bad):
    with pytest.raises(ValueError, match="num_beams"):
        io.carmen_beam_angles(bad)


# --------------------------------------------------------------------------- CARMEN, real logs


@pytest.mark.parametrize("name", DEV_CARMEN)
def test_load_carmen_matches_reference_parser(carmen_logs, data_dir, name):
    log = carmen_logs[name]
    ranges, poses, stamps, honest, _ = reference_parse(carmen_file(data_dir, name))
    assert log.name == name and log.num_scans == len(poses)
    assert log.ranges.dtype == np.float32 and log.poses.dtype == np.float32
    assert log.odometry.dtype == np.float32 and log.odometry_increments.dtype == np.float32
    assert log.timestamps.dtype == np.float64
    assert log.ranges.shape == ranges.shape and log.poses.shape == (len(poses), 3)
    np.testing.assert_array_equal(log.beam_angles, io.carmen_beam_angles(ranges.shape[1]))
    np.testing.assert_allclose(log.poses, poses, atol=1e-5)
    np.testing.assert_array_equal(log.timestamps, stamps)
    finite = np.isfinite(log.ranges)
    np.testing.assert_allclose(log.ranges[finite], ranges[finite], rtol=1e-6)
    np.testing.assert_allclose(log.odometry_increments, honest, atol=1e-5)


@pytest.mark.parametrize("name", DEV_CARMEN)
def test_no_return_readings_become_inf(carmen_logs, data_dir, name):
    log = carmen_logs[name]
    raw, *_ = reference_parse(carmen_file(data_dir, name))
    log_max = raw.max()
    assert log_max in (81.83, 81.91, 50.0)  # intel 81.83, csail 81.91, aces 50.0
    assert log.max_range == pytest.approx(log_max - 0.5)
    np.testing.assert_array_equal(np.isinf(log.ranges), raw >= log_max - 0.5)
    assert np.isinf(log.ranges[raw == log_max]).all() and (raw == log_max).sum() > 100
    assert np.nanmax(np.where(np.isinf(log.ranges), np.nan, log.ranges)) < log.max_range


@pytest.mark.parametrize("name", DEV_CARMEN)
def test_honest_odometry_drifts_like_the_readme_says(carmen_logs, name):
    log = carmen_logs[name]
    np.testing.assert_array_equal(log.odometry[0], log.poses[0])
    np.testing.assert_array_equal(log.odometry_increments[0], 0.0)
    rmse = position_rmse(log.odometry, log.poses)
    print(f"{name}: honest dead-reckoning position RMSE {rmse:.2f} m")
    expected = README_DEAD_RECKONING_RMSE[name]
    assert rmse > 1.0
    assert expected / 2 < rmse < expected * 2


@pytest.mark.parametrize("name", DEV_CARMEN)
def test_naive_last_odom_track_leaks_the_corrected_poses(carmen_logs, data_dir, name):
    """The last ODOM before each FLASER sits a few cm from the corrected pose; ours does not.

    Chaining the naive increments odom[k-1] -> odom[k] telescopes back to these absolute
    poses, so this is the naive odometry track.
    """
    log = carmen_logs[name]
    *_, naive = reference_parse(carmen_file(data_dir, name))
    naive_rmse = position_rmse(naive, log.poses)
    honest_rmse = position_rmse(log.odometry, log.poses)
    assert naive_rmse < 0.2  # 7 / 7 / 12 cm
    assert np.median(np.hypot(*(naive[:, :2] - log.poses[:, :2]).T)) < 0.1
    assert honest_rmse > 20 * naive_rmse


@pytest.mark.parametrize("name", DEV_CARMEN)
def test_odometry_is_chained_increments(carmen_logs, name):
    log = carmen_logs[name]
    pose = [float(v) for v in log.poses[0]]
    track = [pose]
    for increment in log.odometry_increments[1:].astype(np.float64):
        pose = compose_loop(pose, increment)
        track.append(pose)
    track = np.array(track)
    # float32 increments vs the float64 chain used by the loader.
    np.testing.assert_allclose(log.odometry[:, :2], track[:, :2], atol=2e-3)
    np.testing.assert_allclose(wrapped(log.odometry[:, 2] - track[:, 2]), 0.0, atol=1e-3)
    chained = io.chain_increments(log.poses[0], log.odometry_increments)
    np.testing.assert_allclose(chained[:, :2], log.odometry[:, :2], atol=1e-3)


# --------------------------------------------------------------------------- CARMEN, synthetic


def flaser(ranges, pose, ts):
    numbers = " ".join(repr(float(r)) for r in ranges)
    pose_text = " ".join(repr(float(v)) for v in pose)
    return f"FLASER {len(ranges)} {numbers} {pose_text} {pose_text} {ts} host {ts}\n"


def odom(pose, ts=0.0):
    return "ODOM " + " ".join(repr(float(v)) for v in pose) + f" 0 0 0 {ts} host {ts}\n"


def write(tmp_path, name, text, compress=False):
    path = tmp_path / name
    if compress:
        with gzip.open(path, "wt") as stream:
            stream.write(text)
    else:
        path.write_text(text)
    return str(path)


def test_synthetic_log_covers_every_increment_rule(tmp_path):
    p0, p1, p2, p3, p4 = (
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.5],
        [1.5, 0.5, 1.0],
        [2.0, 1.0, 1.0],
        [2.0, 2.0, 2.0],
    )
    text = "# comment\nPARAM robot_frontlaser_offset 0.0 nohost 0\n"
    text += odom([5.0, 5.0, 0.0])  # before the first scan: raw odometry frame
    text += flaser([1.0, 2.0, 3.0], p0, 1.0)
    # gap 1, anchored: anchor == p0, then raw motion re-based on it.
    text += odom(p0) + "NEFF 3.2\n" + odom([0.3, 0.0, 0.1]) + odom([0.9, 0.1, 0.4])
    text += flaser([1.0, 2.0, 3.0], p1, 2.0)
    # gap 2, anchored with nothing else: zero increment.
    text += odom(p1)
    text += flaser([1.0, 2.0, 3.0], p2, 3.0)
    # gap 3, not anchored (ordinary log): last ODOM before scan 2 -> last before scan 3.
    text += odom([7.0, 7.0, 0.0]) + odom([7.0, 8.0, 0.5])
    text += flaser([1.0, 2.0, 3.0], p3, 4.0)
    # gap 4: no ODOM at all: zero increment.
    text += flaser([1.0, 2.0, 3.0], p4, 5.0)
    log = io.load_carmen(write(tmp_path, "tiny-corrected.log.gz", text, compress=True))

    assert log.name == "tiny" and log.num_scans == 5 and log.num_beams == 3
    expected = np.array(
        [
            [0.0, 0.0, 0.0],
            relative_loop([0.0, 0.0, 0.0], [0.9, 0.1, 0.4]),
            [0.0, 0.0, 0.0],
            relative_loop(p1, [7.0, 8.0, 0.5]),  # p1 is the last ODOM before scan 2
            [0.0, 0.0, 0.0],
        ]
    )
    np.testing.assert_allclose(log.odometry_increments, expected, atol=1e-6)
    track = [p0]
    for increment in expected[1:]:
        track.append(compose_loop(track[-1], increment))
    np.testing.assert_allclose(log.odometry[:, :2], np.array(track)[:, :2], atol=1e-5)
    np.testing.assert_allclose(log.timestamps, [1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_array_equal(log.ranges[:, :2], [[1.0, 2.0]] * 5)


def test_synthetic_no_returns_and_stuck_beam(tmp_path):
    rng = np.random.default_rng(0)
    text = ""
    for k in range(12):
        ranges = [float(v) for v in np.round(rng.uniform(1.0, 40.0, size=4), 2)]
        ranges[1] = [0.0, -1.0, 50.9, 50.7, 51.25][k % 5]  # 51.25 is the log maximum
        ranges[3] = 50.0  # always 50.0: a stuck beam (acapulco)
        text += flaser(ranges, [0.1 * k, 0.0, 0.0], float(k)) + odom([0.1 * k, 0.0, 0.0])
    log = io.load_carmen(write(tmp_path, "stuck.log", text))
    assert log.max_range == pytest.approx(51.25 - 0.5)
    column = log.ranges[:, 1]
    np.testing.assert_array_equal(column[0::5], 0.0)  # zero stays zero
    np.testing.assert_array_equal(column[1::5], -1.0)  # negative stays negative
    assert np.isinf(column[2::5]).all() and np.isinf(column[4::5]).all()  # >= max - 0.5
    np.testing.assert_allclose(column[3::5], 50.7)  # just below the threshold (50.75)
    assert np.isinf(log.ranges[:, 3]).all()
    assert np.isfinite(log.ranges[:, [0, 2]]).all()


def test_load_carmen_reads_plain_text_like_gzip(tmp_path):
    text = flaser([1.0, 2.0], [0.0, 0.0, 0.0], 0.5) + odom([0.0, 0.0, 0.0])
    text += odom([0.2, 0.0, 0.0]) + flaser([3.0, 4.0], [0.25, 0.0, 0.0], 0.7)
    plain = io.load_carmen(write(tmp_path, "a.log", text))
    packed = io.load_carmen(write(tmp_path, "a.log.gz", text, compress=True))
    for field in ("ranges", "poses", "odometry", "odometry_increments", "timestamps"):
        np.testing.assert_array_equal(getattr(plain, field), getattr(packed, field))
    np.testing.assert_allclose(plain.odometry[1], [0.2, 0.0, 0.0], atol=1e-7)
    np.testing.assert_array_equal(plain.beam_angles, io.carmen_beam_angles(2))


GOOD_SCAN = flaser([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], 1.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "no FLASER lines"),
        ("# only a comment\nODOM 0 0 0 0 0 0 0 host 0\n", "no FLASER lines"),
        (GOOD_SCAN + "FLASER 3 1.0 2.0 3.0 0 0 0 0 0\n", r":2: FLASER line has 10 tokens"),
        (GOOD_SCAN + GOOD_SCAN.replace(" 2.0 ", " two "), r":2: non-numeric token 'two'"),
        (GOOD_SCAN.replace("FLASER 3", "FLASER three"), r":1: FLASER beam count 'three'"),
        (GOOD_SCAN + flaser([1.0, 2.0], [0, 0, 0], 2.0), r":2: FLASER has 2 beams"),
        (GOOD_SCAN + "ODOM 0.1 x 0 0 0 0 0 host 0\n", r":2: non-numeric token 'x' in ODOM"),
        (GOOD_SCAN + "ODOM 0.1\n", r":2: ODOM line has 2 tokens"),
        (GOOD_SCAN.replace(" 2.0 ", " nan "), r":1: FLASER line holds a NaN"),
    ],
    ids=[
        "empty",
        "no-flaser",
        "truncated",
        "non-numeric",
        "bad-count",
        "mixed-beams",
        "bad-odom",
        "short-odom",
        "nan",
    ],
)
def test_load_carmen_rejects_malformed_files(tmp_path, text, message):
    path = write(tmp_path, "bad.log", text)
    with pytest.raises(ValueError, match=message) as error:
        io.load_carmen(path)
    assert path in str(error.value)


def test_load_carmen_missing_file_and_bad_gzip(tmp_path):
    missing = str(tmp_path / "nope-corrected.log.gz")
    with pytest.raises(ValueError, match="not found: " + missing):
        io.load_carmen(missing)
    broken = tmp_path / "broken.log.gz"
    broken.write_bytes(gzip.compress(GOOD_SCAN.encode())[:20])
    with pytest.raises(ValueError, match="not a valid gzip file"):
        io.load_carmen(broken)


def test_carmen_paths(data_dir):
    assert len(io.CARMEN_DATASETS) == 13
    assert set(DEV_CARMEN) <= set(io.CARMEN_DATASETS)
    log_path, map_path = io.carmen_paths("intel", data_dir)
    assert log_path == carmen_file(data_dir, "intel") and os.path.isfile(log_path)
    assert map_path == os.path.join(data_dir, "carmen", "maps", "intel.yaml")
    assert io.carmen_paths("aces", os.path.join(data_dir, "carmen")) == io.carmen_paths(
        "aces", data_dir
    )
    for name in io.CARMEN_DATASETS:  # every known name points at a file that is there
        assert os.path.isfile(io.carmen_paths(name, data_dir, require_map=False)[0])
    with pytest.raises(ValueError, match="known datasets: acapulco, aces"):
        io.carmen_paths("intel-lab", data_dir)
    with pytest.raises(ValueError, match="'seattle' has no map"):
        io.carmen_paths("seattle", data_dir)
    assert io.carmen_paths("seattle", data_dir, require_map=False)[1] is None


def test_default_data_root_is_next_to_the_project(data_dir):
    assert io.default_data_root() == data_dir


# --------------------------------------------------------------------------- Wean map


@pytest.fixture(scope="module")
def wean_map(data_dir):
    return io.load_wean_map(os.path.join(data_dir, "wean", "wean.dat.gz"))


def test_wean_map_values(wean_map):
    assert wean_map.occupancy.shape == (800, 800) and wean_map.occupancy.dtype == np.float32
    assert wean_map.known.dtype == bool and wean_map.resolution == pytest.approx(0.1)
    assert wean_map.origin == (0.0, 0.0, 0.0)
    assert 1.0 - wean_map.known.mean() == pytest.approx(0.728, abs=0.001)  # README: 72.8 %
    np.testing.assert_array_equal(wean_map.occupancy[~wean_map.known], 0.5)
    known = wean_map.occupancy[wean_map.known]
    assert known.min() == 0.0 and known.max() == 1.0


def test_wean_map_axis_order_and_value_meaning_on_a_tiny_file(tmp_path):
    # bee-map.c: "global_map[0]: SIZE_Y SIZE_X", then for x: for y: value (P(free)).
    size_x, size_y = 3, 2
    values = {(x, y): 0.1 * (x + 3 * y) for x in range(size_x) for y in range(size_y)}
    values[(2, 1)] = -1.0
    lines = ["robot_specifications->resolution 5", "", f"global_map[0]: {size_y} {size_x}"]
    lines += [" ".join(f"{values[(x, y)]:.3f}" for y in range(size_y)) for x in range(size_x)]
    path = write(tmp_path, "tiny.dat", "\n".join(lines) + "\n")
    tiny = io.load_wean_map(path)
    assert tiny.occupancy.shape == (size_y, size_x) and tiny.resolution == pytest.approx(0.05)
    for (x, y), value in values.items():
        if value < 0:
            assert not tiny.known[y, x] and tiny.occupancy[y, x] == 0.5
        else:
            assert tiny.known[y, x]
            assert tiny.occupancy[y, x] == pytest.approx(1.0 - value, abs=1e-6)


def test_wean_map_orientation_matches_wean_gif(wean_map, data_dir):
    """flipud(occupancy) drawn as brightness P(free) reproduces wean.gif; no other of the
    eight flips / rotations does, and neither does reading the value as P(occupied)."""
    cv2 = pytest.importorskip("cv2")
    ok, gif = cv2.VideoCapture(os.path.join(data_dir, "wean", "wean.gif")).read()
    if not ok:
        pytest.skip("this OpenCV build cannot read GIF")
    blue = (gif[..., 0] > 200) & (gif[..., 1] < 50) & (gif[..., 2] < 50)  # unknown = blue
    framed = np.flatnonzero(blue.any(axis=1))
    body = slice(framed[0], framed[-1] + 1)  # drop the window title bar and bottom frame
    gray, unknown = gif[body].mean(axis=2) / 255.0, blue[body]
    rows, cols = np.flatnonzero((~unknown).any(axis=1)), np.flatnonzero((~unknown).any(axis=0))
    target = gray[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]

    brightness = np.where(wean_map.known, 1.0 - wean_map.occupancy, np.nan)

    def similarity(image):
        known = ~np.isnan(image)
        r, c = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
        crop = np.nan_to_num(image[r[0] : r[-1] + 1, c[0] : c[-1] + 1], nan=0.0)
        size = (target.shape[1], target.shape[0])
        resized = cv2.resize(crop.astype(np.float32), size, interpolation=cv2.INTER_AREA)
        return np.corrcoef(resized.ravel(), target.ravel())[0, 1]

    ours = similarity(np.flipud(brightness))
    others = [
        similarity(transform(brightness))
        for transform in (
            lambda a: a,
            np.fliplr,
            lambda a: a[::-1, ::-1],
            np.transpose,
            lambda a: np.flipud(a.T),
            np.rot90,
            lambda a: np.rot90(a, 3),
        )
    ]
    assert ours > 0.85
    assert max(others) < 0.5
    assert similarity(np.flipud(1.0 - brightness)) < 0.2  # stored value read as P(occupied)


def test_wean_to_ros_data():
    occupancy = np.array([[0.0, 0.19, 0.2, 0.5], [0.65, 0.66, 1.0, 0.9]], dtype=np.float32)
    known = np.array([[True, True, True, True], [True, True, True, False]])
    grid = io.WeanMap(occupancy=occupancy, known=known, resolution=0.1)
    data = io.wean_to_ros_data(grid)
    assert data.dtype == np.int8
    np.testing.assert_array_equal(data, [[0, 0, -1, -1], [-1, 100, 100, -1]])
    with pytest.raises(ValueError, match="free_thresh"):
        io.wean_to_ros_data(grid, occupied_thresh=0.2, free_thresh=0.6)


def test_wean_to_ros_data_on_the_real_map(wean_map):
    data = io.wean_to_ros_data(wean_map)
    assert set(np.unique(data)) == {-1, 0, 100}
    assert (data[~wean_map.known] == -1).all()
    assert (data == 0).sum() > (data == 100).sum() > 10_000  # more free than wall


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "no 'global_map"),
        ("robot_specifications->resolution 10\nglobal_map[0]: 2 x\n", "expected 'global_map"),
        ("robot_specifications->resolution 10\nglobal_map[0]: 2 2\n0 1\n0\n", "found 3"),
        ("robot_specifications->resolution 10\nglobal_map[0]: 1 2\n0\nz\n", ":4: non-numeric"),
        ("robot_specifications->resolution 10\nglobal_map[0]: 1 2\n0\n1.5\n", "1.5 at x = 1"),
        ("global_map[0]: 1 1\n0.5\n", "resolution"),
    ],
    ids=["empty", "bad-size", "too-few", "non-numeric", "out-of-range", "no-resolution"],
)
def test_load_wean_map_rejects_malformed_files(tmp_path, text, message):
    path = write(tmp_path, "bad.dat", text)
    with pytest.raises(ValueError, match=message) as error:
        io.load_wean_map(path)
    assert path in str(error.value)
    with pytest.raises(ValueError, match="not found"):
        io.load_wean_map(tmp_path / "missing.dat.gz")


# --------------------------------------------------------------------------- Wean logs


@pytest.mark.parametrize(("name", "num_scans"), [("robotdata1", 713), ("robotdata2", 2251)])
def test_load_wean_log_against_reference(data_dir, name, num_scans):
    path = os.path.join(data_dir, "wean", f"{name}.log")
    log = io.load_wean_log(path)
    rows = [[float(t) for t in line.split()[1:]] for line in open(path) if line.startswith("L ")]
    raw = np.array(rows)
    assert log.name == name and log.num_scans == num_scans and len(raw) == num_scans
    assert log.ranges.shape == (num_scans, 180) and log.ranges.dtype == np.float32
    np.testing.assert_allclose(np.rad2deg(log.beam_angles), -90.0 + np.arange(180), atol=1e-4)
    no_return = raw[:, 6:186] >= 8180.0
    assert no_return.any()
    np.testing.assert_array_equal(np.isinf(log.ranges), no_return)
    np.testing.assert_allclose(log.ranges[~no_return], raw[:, 6:186][~no_return] / 100, 1e-6)
    np.testing.assert_allclose(log.odometry[:, :2], raw[:, :2] / 100, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(wrapped(log.odometry[:, 2] - raw[:, 2]), 0.0, atol=1e-6)
    np.testing.assert_array_equal(log.timestamps, raw[:, 186])
    assert np.all(np.diff(log.timestamps) > 0)
    # Laser 25 cm ahead of the robot centre, same heading (instruct.txt).
    assert log.laser_offset == pytest.approx(0.25, abs=1e-4)
    np.testing.assert_allclose(log.laser_offsets, [[0.25, 0.0, 0.0]] * num_scans, atol=1e-4)
    laser_x = raw[:, 0] / 100 + 0.25 * np.cos(raw[:, 2])
    np.testing.assert_allclose(laser_x, raw[:, 3] / 100, atol=1e-5)
    np.testing.assert_array_equal(log.odometry_increments[0], 0.0)
    chained = io.chain_increments(log.odometry[0], log.odometry_increments)
    np.testing.assert_allclose(chained[:, :2], log.odometry[:, :2], atol=2e-3)


LASER_LINE = "L 0 0 0 25 0 0 " + " ".join(["100"] * 180) + " 0.5\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "no L"),
        ("O 0 0 0 0.1\n", "no L"),
        (LASER_LINE + "L 0 0 0 25 0 0 100 100 0.6\n", r":2: L line has 10 tokens"),
        (LASER_LINE + LASER_LINE.replace(" 100 ", " abc ", 1), r":2: non-numeric token 'abc'"),
        (LASER_LINE + "O 0 0 zero 0.1\n", r":2: non-numeric token 'zero' in O"),
        (LASER_LINE + "O 0 0 0\n", r":2: O line has 4 tokens"),
        (LASER_LINE + "X 1 2 3\n", r":2: unknown record type 'X'"),
    ],
    ids=["empty", "no-laser", "truncated", "non-numeric", "bad-odometry", "short-o", "unknown"],
)
def test_load_wean_log_rejects_malformed_files(tmp_path, text, message):
    path = write(tmp_path, "bad.log", text)
    with pytest.raises(ValueError, match=message) as error:
        io.load_wean_log(path)
    assert path in str(error.value)
    with pytest.raises(ValueError, match="not found"):
        io.load_wean_log(tmp_path / "missing.log")


# --------------------------------------------------------------------------- TUM


def read_raw_tum(path):
    return np.array(
        [[float(t) for t in line.split()] for line in open(path) if not line.startswith("#")]
    )


def test_tum_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    count = 50
    timestamps = 1.13486e9 + np.cumsum(rng.uniform(0.01, 0.5, size=count))
    poses = np.column_stack(
        [rng.normal(0, 20, count), rng.normal(0, 20, count), rng.uniform(-np.pi, np.pi, count)]
    )
    poses[0, 2], poses[1, 2] = np.pi - 1e-9, -np.pi + 1e-9  # near the wrap
    path = str(tmp_path / "trajectory.tum")
    assert io.write_tum(path, timestamps, poses) is True
    assert os.listdir(tmp_path) == ["trajectory.tum"]  # the temporary file is gone

    raw = read_raw_tum(path)
    assert raw.shape == (count, 8)
    np.testing.assert_array_equal(raw[:, 3], 0.0)  # tz
    np.testing.assert_array_equal(raw[:, 4:6], 0.0)  # qx, qy: pure yaw
    np.testing.assert_allclose(np.linalg.norm(raw[:, 4:8], axis=1), 1.0, atol=1e-12)

    read_stamps, read_poses = io.read_tum(path)
    np.testing.assert_array_equal(read_stamps, timestamps)  # repr() round-trips float64
    np.testing.assert_allclose(read_poses[:, :2], poses[:, :2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(wrapped(read_poses[:, 2] - poses[:, 2]), 0.0, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.floats(min_value=-20.0, max_value=20.0, allow_nan=False))
def test_quaternion_yaw_round_trip(yaw):
    quaternion = io.yaw_to_quaternion(np.array([yaw]))
    assert np.linalg.norm(quaternion) == pytest.approx(1.0)
    recovered = io.quaternion_to_yaw(quaternion)[0]
    assert abs(math.remainder(recovered - yaw, 2 * math.pi)) < 1e-9
    # q and -q are the same rotation; a non-unit quaternion gives the same yaw.
    assert abs(math.remainder(io.quaternion_to_yaw(-3.0 * quaternion)[0] - yaw, 2 * math.pi)) < 1e-9


@pytest.mark.parametrize(
    "timestamps",
    [np.zeros(4), np.array([0.0, 1.0, 1.0, 2.0]), np.array([3.0, 2.0, 4.0, 5.0])],
    ids=["all-zero", "repeated", "decreasing"],
)
def test_write_tum_uses_index_for_bad_timestamps(tmp_path, timestamps):
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1], [2.0, 0.0, 0.2], [3.0, 0.0, 0.3]])
    path = tmp_path / "odometry.tum"
    path.write_text("old content\n")  # replaced, not appended to
    with pytest.warns(io.TimestampWarning) as caught:
        assert io.write_tum(path, timestamps, poses) is False
    assert len(caught) == 1
    assert str(caught[0].message).startswith(f"{path}: the ")
    assert str(caught[0].message).endswith("; wrote the pose index 0..3 instead")
    stamps, read_poses = io.read_tum(path)
    np.testing.assert_array_equal(stamps, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(read_poses, poses, atol=1e-12)


def test_write_tum_carmen_odometry(tmp_path, carmen_logs):
    log = carmen_logs["aces"]  # aces stamps increase strictly; intel's do not
    path = tmp_path / "aces_odometry.tum"
    assert io.write_tum(path, log.timestamps, log.odometry) is True
    stamps, poses = io.read_tum(path)
    np.testing.assert_array_equal(stamps, log.timestamps)
    np.testing.assert_allclose(poses, log.odometry, atol=1e-6)
    intel = carmen_logs["intel"]
    with pytest.warns(io.TimestampWarning, match="intel.tum: the timestamps are not strictly"):
        assert io.write_tum(tmp_path / "intel.tum", intel.timestamps, intel.odometry) is False


@pytest.mark.parametrize(
    ("timestamps", "message"),
    [
        (np.zeros(3), "the 3 timestamps are all zero; wrote the pose index 0..2 instead"),
        (
            np.array([5.0, 6.0, 6.0]),
            "the timestamps are not strictly increasing (1 of 2 steps do not increase, the "
            "first at pose 2: 6.0 after 6.0); wrote the pose index 0..2 instead",
        ),
        (
            np.array([5.0, 4.5, 4.0]),
            "the timestamps are not strictly increasing (2 of 2 steps do not increase, the "
            "first at pose 1: 4.5 after 5.0); wrote the pose index 0..2 instead",
        ),
    ],
    ids=["all-zero", "repeated", "decreasing"],
)
def test_write_tum_warning_names_the_file_and_the_problem(tmp_path, timestamps, message):
    path = tmp_path / "estimate.tum"
    with pytest.warns(io.TimestampWarning) as caught:
        io.write_tum(path, timestamps, np.zeros((3, 3)))
    assert [str(w.message) for w in caught] == [f"{path}: {message}"]
    assert caught[0].filename == __file__  # attributed to the caller


def test_write_tum_good_stamps_do_not_warn(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert io.write_tum(tmp_path / "a.tum", np.array([0.0, 0.1, 0.2]), np.zeros((3, 3)))


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_write_tum_files_get_the_permissions_of_new_files(tmp_path, umask):
    previous = os.umask(umask)
    try:
        io.write_tum(tmp_path / "a.tum", np.array([0.0, 0.1]), np.zeros((2, 3)))
        with open(tmp_path / "plain.txt", "w") as handle:
            handle.write("x")
    finally:
        os.umask(previous)
    mode = stat.S_IMODE(os.stat(tmp_path / "a.tum").st_mode)
    assert mode == 0o666 & ~umask == stat.S_IMODE(os.stat(tmp_path / "plain.txt").st_mode)
    assert sorted(os.listdir(tmp_path)) == ["a.tum", "plain.txt"]  # no temporary file left


def test_write_tum_rejects_bad_shapes(tmp_path):
    with pytest.raises(ValueError, match=r"poses must have shape \[T, 3\]"):
        io.write_tum(tmp_path / "a.tum", np.arange(3.0), np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"timestamps must have shape \[T\]"):
        io.write_tum(tmp_path / "a.tum", np.arange(4.0), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        io.write_tum(tmp_path / "a.tum", np.arange(1.0), np.full((1, 3), np.nan))
    assert not os.listdir(tmp_path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "no poses"),
        ("# header only\n", "no poses"),
        ("0 1 2 0 0 0 0 1\n1 2 3 0 0 0\n", r":2: 6 columns, expected 8"),
        ("0 1 2 0 0 0 0 one\n", r":1: non-numeric"),
        ("0 1 2 0 0 0 0 0\n", r":1: zero quaternion"),
    ],
    ids=["empty", "comment-only", "short-line", "non-numeric", "zero-quaternion"],
)
def test_read_tum_rejects_malformed_files(tmp_path, text, message):
    path = write(tmp_path, "bad.tum", text)
    with pytest.raises(ValueError, match=message):
        io.read_tum(path)
    with pytest.raises(ValueError, match="not found"):
        io.read_tum(tmp_path / "missing.tum")


def test_honest_increments_flags_gaps_without_odometry():
    from jaxloc.io.carmen import honest_increments

    scans = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    # ODOM lines: anchor after scan 0 + one reading; only the anchor after scan 1; nothing
    # between scans 2 and 3.
    odom = np.array([[0.0, 0.0, 0.0], [0.9, 0.0, 0.0], [1.0, 0.0, 0.0]])
    gap = np.array([1, 1, 2])
    increments, missing = honest_increments(scans, odom, gap, return_missing=True)
    np.testing.assert_array_equal(missing, [False, False, True, True])
    np.testing.assert_allclose(increments[1], [0.9, 0.0, 0.0])
    np.testing.assert_allclose(increments[2:], 0.0)


def test_development_logs_have_no_missing_odometry(data_dir):
    log = io.load_carmen(os.path.join(data_dir, "carmen", "intel-corrected.log.gz"))
    assert log.odometry_missing.shape == (log.num_scans,)
    assert not log.odometry_missing.any()
