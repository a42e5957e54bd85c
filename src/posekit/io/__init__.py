"""Readers and writers for every file format posekit understands.

``posekit.io.read(path)`` reads any of them in one call, detecting the format from the name and
the first bytes (:mod:`posekit.io.read_any`); the per-format readers and writers below are the
functions it calls.  Each format module defines ``FORMATS``: a list of
:class:`posekit.io.registry.FormatSpec`.  :mod:`posekit.io.registry` finds them, detects a file's
format and drives ``posekit info`` and ``posekit convert``.  Readers raise
:class:`posekit.errors.FormatError` naming file and line; writers write atomically (no partial
file on error).

Examples
--------
>>> from posekit import io
>>> log = io.read("../shared/data/laser/intel.clf.bz2")   # doctest: +SKIP
>>> io.write_tum(log.trajectory(), "odom.tum")   # doctest: +SKIP
"""

from posekit.io.bop import read_models_info, read_scene_camera, read_scene_gt
from posekit.io.carmen import read_carmen, read_carmen_trajectory, stream_carmen, write_carmen
from posekit.io.dpslam import read_dpslam, read_dpslam_trajectory
from posekit.io.g2o import read_g2o, write_g2o
from posekit.io.image_files import read_image, read_image_array
from posekit.io.isam import read_isam, write_isam
from posekit.io.kitti import read_kitti, write_kitti
from posekit.io.mines import read_mines
from posekit.io.opencv_calibration import (
    CameraCalibration,
    read_camera_calibration,
    read_stereo_calibration,
    write_camera_calibration,
    write_stereo_calibration,
)
from posekit.io.pcd import read_pcd, write_pcd
from posekit.io.ply import read_ply_cloud, read_ply_mesh, write_ply
from posekit.io.read_any import MapServerFile, known_formats, read
from posekit.io.registry import FormatSpec, all_formats, convert, detect, get_format
from posekit.io.relations import read_relations, write_relations
from posekit.io.rosbag import read_laser_scans, read_odometry, write_odometry
from posekit.io.rosbag_laserlog import read_laserlog, write_laserlog
from posekit.io.scan_folder import LidarFrame, ScanFolder, open_scan_folder, read_kitti_bin
from posekit.io.tum import read_tum, write_tum
from posekit.io.uavlog import read_uavlog, write_uavlog
from posekit.io.vtk import read_vtk, read_vtk_cloud, write_vtk

__all__ = [
    "CameraCalibration",
    "FormatSpec",
    "LidarFrame",
    "MapServerFile",
    "ScanFolder",
    "all_formats",
    "convert",
    "detect",
    "get_format",
    "known_formats",
    "open_scan_folder",
    "read",
    "read_camera_calibration",
    "read_carmen",
    "read_carmen_trajectory",
    "read_dpslam",
    "read_dpslam_trajectory",
    "read_g2o",
    "read_image",
    "read_image_array",
    "read_isam",
    "read_kitti",
    "read_kitti_bin",
    "read_laser_scans",
    "read_laserlog",
    "read_mines",
    "read_models_info",
    "read_odometry",
    "read_pcd",
    "read_ply_cloud",
    "read_ply_mesh",
    "read_relations",
    "read_scene_camera",
    "read_scene_gt",
    "read_stereo_calibration",
    "read_tum",
    "read_uavlog",
    "read_vtk",
    "read_vtk_cloud",
    "stream_carmen",
    "write_camera_calibration",
    "write_carmen",
    "write_g2o",
    "write_isam",
    "write_kitti",
    "write_laserlog",
    "write_odometry",
    "write_pcd",
    "write_ply",
    "write_relations",
    "write_stereo_calibration",
    "write_tum",
    "write_uavlog",
    "write_vtk",
]
