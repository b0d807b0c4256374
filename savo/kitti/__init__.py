"""Reading and writing real KITTI files (odometry and raw layouts); numpy only.

Conventions: ``T_a_b`` (4x4 float64) maps points from frame b into frame a, metres.
Every reader raises :class:`savo.errors.DataError` naming the file, the line where
it applies, and what was expected. Writers are atomic (temp name, then rename).
"""

from savo.kitti.calib import (
    raw_T_cam_imu,
    read_cam_to_cam,
    read_imu_to_velo,
    read_odometry_calib,
    read_velo_to_cam,
    write_cam_to_cam,
    write_imu_to_velo,
    write_odometry_calib,
    write_velo_to_cam,
)
from savo.kitti.discovery import (
    Stream,
    default_odometry_camera,
    discover,
    find_odometry_sequences,
    find_raw_drives,
    stream_image_size,
    stream_intrinsics,
    stream_poses,
    stream_timestamps,
    tree_layouts,
)
from savo.kitti.images import as_rgb, decode_image, read_image, write_png
from savo.kitti.oxts import OXTS_FIELDS, oxts_to_poses, read_oxts, write_oxts
from savo.kitti.poses import read_poses, write_poses
from savo.kitti.times import read_times, read_timestamps, write_times, write_timestamps
from savo.kitti.velodyne import read_velodyne, velodyne_depth, write_velodyne

__all__ = [
    "Stream", "default_odometry_camera", "discover", "find_odometry_sequences", "find_raw_drives",
    "stream_image_size", "stream_intrinsics", "stream_poses", "stream_timestamps", "tree_layouts",
    "OXTS_FIELDS", "as_rgb", "decode_image", "oxts_to_poses", "raw_T_cam_imu", "read_cam_to_cam", "read_image",
    "read_imu_to_velo", "read_odometry_calib", "read_oxts", "read_poses", "read_times",
    "read_timestamps", "read_velo_to_cam", "read_velodyne", "velodyne_depth", "write_cam_to_cam",
    "write_imu_to_velo", "write_odometry_calib", "write_oxts", "write_png", "write_poses",
    "write_times", "write_timestamps", "write_velo_to_cam", "write_velodyne",
]
