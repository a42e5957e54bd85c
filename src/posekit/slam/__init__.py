"""2D graph SLAM on laser logs: keyframes from local-map odometry, loop closures verified by
branch-and-bound correlative matching and ICP, and a robust (max-mixture) incremental back-end.

Modules: :mod:`.config`, :mod:`.keyframes`, :mod:`.loop_candidates`, :mod:`.correlative`,
:mod:`.loop_closure`, :mod:`.pipeline`, :mod:`.counters`, :mod:`.evaluate` (Kümmerle relations from corrected logs).
The results folder of ``posekit slam`` is written by :mod:`posekit.apps.slam_report`.
"""

from posekit.slam.config import SlamConfig
from posekit.slam.counters import SlamCounts
from posekit.slam.pipeline import SlamPipeline, SlamResult, run_slam

__all__ = ["SlamConfig", "SlamCounts", "SlamPipeline", "SlamResult", "run_slam"]
