"""Maps of a real laser log with GMapping-corrected poses (Radish csail, 406 scans x 361 beams)."""

from __future__ import annotations

import numpy as np
import pytest

from posekit.mapping.line_map import LineMap, align_pose
from posekit.mapping.line_segments import extract_segments
from posekit.mapping.map_io import read_map_server, write_map_server
from posekit.mapping.occupancy_grid import render_occupancy_grid


@pytest.fixture(scope="module")
def csail():
    from conftest import data_path

    from posekit.io.carmen import read_carmen

    log = read_carmen(data_path("laser/radish_corrected/csail-corrected.log.gz"))
    _, poses = log.scan_poses("laser")
    return log, poses, log.ranges_array(), log.scans[0].scan


def _endpoints_in_occupied(grid, poses, ranges, scan):
    ang = poses[:, 2:3] + scan.angles
    ok = np.isfinite(ranges) & (ranges <= min(scan.range_max, grid.config.usable_range))
    ex = poses[:, 0:1] + ranges * np.cos(ang)
    ey = poses[:, 1:2] + ranges * np.sin(ang)
    cells = grid.cell_of(np.column_stack((ex[ok], ey[ok])))
    return float(np.mean(grid.probability()[cells[:, 1], cells[:, 0]] > 0.65))


def test_corrected_poses_give_a_sharp_grid(csail, tmp_path):
    _, poses, ranges, scan = csail
    grid = render_occupancy_grid(poses, ranges, scan.angles, range_max=scan.range_max)
    aligned = _endpoints_in_occupied(grid, poses, ranges, scan)
    rng = np.random.default_rng(0)
    noisy = poses + np.column_stack((rng.normal(0, 0.05, (len(poses), 2)), rng.normal(0, 0.01, len(poses))))
    blurred = render_occupancy_grid(noisy, ranges, scan.angles, range_max=scan.range_max)
    # measured: 0.79 of the beam end points land in occupied cells with the corrected poses,
    # 0.48 with 5 cm / 0.6 deg of pose noise; the blurred map also has more occupied cells
    assert aligned > 0.75
    assert _endpoints_in_occupied(blurred, noisy, ranges, scan) < 0.6
    assert np.sum(blurred.probability() > 0.65) > 0.9 * np.sum(grid.probability() > 0.65)
    write_map_server(grid, tmp_path / "csail.yaml")
    back = read_map_server(tmp_path / "csail.yaml")
    assert np.sum(back.data == 100) == np.sum((grid.probability() > 0.65) & grid.observed)


def test_line_map_and_pso_on_real_scans(csail):
    log, poses, _, _ = csail
    segs = [extract_segments(s.scan.points()) for s in log.scans]
    per_scan = np.mean([len(s) for s in segs])
    fit = np.mean(np.concatenate([s.rms for s in segs if len(s)]))
    assert 3 < per_scan < 15 and fit < 0.02  # measured: 7.8 segments per scan, 13 mm RMS fit
    rng = np.random.default_rng(1)
    lmap = LineMap()
    before, after = [], []
    for k, (seg, pose) in enumerate(zip(segs, poses)):
        if k >= 60 and k % 25 == 0:
            start = pose + np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-0.05, 0.05)])
            res = align_pose(lmap, seg, start, (0.3, 0.3, 0.09), rng=rng)
            before.append(np.hypot(*(start[:2] - pose[:2])))
            after.append(np.hypot(*(res.pose[:2] - pose[:2])))
        lmap.add_frame(seg, pose)
    before, after = np.array(before), np.array(after)
    assert len(before) >= 12
    assert np.median(after) < 0.5 * np.median(before)
