"""The LIAS planar UWB dataset: written files read back (short rows dropped, trailing
columns ignored, clear errors), the upside-down rigid body's heading, the constants
against the README, and the development split (the five static files) checked against
the surveyed poses. The evaluation split (Dynamic) is only ever written here in small."""

import datetime
import math

import numpy as np
import pytest

from jaxloc.io import lias
from jaxloc.io.carmen import default_data_root


def _posix(text: str) -> float:
    stamp = datetime.datetime.strptime(text, "%Y-%m-%d %H:%M:%S.%f")
    return stamp.replace(tzinfo=datetime.UTC).timestamp()


# Range of (anchor a, tag k) in the written rows: a + 1 + k / 10 (+ the row's index / 100).
def _row(index: int, count: int = 24) -> str:
    values = [f"{a + 1 + k / 10 + index / 100:.2f}" for a in range(8) for k in range(3)]
    return ",".join(values[:count])


UWB = f"""\
2022-08-14 11:43:11.724,{_row(0)}
2022-08-14 11:43:11.726,{_row(1, 21)},,,
2022-08-14 11:43:11.738,{_row(2)},,,,,,,,,

2022-08-14 11:43:11.750,{_row(3)},0,0,652.8,0,0,652.8,,,
2022-08-14 11:43:12.001,{_row(4, 18)},,,,,,
2022-08-15 9:42:24.766,{_row(5)}
"""


def test_a_written_uwb_file_reads_back(tmp_path):
    path = tmp_path / "uwb.csv"
    path.write_text(UWB)
    log = lias.load_lias_ranges(path)
    assert log.dropped_rows == 2
    assert log.times.dtype == np.float64 and log.ranges.dtype == np.float32
    stamps = ["2022-08-14 11:43:11.724", "2022-08-14 11:43:11.738", "2022-08-14 11:43:11.750"]
    stamps.append("2022-08-15 9:42:24.766")
    np.testing.assert_array_equal(log.times, [_posix(stamp) for stamp in stamps])
    assert log.times[0] == 1660477391.724
    a, k = np.meshgrid(np.arange(8), np.arange(3), indexing="ij")
    expected = np.float32([a + 1 + k / 10 + row / 100 for row in (0, 2, 3, 5)])
    np.testing.assert_allclose(log.ranges, expected, atol=1e-6)
    assert log.ranges.shape == (4, 8, 3)
    assert log.ranges[0, 7, 2] == np.float32(8.2) and log.ranges[0, 1, 0] == np.float32(2.0)


@pytest.mark.parametrize(
    "line, message",
    [
        (f"2022-08-14T11:43:11.724,{_row(0)}", "bad timestamp '2022-08-14T11:43:11.724'"),
        (f"2022-13-14 11:43:11.724,{_row(0)}", "bad timestamp .*no such date"),
        (f"2022-08-14 11:61:11.724,{_row(0)}", "bad timestamp .*no such date or time"),
        (f"2022-08-14 11:43:11.724,abc,{_row(0, 23)}", "non-numeric range"),
        (f"2022-08-14 11:43:11.724,{_row(0, 10)},x1,,,", "non-numeric range"),
        (f"2022-08-14 11:43:11.724,{_row(0, 23)},nan", "NaN or infinite range"),
    ],
)
def test_malformed_uwb_rows_name_the_file_and_line(tmp_path, line, message):
    path = tmp_path / "bad.csv"
    path.write_text(f"2022-08-14 11:43:11.700,{_row(0)}\n{line}\n")
    with pytest.raises(ValueError, match=f"bad.csv:2: {message}"):
        lias.load_lias_ranges(path)


def test_missing_and_unusable_uwb_files(tmp_path):
    with pytest.raises(ValueError, match="LIAS UWB file not found"):
        lias.load_lias_ranges(tmp_path / "nowhere.csv")
    path = tmp_path / "short.csv"
    path.write_text(f"2022-08-14 11:43:11.724,{_row(0, 21)},,,\n\n")
    with pytest.raises(ValueError, match=r"short.csv: no row with 24 ranges \(1 rows dropped\)"):
        lias.load_lias_ranges(path)


def _quaternion_product(p, q):
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def _rotation_matrix(q):
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_body_x_heading_of_an_upside_down_body():
    """A yaw ``psi`` after a half turn about body x (the LIAS rigid body): the body x axis
    still points along ``psi``, the body z axis down."""
    flip = (0.0, 1.0, 0.0, 0.0)
    for psi in np.linspace(-3.0, 3.0, 13):
        q = _quaternion_product((math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)), flip)
        np.testing.assert_allclose(_rotation_matrix(q)[:, 2], [0, 0, -1], atol=1e-12)
        np.testing.assert_allclose(lias.body_x_heading(np.array(q)), psi, atol=1e-12)
    # (0, 0.6, 0.8, 0): half turn about (0.6, 0.8, 0): R[0, 0] = -0.28, R[1, 0] = 0.96.
    quaternions = np.array([[0, 0.6, 0.8, 0], [0, 6, 8, 0], [0, 1, 0, 0], [0, 0, 1, 0]])
    expected = [math.atan2(0.96, -0.28)] * 2 + [0.0, math.pi]
    np.testing.assert_allclose(lias.body_x_heading(quaternions), expected, atol=1e-12)
    rng = np.random.default_rng(0)
    for q in rng.normal(size=(20, 4)):
        r = _rotation_matrix(q)
        np.testing.assert_allclose(lias.body_x_heading(q), math.atan2(r[1, 0], r[0, 0]), atol=1e-12)
    with pytest.raises(ValueError, match=r"quaternions must be \[..., 4\]"):
        lias.body_x_heading(np.zeros((2, 3)))


# The first row is the README's mocap sample (upside down, facing about +x).
SAMPLE = "0.206168503,1.961946607,0.96412313,0.003537624,0.999842465,0.017156934,-0.002891393"
MOCAP = f"""\
time,x,y,z,rotation,,,
2022-08-15 9:42:22.968,{SAMPLE}
2022-08-15 9:42:22.977,1.5,-2.25,0.97,0,0.7071067811865476,0.7071067811865476,0
2022-08-15 9:42:23.000,-1,0.5,0.96,0.8660254037844387,0,0,0.5
"""


def test_a_written_mocap_file_reads_back(tmp_path):
    path = tmp_path / "mocap.csv"
    path.write_text(MOCAP)
    truth = lias.load_lias_mocap(path)
    assert truth.times.dtype == np.float64
    assert truth.positions.dtype == np.float32 and truth.yaw.dtype == np.float32
    np.testing.assert_array_equal(
        truth.times, [_posix(f"2022-08-15 09:42:{s}") for s in ("22.968", "22.977", "23.000")]
    )
    positions = [[0.206168503, 1.961946607, 0.96412313], [1.5, -2.25, 0.97], [-1, 0.5, 0.96]]
    np.testing.assert_array_equal(truth.positions, np.float32(positions))
    # Upside down, facing +x (about 2 deg); upside down facing +y; upright, yaw 60 deg.
    w, x, y, z = 0.003537624, 0.999842465, 0.017156934, -0.002891393
    first = math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
    np.testing.assert_allclose(truth.yaw, np.float32([first, math.pi / 2, math.pi / 3]), atol=1e-6)
    assert 0.03 < first < 0.04


@pytest.mark.parametrize(
    "text, message",
    [
        ("2022-08-15 9:42:22.968,0,0,0,1,0,0,0\n", "mocap.csv:1: expected the header"),
        ("time,x,y,z,rotation,,,\n2022-08-15 9:42:22.968,0,0,0,1,0,0\n", "mocap.csv:2: needs 7"),
        ("time,x,y,z,rotation,,,\n9:42:22.968,0,0,0,1,0,0,0\n", "mocap.csv:2: bad timestamp"),
        ("time,x,y,z,rotation,,,\n2022-08-15 9:42:22.968,0,0,0,1,0,0,x\n", "mocap.csv:2: non-"),
        ("time,x,y,z,rotation,,,\n2022-08-15 9:42:22.968,0,0,0,0,0,0,0\n", "mocap.csv:2: quat"),
        ("time,x,y,z,rotation,,,\n\n", "mocap.csv: no motion-capture rows"),
    ],
)
def test_malformed_mocap_files(tmp_path, text, message):
    path = tmp_path / "mocap.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        lias.load_lias_mocap(path)


def test_tag_positions_rotate_by_the_yaw():
    tags = np.array([[0.2, 0.1, 0.0], [-0.1, 0.0, 0.0]])
    poses = np.array([[1.0, 2.0, 0.0], [1.0, 2.0, math.pi / 2], [0.0, 0.0, math.pi]])
    expected = [
        [[1.2, 2.1], [0.9, 2.0]],
        [[0.9, 2.2], [1.0, 1.9]],
        [[-0.2, -0.1], [0.1, 0.0]],
    ]
    np.testing.assert_allclose(lias.lias_tag_positions(poses, tags), expected, atol=1e-12)
    assert lias.lias_tag_positions(poses).shape == (3, 3, 2)
    assert lias.lias_tag_positions(poses[0]).shape == (3, 2)
    # The distance of anchor 3 to tag 2 at the origin, facing +x.
    d = lias.lias_link_distances(np.zeros(3), tag_height=1.0)
    assert d.shape == (8, 3)
    tag, anchor = lias.LIAS_TAGS[2], lias.LIAS_ANCHORS[3]
    offset = np.array([tag[0], tag[1], 1.0 + tag[2]]) - anchor
    np.testing.assert_allclose(d[3, 2], np.linalg.norm(offset), rtol=1e-12)
    with pytest.raises(ValueError, match=r"poses must be \[..., 3\]"):
        lias.lias_tag_positions(np.zeros((2, 2)))


def test_eval_paths_and_written_dynamic_files_align(tmp_path):
    """The evaluation split's layout, written small: UWB and mocap times align."""
    dynamic = tmp_path / "uwb_lias" / "Dynamic"
    dynamic.mkdir(parents=True)
    (dynamic / "UWB_dynamic_exp_fast.csv").write_text(f"2022-08-15 9:42:24.766,{_row(0)}\n")
    (dynamic / "motion_capture_dynamic_exp_fast.csv").write_text(MOCAP)
    paths = lias.lias_paths("eval", tmp_path)
    assert paths == {
        "ranges": str(dynamic / "UWB_dynamic_exp_fast.csv"),
        "mocap": str(dynamic / "motion_capture_dynamic_exp_fast.csv"),
    }
    assert lias.lias_paths("eval", tmp_path / "uwb_lias") == paths
    ranges, truth = lias.load_lias_ranges(paths["ranges"]), lias.load_lias_mocap(paths["mocap"])
    np.testing.assert_allclose(ranges.times[0] - truth.times, [1.798, 1.789, 1.766], atol=1e-6)


def test_bad_split_and_missing_files(tmp_path):
    with pytest.raises(ValueError, match="unknown LIAS split 'test'; allowed: 'dev', 'eval'"):
        lias.lias_paths("test", tmp_path)
    with pytest.raises(ValueError, match="LIAS dev file 'pos1' not found: .*Static_8.14"):
        lias.lias_paths("dev", tmp_path)
    with pytest.raises(ValueError, match="LIAS eval file 'ranges' not found"):
        lias.lias_paths("eval", tmp_path)


def test_the_constants_are_the_readme_tables(data_subdir, markdown_rows):
    text = open(f"{data_subdir('uwb_lias/Static_8.14')}/README_original.md").read()
    text = text[text.index("### 2022/8/14") : text.index("### 2022/8/20")]

    def table(heading):
        rows = markdown_rows(text[text.index(heading) :])
        return [list(row.values()) for row in rows]

    tags = table("Coordinates of UWB tags")
    assert [row[0] for row in tags] == ["Tag 0", "Tag 1", "Tag 2"]
    np.testing.assert_array_equal(lias.LIAS_TAGS, [[float(v) for v in row[1:]] for row in tags])
    anchors = table("Coordinates of UWB anchors")
    assert [row[0] for row in anchors] == [f"Anchor {i}" for i in range(8)]
    np.testing.assert_array_equal(
        lias.LIAS_ANCHORS, [[float(v) for v in row[1:]] for row in anchors]
    )
    first, pose = {}, None  # the first (deg_0) row under each "Pose k" label
    for name, yaw, x, y in table("Different Poses"):
        pose = name or pose
        if yaw and f"pos{pose[-1]}" not in first:
            first[f"pos{pose[-1]}"] = (float(x), float(y), math.radians(float(yaw)))
    assert first == lias.LIAS_STATIC_POSES
    assert lias.LIAS_ANCHORS.shape == (8, 3) and lias.LIAS_TAGS.shape == (3, 3)
    with pytest.raises(ValueError, match="read-only"):
        lias.LIAS_ANCHORS[0, 0] = 0.0


# Rows in each development file, and the rows without 24 ranges (measured).
DEV_ROWS = {"pos1": 10635, "pos2": 10426, "pos3": 10726, "pos4": 10641, "pos5": 10558}
DEV_DROPPED = {"pos1": 5, "pos2": 7, "pos3": 1, "pos4": 6, "pos5": 4}


@pytest.fixture(scope="module")
def dev(data_subdir):
    data_subdir("uwb_lias/Static_8.14")
    paths = lias.lias_paths("dev", default_data_root())
    return paths, {name: lias.load_lias_ranges(path) for name, path in paths.items()}


def test_the_static_files_are_as_measured(dev):
    paths, logs = dev
    assert list(logs) == ["pos1", "pos2", "pos3", "pos4", "pos5"]
    for name, log in logs.items():
        with open(paths[name]) as handle:
            assert sum(1 for line in handle if line.strip()) == DEV_ROWS[name]
        assert log.dropped_rows == DEV_DROPPED[name], name
        assert log.ranges.shape == (DEV_ROWS[name] - DEV_DROPPED[name], 8, 3), name
        assert log.times.shape == log.ranges.shape[:1]
        assert np.all(np.diff(log.times) >= 0) and 107 < log.times[-1] - log.times[0] < 115
        assert np.all((log.ranges > 0) & (log.ranges < 15)), name
        centimetres = log.ranges.astype(np.float64) * 100
        np.testing.assert_allclose(centimetres, np.round(centimetres), atol=1e-3)
    assert logs["pos1"].times[0] == _posix("2022-08-14 11:43:11.724")
    # pos1 line 1507 holds 21 ranges (anchor 0's are missing): dropped, not shifted.
    assert _posix("2022-08-14 11:43:27.799") not in logs["pos1"].times
    # pos2 line 1086 has 0,0,652.8,0,0,652.8 after its 24 ranges: kept, as its 24.
    pos2 = logs["pos2"]
    (row,) = np.flatnonzero(pos2.times == _posix("2022-08-14 12:09:17.839"))
    np.testing.assert_array_equal(pos2.ranges[row, 0], np.float32([6.91, 6.69, 6.92]))
    np.testing.assert_array_equal(pos2.ranges[row, 7], np.float32([5.71, 5.51, 5.92]))


def _offsets(logs, tags=lias.LIAS_TAGS, poses=lias.LIAS_STATIC_POSES):
    """``[5, 8, 3]``: median range minus geometric distance, per pose and link."""
    return np.stack(
        [
            np.median(log.ranges, axis=0)
            - lias.lias_link_distances(np.array(poses[name]), tags=tags)
            for name, log in logs.items()
        ]
    )


def test_the_static_ranges_fit_the_surveyed_poses(dev):
    """Every link reads a little long at every pose: per pose and link the median excess is
    -0.01..0.40 m (measured), 0.17-0.21 m over the links of a pose, 0.19 m over all."""
    _, logs = dev
    offsets = _offsets(logs)
    assert np.all((offsets > -0.05) & (offsets < 0.45)), offsets.min(axis=(1, 2))
    np.testing.assert_allclose(np.median(offsets.reshape(5, -1), axis=1), 0.18, atol=0.1)
    np.testing.assert_allclose(np.median(offsets), 0.18, atol=0.03)


def test_the_fit_rejects_mirrored_tags_and_a_yaw_in_radians(dev):
    """What the check tells apart: the tags mirrored (the upside-down body's full rotation
    applied) miss by -0.24..0.60 m at every pose; pos3's yaw 1.375 read as radians instead
    of degrees misses by -0.13..0.59 m."""
    _, logs = dev
    mirrored = _offsets(logs, tags=lias.LIAS_TAGS * [1, -1, 1])
    assert np.all(mirrored.min(axis=(1, 2)) < -0.1) and np.all(mirrored.max(axis=(1, 2)) > 0.45)
    radians = {**lias.LIAS_STATIC_POSES}
    x, y, _ = radians["pos3"]
    radians["pos3"] = (x, y, 1.375)
    pos3 = _offsets({"pos3": logs["pos3"]}, poses=radians)
    assert pos3.min() < -0.1 and pos3.max() > 0.5
