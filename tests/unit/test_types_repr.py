"""Big objects print as one short line (``print(laser_log)`` used to emit megabytes)."""

from __future__ import annotations

import numpy as np

from posekit.types.imu import ImuSample, ImuSeries
from posekit.types.laserlog import LaserLog, OdometryRecord, ScanRecord
from posekit.types.posegraph import PoseGraph
from posekit.types.scan import LaserScan
from posekit.types.trajectory import Trajectory


def _log(n: int) -> LaserLog:
    ranges = np.full(361, 2.0)
    ranges[:10] = np.inf
    records = []
    for k in range(n):
        scan = LaserScan(ranges=ranges, angle_min=-np.pi / 2, angle_increment=np.pi / 360, time=10.0 + k,
                         range_max=80.0)
        records += [OdometryRecord(pose_xytheta=[k, 0.0, 0.0], ipc_ts=10.0 + k),
                    ScanRecord(scan=scan, laser_pose_xytheta=[k, 0.0, 0.0], odom_pose_xytheta=[k, 0.0, 0.0],
                               ipc_ts=10.0 + k)]
    return LaserLog.from_records(records, source="log.clf")


def test_laser_log_and_scan_reprs_are_one_short_line():
    log = _log(500)
    text = repr(log)
    assert text == ("LaserLog(source='log.clf', 500 scans, 500 odometry, 0 wheel ticks, 0 params, "
                    "t=[10.000, 509.000] s)")
    assert repr(log.scans[0].scan) == "LaserScan(t=10.0, 361 beams over 180.0 deg from -90.0 deg, 351 valid, range [0, 80] m)"
    assert repr(log.scans[1]) == "ScanRecord(FLASER, t=11.0, 361 beams, laser pose [1.0, 0.0, 0.0])"


def test_trajectory_graph_and_imu_reprs():
    traj = Trajectory.from_xytheta(np.arange(4.0), [[0, 0, 0], [3, 4, 0], [3, 4, 1], [3, 5, 1]])
    assert repr(traj) == "Trajectory(4 SE(2) poses, t=[0.0, 3.0] s, path 6.000 m)"
    graph = PoseGraph(dim=2, ids=np.arange(3), poses=np.repeat(np.eye(3)[None], 3, axis=0),
                      edges=np.array([[0, 1], [1, 2], [0, 2]]), measurements=np.repeat(np.eye(3)[None], 3, axis=0),
                      information=np.repeat(np.eye(3)[None], 3, axis=0), is_loop=np.array([False, False, True]))
    assert repr(graph) == "PoseGraph(SE(2), 3 nodes, 3 edges of which 1 loops, 0 priors)"
    imu = ImuSeries.from_samples([ImuSample(time=t, angular_velocity=np.zeros(3), linear_acceleration=np.zeros(3))
                                  for t in (1.0, 1.5)])
    assert repr(imu) == "ImuSeries(2 samples, t=[1.0, 1.5] s)"
