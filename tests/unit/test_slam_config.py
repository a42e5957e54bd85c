"""The SLAM settings reach every tuning value (config file, --set, sweeps); the counters' JSON."""

from __future__ import annotations

import pytest

from posekit.config import config_to_dict, load_config, override
from posekit.slam import SlamConfig, SlamCounts
from posekit.slam.config import local_check_icp_config, refinement_icp_config
from posekit.slam.counters import EVENT_COUNTERS


def test_loop_closure_icp_settings_are_fields_with_the_former_defaults():
    cfg = SlamConfig()
    assert cfg.loop.icp == refinement_icp_config() == cfg.keyframes.refine_icp
    assert cfg.loop.local_check_icp == local_check_icp_config()
    assert cfg.loop.icp.search.max_distance == 0.3 and cfg.loop.icp.covariance.enabled
    assert not cfg.loop.local_check_icp.covariance.enabled
    assert cfg.loop.lever_arm == 3.0 and cfg.backend.rel_tol == 1e-4


def test_nested_icp_settings_can_be_overridden_and_round_trip():
    cfg = override(SlamConfig(), {"loop.icp.search.max_distance": 0.4, "loop.lever_arm": 2.0,
                                  "keyframes.refine_icp.convergence.max_iterations": 10})
    assert cfg.loop.icp.search.max_distance == 0.4 and cfg.loop.lever_arm == 2.0
    assert cfg.keyframes.refine_icp.convergence.max_iterations == 10
    assert cfg.loop.local_check_icp == local_check_icp_config()  # a separate setting
    assert load_config(SlamConfig, config_to_dict(cfg)) == cfg


def test_counters_start_at_zero_and_write_the_former_keys():
    counts = SlamCounts()
    assert counts.scans == 0 and counts.closures_confirmed == 0 and counts.odometry_status == {}
    plain = counts.to_dict()
    assert not set(EVENT_COUNTERS) & set(plain)  # events that never happened are not written
    assert list(plain) == ["scans", "no_returns", "time_gaps", "keyframes", "candidates", "verified",
                           "optimizations", "odometry_status", "closures_in_graph"]
    counts.closures_waiting += 1
    counts.odometry_status["matched"] = 3
    copy = counts.copy()
    copy.odometry_status["failed"] = 1
    assert counts.to_dict()["closures_waiting"] == 1 and "failed" not in counts.odometry_status


def test_a_set_item_with_an_exponent_and_no_point_is_a_number():
    # PyYAML (YAML 1.1) reads "1e-5" as a string; `--set ...=1e-5` must still give the float
    from posekit.cli.common import parse_set_items
    from posekit.errors import ConfigError

    items = parse_set_items(["loop.icp.convergence.translation_tol=1e-5", "loop.lever_arm=2E+0",
                             "backend.rel_tol=.5e-3"])
    cfg = override(SlamConfig(), items)
    assert cfg.loop.icp.convergence.translation_tol == 1e-5 and cfg.loop.lever_arm == 2.0
    assert cfg.backend.rel_tol == 5e-4
    with pytest.raises(ConfigError, match="loop.lever_arm: expected a number, got '1e'"):
        override(SlamConfig(), parse_set_items(["loop.lever_arm=1e"]))
