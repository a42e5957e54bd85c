"""Dynamic-point rejection of the UAV scan-to-map matching (people in the free space)."""

from __future__ import annotations

import numpy as np

from posekit.uav.slam import MultiLevelScanMap, ScanMapConfig


def _room_scan(x: float, y: float, person: tuple[float, float] | None = None) -> np.ndarray:
    """Points (level frame, heading 0) of a 10 m square room seen from (x, y), with a 0.25 m person."""
    a = np.linspace(-np.pi, np.pi, 720, endpoint=False) + np.pi / 1440  # no beam exactly along an axis
    d = np.column_stack([np.cos(a), np.sin(a)])
    with np.errstate(divide="ignore"):
        tx = np.where(d[:, 0] > 0, (5 - x) / d[:, 0], (-5 - x) / d[:, 0])
        ty = np.where(d[:, 1] > 0, (5 - y) / d[:, 1], (-5 - y) / d[:, 1])
    r = np.minimum(tx, ty)
    if person is not None:
        rel = np.array([x, y]) - np.asarray(person)
        b = 2 * d @ rel
        c = rel @ rel - 0.25**2
        disc = b**2 - 4 * c
        s = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / 2, np.inf)
        r = np.where((s > 0) & (s < r), s, r)
    return r[:, None] * d


def test_people_in_mapped_free_space_are_rejected_and_walls_kept():
    m = MultiLevelScanMap(ScanMapConfig())
    m.level_for(0.0)
    for x, y in [(-2.0, -2.0), (0.0, -2.0), (2.0, -2.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (-2.0, 2.0)]:
        m.maybe_insert(_room_scan(x, y), np.array([x, y, 0.0]), force=True)
    pose = np.array([0.0, 0.0, 0.0])
    scan = _room_scan(0.0, 0.0, person=(1.5, 0.5))
    dynamic = m.dynamic_mask(scan, pose)
    near_person = np.hypot(scan[:, 0] - 1.5, scan[:, 1] - 0.5) < 0.3
    assert near_person.sum() > 10
    assert dynamic[near_person].mean() > 0.9  # the person is left out ...
    assert dynamic[~near_person].sum() == 0  # ... and no wall point
    match = m.match(scan, pose + [0.03, -0.02, 0.01])
    assert match.accepted and match.dynamic_points == dynamic.sum()
    np.testing.assert_allclose(match.xytheta, pose, atol=0.01)


def test_a_person_mapped_then_gone_is_removed_from_the_map():
    m = MultiLevelScanMap(ScanMapConfig())
    m.level_for(0.0)
    m.maybe_insert(_room_scan(-2.0, 0.0, person=(0.0, 0.0)), np.array([-2.0, 0.0, 0.0]), force=True)
    ghost = lambda: int((np.hypot(*m.active.points.T) < 0.35).sum())
    assert ghost() > 10
    for x, y in [(-2.0, -1.0), (-2.0, 1.0), (2.0, 0.0), (0.0, -2.0), (0.0, 2.0), (2.0, 1.0), (2.0, -1.0),
                 (-1.0, 2.0), (1.0, -2.0)]:
        m.maybe_insert(_room_scan(x, y), np.array([x, y, 0.0]), force=True)
    assert ghost() == 0
    walls = np.abs(m.active.points).max(axis=1)
    assert (np.abs(walls - 5.0) < 0.06).mean() > 0.99  # what is left is the room's walls
