"""UAV worlds from the real floor plans in ../shared/data (skip without them)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from posekit.apps.plan_worlds import load_plan_world
from posekit.apps.uav_mission import MissionSettings, mission_world, run_mission
from posekit.sim.plan_mission import TourConfig
from posekit.sim.raycast import cast_rays
from posekit.uav.evaluate import map_quality


@pytest.fixture
def intel(shared_data):
    shared_data("laser/radish_corrected/intel-corrected.log.gz")
    return load_plan_world("intel")  # cached for the process


def test_intel_world_and_mission_are_consistent(intel):
    pw = intel.plan_world
    world = pw.world
    assert world.grid is not None and world.grid.glass.any()
    assert len(world.levels) == 2 and world.levels[1].z_floor == pytest.approx(3.0)
    # the Intel lab is about 30 m × 30 m of which ~500 m² were driven through
    area = pw.plan.free.sum() * pw.plan.resolution**2
    assert 350.0 < area < 700.0
    # every straight leg of the mission keeps the line clearance to the walls
    clear = pw.plan.clearance()
    pts = np.array([[w.x, w.y, w.z] for w in intel.mission])
    for a, b in itertools.pairwise(pts):
        xy = a[:2] + np.linspace(0, 1, 300)[:, None] * (b[:2] - a[:2])
        ij = np.floor((xy - pw.plan.origin_xy) / pw.plan.resolution).astype(int)
        assert clear[ij[:, 1], ij[:, 0]].min() >= TourConfig().line_clearance - pw.plan.resolution / 2
    # from the take-off point the horizontal beams hit walls within the building
    o = np.tile([pts[1, 0], pts[1, 1], 1.2], (72, 1))
    a = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    r = cast_rays(world, o, np.column_stack([np.cos(a), np.sin(a), np.zeros(72)]), max_range=30.0)
    assert np.isfinite(r).mean() > 0.9 and r[np.isfinite(r)].max() < 30.0


@pytest.mark.slow
def test_intel_first_minute_with_people_and_artefacts(intel):
    out = run_mission(MissionSettings(world="intel", seed=1, duration=45.0))
    e = out.errors
    assert out.log.meta["pedestrians"] == 6 and out.log.meta["artefacts"]
    assert e.horizontal_ate_rmse < 0.05 and e.yaw_max_deg < 1.0 and e.altitude_rmse < 0.03
    assert out.log.ground_truth is not None
    mq = map_quality(out.result, out.log.ground_truth, mission_world("intel")[0])
    assert mq.within_10cm > 0.9 and mq.outliers_30cm < 0.02
