"""Boundary loaders and writers: CARMEN logs, the Wean Hall map and logs, TUM trajectories,
libRSF's and LIAS's UWB datasets.

These run outside ``jit`` and return NumPy arrays (float32 for data, float64 for
timestamps); every loader takes an explicit path (the shared datasets live in
``../shared/data`` relative to the project root, see :func:`default_data_root`) and
raises ``ValueError`` naming the file and line on malformed input.

Example:
    >>> from jaxloc import io
    >>> log_path, map_path = io.carmen_paths("intel", io.default_data_root())  # doctest: +SKIP
    >>> log = io.load_carmen(log_path)  # doctest: +SKIP
    >>> io.write_tum("odometry.tum", log.timestamps[:100], log.odometry[:100])  # doctest: +SKIP
    True
    >>> timestamps, poses = io.read_tum("odometry.tum")  # doctest: +SKIP
    >>> poses.shape  # doctest: +SKIP
    (100, 3)
"""

from jaxloc.io import ble_uca
from jaxloc.io.carmen import (
    CARMEN_DATASETS,
    CarmenLog,
    carmen_beam_angles,
    carmen_paths,
    chain_increments,
    default_data_root,
    honest_increments,
    load_carmen,
    relative_poses,
)
from jaxloc.io.lias import (
    LIAS_ANCHORS,
    LIAS_SPLITS,
    LIAS_STATIC_POSES,
    LIAS_TAG_HEIGHT,
    LIAS_TAGS,
    LiasRanges,
    LiasTruth,
    body_x_heading,
    lias_link_distances,
    lias_paths,
    lias_tag_positions,
    load_lias_mocap,
    load_lias_ranges,
)
from jaxloc.io.librsf import (
    LIBRSF_KINDS,
    LibrsfLog,
    RangeEpochs,
    RangeRecords,
    WheelOdometry,
    librsf_epochs,
    librsf_twists,
    load_librsf,
    load_librsf_truth,
)
from jaxloc.io.tum import (
    TimestampWarning,
    quaternion_to_yaw,
    read_tum,
    write_tum,
    yaw_to_quaternion,
)
from jaxloc.io.uwb_runs import (
    UWB_DATASETS,
    UWB_SPLITS,
    UwbRun,
    lias_static_poses,
    load_uwb_runs,
)
from jaxloc.io.wean import (
    WEAN_NO_RETURN_CM,
    WeanLog,
    WeanMap,
    load_wean_log,
    load_wean_map,
    wean_beam_angles,
    wean_to_ros_data,
)

__all__ = [
    "ble_uca",
    "CARMEN_DATASETS",
    "CarmenLog",
    "carmen_beam_angles",
    "carmen_paths",
    "chain_increments",
    "default_data_root",
    "honest_increments",
    "load_carmen",
    "relative_poses",
    "LIBRSF_KINDS",
    "LibrsfLog",
    "RangeEpochs",
    "RangeRecords",
    "WheelOdometry",
    "librsf_epochs",
    "librsf_twists",
    "load_librsf",
    "load_librsf_truth",
    "LIAS_ANCHORS",
    "LIAS_SPLITS",
    "LIAS_STATIC_POSES",
    "LIAS_TAG_HEIGHT",
    "LIAS_TAGS",
    "LiasRanges",
    "LiasTruth",
    "body_x_heading",
    "lias_link_distances",
    "lias_paths",
    "lias_tag_positions",
    "load_lias_mocap",
    "load_lias_ranges",
    "UWB_DATASETS",
    "UWB_SPLITS",
    "UwbRun",
    "lias_static_poses",
    "load_uwb_runs",
    "read_tum",
    "TimestampWarning",
    "write_tum",
    "yaw_to_quaternion",
    "quaternion_to_yaw",
    "WEAN_NO_RETURN_CM",
    "WeanLog",
    "WeanMap",
    "load_wean_log",
    "load_wean_map",
    "wean_beam_angles",
    "wean_to_ros_data",
]
