"""Indoor UAV pose estimation with a mirrored 2D laser, an IMU and a barometer.

After Shen/Michael/Kumar (2011, 2013) and Grzonka/Grisetti/Burgard (2009, 2012), as described
in ``designs/000``: the 2.5D projection (:mod:`.projection`), altitude from floor/ceiling beams
with Kalman filters and a barometer fallback (:mod:`.altitude`), a pose EKF whose IMU
prediction carries roll/pitch (:mod:`.pose_ekf`), scan-to-map matching on a multi-level map
(:mod:`.slam`), a pose graph per map level (:mod:`.keyframe_graph`), and the pipeline that runs
them on a log (:mod:`.pipeline`).  The log and the mirrored laser's virtual lasers are data
types (:mod:`posekit.types.uav_log`, :mod:`posekit.types.laser_geometry`).
"""
