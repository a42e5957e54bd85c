"""Evaluation of estimates against references.

- :mod:`posekit.eval.trajectory_metrics` -- absolute trajectory error (with none, SE(2), SE(3)
  or Sim(3) Umeyama alignment), relative pose error, and the Kümmerle et al. (2009) relation
  metric for SLAM results.
- :mod:`posekit.eval.trajectory_compare` -- APE and RPE as evo computes them (pose relations
  ``trans_part``/``rot_part``/``angle_deg``/``angle_rad``/``full``, ``origin``/SE(3)/Sim(3)
  alignment), what ``posekit traj`` reports.
"""
