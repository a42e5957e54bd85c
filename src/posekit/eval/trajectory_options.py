"""The option values of evo-style trajectory comparison (:mod:`posekit.eval.trajectory_compare`).

Kept apart, free of numpy, so that the command line (``posekit traj``) offers the same choices
without importing the metrics when it only builds its parser.
"""

from __future__ import annotations

__all__ = ["ALIGN_METHODS", "DELTA_UNIT_NAMES", "POSE_RELATIONS"]

ALIGN_METHODS = ("none", "origin", "se2", "se3", "sim3")
POSE_RELATIONS = ("trans_part", "rot_part", "angle_deg", "angle_rad", "full")
DELTA_UNIT_NAMES = {"f": "frames", "m": "meters", "s": "seconds"}
"""evo's short delta units (``-u f|m``; ``s`` for seconds) -> the names of :mod:`trajectory_metrics`."""
