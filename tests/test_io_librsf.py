"""libRSF's text datasets: a written file read back, clear errors, the development log
(Indoor_UWB) as its README describes it, and the odometry convention checked by dead
reckoning against the ground truth."""

import numpy as np
import pytest

from jaxloc import io

TEXT = """\
range2 0.5 2.75 0.01 -0.02 2.365 107 0
odom2diff 0.5 0.20 0.30 0 0.0785 0.0001 0.0002 0.0003

pseudorange2  1693918993.96  245861.5  0.04  -7.366  3.455  00:11:CE:01:65:2D
range2 1.0 1.25 0.02 2.385 -0.005 109 3
"""


def test_a_written_file_reads_back(tmp_path):
    path = tmp_path / "input.txt"
    path.write_text(TEXT)
    log = io.load_librsf(path)
    np.testing.assert_array_equal(log.ranges.times, [0.5, 1.0])
    np.testing.assert_array_equal(log.ranges.ranges, np.float32([2.75, 1.25]))
    np.testing.assert_array_equal(log.ranges.variances, np.float32([0.01, 0.02]))
    np.testing.assert_array_equal(log.ranges.anchors, np.float32([[-0.02, 2.365], [2.385, -0.005]]))
    assert list(log.ranges.anchor_ids) == ["107", "109"]
    assert log.pseudoranges.times.dtype == np.float64
    np.testing.assert_array_equal(log.pseudoranges.times, [1693918993.96])
    np.testing.assert_array_equal(log.pseudoranges.ranges, [245861.5])
    assert log.pseudoranges.ranges.dtype == np.float64  # clock offsets reach 1e7 m
    assert list(log.pseudoranges.anchor_ids) == ["00:11:CE:01:65:2D"]
    np.testing.assert_array_equal(log.odometry.speeds, np.float32([[0.2, 0.3, 0.0]]))
    np.testing.assert_array_equal(log.odometry.half_track, np.float32([0.0785]))
    np.testing.assert_array_equal(log.odometry.variances, np.float32([[1e-4, 2e-4, 3e-4]]))


def test_a_file_without_a_record_type_gives_it_zero_rows(tmp_path):
    path = tmp_path / "ranges.txt"
    path.write_text("range2 0.5 2.75 0.01 -0.02 2.365 107 0\n")
    log = io.load_librsf(path)
    assert log.odometry.speeds.shape == (0, 3) and log.pseudoranges.anchors.shape == (0, 2)


@pytest.mark.parametrize(
    "line, message",
    [
        ("gnss3 0.5 1 2 3", "unknown record type 'gnss3'"),
        ("range2 0.5 2.75 0.01", "range2 needs 7 values, got 3"),
        ("range2 0.5 abc 0.01 -0.02 2.365 107 0", "non-numeric value in range2"),
        ("odom2diff 0.5 nan 0.3 0 0.0785 0 0 0", "NaN or infinite value in odom2diff"),
    ],
)
def test_malformed_lines_name_the_file_and_line(tmp_path, line, message):
    path = tmp_path / "bad.txt"
    path.write_text(f"range2 0.5 2.75 0.01 -0.02 2.365 107 0\n{line}\n")
    with pytest.raises(ValueError, match=f"bad.txt:2: {message}"):
        io.load_librsf(path)


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(ValueError, match="libRSF file not found"):
        io.load_librsf(tmp_path / "nowhere.txt")
    (tmp_path / "empty.txt").write_text("\n")
    with pytest.raises(ValueError, match="no range2 / pseudorange2 / odom2diff records"):
        io.load_librsf(tmp_path / "empty.txt")
    with pytest.raises(ValueError, match="no point2 records"):
        io.load_librsf_truth(tmp_path / "empty.txt")


def test_twists_invert_the_libRSF_wheel_columns():
    rng = np.random.default_rng(0)
    v, omega, b = rng.normal(size=5), rng.normal(size=5), np.float32(0.0785)
    speeds = np.stack([v - b * omega, v + b * omega, np.zeros(5)], axis=-1).astype(np.float32)
    odometry = io.WheelOdometry(np.arange(5.0), speeds, np.full(5, b), np.zeros((5, 3)))
    np.testing.assert_allclose(io.librsf_twists(odometry), np.stack([v, omega], -1), rtol=1e-5)
    with pytest.raises(ValueError, match="b must be > 0"):
        io.librsf_twists(odometry._replace(half_track=np.zeros(5, np.float32)))


@pytest.fixture(scope="module")
def indoor(data_subdir):
    folder = data_subdir("uwb_librsf/Indoor_UWB")
    log = io.load_librsf(f"{folder}/Indoor_UWB_Input.txt")
    return log, io.load_librsf_truth(f"{folder}/Indoor_UWB_GT.txt")


def test_the_development_log_is_as_its_readme_describes(indoor):
    (log, (truth_times, truth)) = indoor
    assert log.ranges.ranges.shape == (233,) and log.odometry.speeds.shape == (233, 3)
    assert truth.shape == (233, 2) and log.pseudoranges.ranges.shape == (0,)
    np.testing.assert_allclose(np.diff(log.odometry.times).mean(), 0.128, atol=1e-3)
    np.testing.assert_array_equal(truth_times, log.odometry.times)
    anchors = {
        "105": (-0.02, -0.01),
        "107": (-0.02, 2.365),
        "108": (2.385, 2.36),
        "109": (2.385, -0.005),
    }
    assert set(log.ranges.anchor_ids) == set(anchors)
    for name, position in anchors.items():
        at = log.ranges.anchors[log.ranges.anchor_ids == name]
        np.testing.assert_array_equal(at, np.broadcast_to(np.float32(position), at.shape))


def _dead_reckoning_rmse(times, twists, truth) -> float:
    """Unicycle dead reckoning from the first true position, at the start heading (of
    720) that fits the truth best; RMSE of the positions."""
    dt = np.diff(times)
    best = np.inf
    for heading in np.linspace(-np.pi, np.pi, 720, endpoint=False):
        theta = heading + np.concatenate([[0.0], np.cumsum(dt * twists[1:, 1])])
        step = dt[:, None] * twists[1:, :1] * np.stack([np.cos(theta[:-1]), np.sin(theta[:-1])], -1)
        path = truth[0] + np.concatenate([np.zeros((1, 2)), np.cumsum(step, axis=0)])
        best = min(best, float(np.sqrt(np.mean(np.sum((path - truth) ** 2, axis=-1)))))
    return best


def test_the_libRSF_convention_dead_reckons_the_truth(indoor):
    """With libRSF's convention the odometry alone follows the 30 s drive to about 7 cm
    RMSE; read as labelled (right, left, full wheelbase) it is off by about a metre."""
    log, (_, truth) = indoor
    twists = io.librsf_twists(log.odometry)
    speeds, b = log.odometry.speeds, log.odometry.half_track
    labelled = np.stack([(speeds[:, 0] + speeds[:, 1]) / 2, (speeds[:, 0] - speeds[:, 1]) / b], -1)
    ours = _dead_reckoning_rmse(log.odometry.times, twists, truth)
    literal = _dead_reckoning_rmse(log.odometry.times, labelled, truth)
    assert ours < 0.08 and literal > 0.9, (ours, literal)
