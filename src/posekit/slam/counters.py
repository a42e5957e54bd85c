"""The counters of a SLAM run (:attr:`posekit.slam.pipeline.SlamResult.counts`)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

__all__ = ["EVENT_COUNTERS", "SlamCounts"]

#: Counters of events that most runs never see; :meth:`SlamCounts.to_dict` leaves them out while
#: they are zero (the keys ``metrics.json`` has always had).
EVENT_COUNTERS = ("edges_refined", "edges_kept", "local_check_uninformative", "closures_waiting",
                  "closures_unconfirmed", "closures_confirmed")


@dataclass(kw_only=True)
class SlamCounts:
    """What a SLAM run counted; every counter is present and starts at zero.

    Attributes
    ----------
    scans
        Scans processed.
    no_returns
        Scans without a single valid return.
    time_gaps
        Consecutive scans further apart than ``keyframes.max_time_gap``.
    keyframes
        Scans that became pose-graph nodes.
    candidates
        Loop-closure candidates drawn (before verification).
    verified
        Loop edges added to the graph.
    optimizations
        Incremental back-end optimisations.
    edges_refined, edges_kept
        Odometry edges re-measured by ICP, and those whose ICP failed a test
        (``keyframes.refine_edges``).
    local_check_uninformative
        Local checks with too little overlap to tell (the closure kept as it was).
    closures_waiting, closures_unconfirmed, closures_confirmed
        Verified closures held for a second, agreeing one; those that none confirmed; those that
        entered the graph as a confirmed pair.
    odometry_status
        Scans per front-end status (``first``, ``matched``, ``failed`` ...), set by the result.
    closures_in_graph
        Closures the final robust back-end kept, set by the result.
    """

    scans: int = 0
    no_returns: int = 0
    time_gaps: int = 0
    keyframes: int = 0
    candidates: int = 0
    verified: int = 0
    optimizations: int = 0
    edges_refined: int = 0
    edges_kept: int = 0
    local_check_uninformative: int = 0
    closures_waiting: int = 0
    closures_unconfirmed: int = 0
    closures_confirmed: int = 0
    odometry_status: dict[str, int] = field(default_factory=dict)
    closures_in_graph: int = 0

    def copy(self) -> SlamCounts:
        """An independent copy (the status dict copied too)."""
        return replace(self, odometry_status=dict(self.odometry_status))

    def to_dict(self) -> dict[str, Any]:
        """The counters as plain data for ``metrics.json``: every counter, except the
        :data:`EVENT_COUNTERS` while they are zero."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in EVENT_COUNTERS and value == 0:
                continue
            out[f.name] = dict(value) if isinstance(value, dict) else value
        return out
