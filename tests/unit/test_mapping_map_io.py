"""Map files: map_server PGM + YAML (origin, row flip, thresholds), PNG, multi-level layers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from posekit.errors import DataError, FormatError
from posekit.mapping.map_io import (
    FREE_VALUE,
    OCCUPIED_VALUE,
    UNKNOWN_VALUE,
    map_image,
    read_map_server,
    write_map_png,
    write_map_server,
)
from posekit.mapping.multilevel import MultiLevelGrid
from posekit.mapping.occupancy_grid import OccupancyGrid, OccupancyGridConfig


def _grid_with_known_cells():
    grid = OccupancyGrid(OccupancyGridConfig(resolution=0.1), bounds=(-1.0, -2.0, 2.0, 1.0))
    for _ in range(4):  # 4 misses: log-odds -1.62, p = 0.165 < free_thresh
        grid.insert_scan(np.array([-0.45, -1.45, 0.0]), np.array([2.0]), np.array([0.0]))
    return grid


def _map_server_cell_world(pgm: np.ndarray, meta: dict, row: int, col: int) -> tuple[float, float]:
    """Where ROS map_server puts image pixel (row, col): map cell (col, height - row - 1)."""
    height = pgm.shape[0]
    ix, iy = col, height - row - 1
    res = meta["resolution"]
    return meta["origin"][0] + (ix + 0.5) * res, meta["origin"][1] + (iy + 0.5) * res


def test_known_cell_lands_where_map_server_puts_it(tmp_path):
    grid = _grid_with_known_cells()
    pgm_path = write_map_server(grid, tmp_path / "map.yaml")
    meta = yaml.safe_load((tmp_path / "map.yaml").read_text())
    assert meta["image"] == "map.pgm" and meta["negate"] == 0 and meta["mode"] == "trinary"
    assert meta["origin"] == [pytest.approx(-1.0), pytest.approx(-2.0), 0.0]
    pgm = cv2.imread(str(pgm_path), cv2.IMREAD_UNCHANGED)  # an independent PGM reader
    assert pgm.shape == (30, 30) and pgm.dtype == np.uint8
    rows, cols = np.nonzero(pgm == OCCUPIED_VALUE)
    assert len(rows) == 1
    x, y = _map_server_cell_world(pgm, meta, rows[0], cols[0])
    # the beam end (-0.45 + 2.0, -1.45) = (1.55, -1.45) is in the cell centred at (1.55, -1.45)
    assert (x, y) == (pytest.approx(1.55), pytest.approx(-1.45))
    # occupancy by the map_server formula p = (255 - v) / 255 with the YAML thresholds
    p = (255.0 - pgm.astype(float)) / 255.0
    assert p[rows[0], cols[0]] > meta["occupied_thresh"]
    free = p < meta["free_thresh"]
    assert free.sum() == 20  # the cells the beam crossed
    assert np.all(pgm[~free & (pgm != OCCUPIED_VALUE)] == UNKNOWN_VALUE)
    # free cells lie on the row of y = -1.45, between x = -0.45 and 1.45
    frow, fcol = np.nonzero(free)
    xs, ys = zip(*(_map_server_cell_world(pgm, meta, r, c) for r, c in zip(frow, fcol)))
    assert np.allclose(ys, -1.45) and min(xs) == pytest.approx(-0.45) and max(xs) == pytest.approx(1.45)


def test_map_server_round_trip(tmp_path):
    grid = _grid_with_known_cells()
    write_map_server(grid, tmp_path / "m.yaml")
    back = read_map_server(tmp_path / "m.yaml")
    assert back.resolution == 0.1 and back.origin == (pytest.approx(-1.0), pytest.approx(-2.0), 0.0)
    expected = np.full(grid.shape, -1, dtype=np.int8)
    p = grid.probability()
    expected[(p > 0.65) & grid.observed] = 100
    expected[(p < 0.196) & grid.observed] = 0
    np.testing.assert_array_equal(back.data, expected)
    hit = grid.cell_of(np.array([[1.55, -1.45]]))[0]
    assert back.data[hit[1], hit[0]] == 100


def test_png_is_north_up(tmp_path):
    grid = _grid_with_known_cells()
    write_map_png(grid, tmp_path / "map.png")
    img = cv2.imread(str(tmp_path / "map.png"), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_array_equal(img, map_image(grid, trinary=False))
    dark = np.unravel_index(np.argmin(img), img.shape)
    # y = -1.45 is the 6th row from the bottom of a 30-row map
    assert dark == (30 - 6, 25)
    assert img[0, 0] == UNKNOWN_VALUE and (img == FREE_VALUE).sum() == 0  # grey levels, not trinary


def test_bad_map_files(tmp_path):
    with pytest.raises(DataError, match="empty"):
        write_map_server(OccupancyGrid(), tmp_path / "empty.yaml")
    assert not (tmp_path / "empty.pgm").exists()
    (tmp_path / "a.yaml").write_text("image: a.pgm\nresolution: 0.1\n")
    with pytest.raises(FormatError, match="needs the key 'origin'"):
        read_map_server(tmp_path / "a.yaml")
    (tmp_path / "b.yaml").write_text("image: b.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    (tmp_path / "b.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes(10))
    with pytest.raises(FormatError, match="10 pixel bytes, expected 4 x 4"):
        read_map_server(tmp_path / "b.yaml")


def test_multilevel_layers_follow_floor_transitions(tmp_path):
    maps = MultiLevelGrid()
    angles = np.array([0.0, np.pi / 2])
    maps.insert_scan(np.zeros(3), np.array([1.0, 1.0]), angles)  # implicit level at z = 0
    assert maps.current_level.index == 0 and maps.current_level.z_floor == 0.0
    lv1 = maps.start_level(3.0)
    assert lv1.index == 1 and maps.current_level is lv1
    maps.insert_scan(np.zeros(3), np.array([2.0, 2.0]), angles)
    assert maps.start_level(0.3).index == 0  # back on the ground floor (within 0.5 m)
    assert maps.start_level(2.8).index == 1
    assert maps.start_level(6.1).index == 2 and len(maps.levels) == 3
    g0, g1 = maps.levels[0].grid, maps.levels[1].grid
    assert g0.scans_inserted == 1 and g1.scans_inserted == 1
    assert g0.probability()[tuple(g0.cell_of(np.array([[1.01, 0.0]]))[0][::-1])] > 0.6
    assert g1.probability()[tuple(g1.cell_of(np.array([[2.01, 0.0]]))[0][::-1])] > 0.6
    paths = maps.save(tmp_path)
    assert [p.name for p in paths] == ["map_level0.yaml", "map_level1.yaml"]  # level 2 saw no scan
    index = yaml.safe_load((tmp_path / "map_levels.yaml").read_text())
    assert [lv["z_floor"] for lv in index["levels"]] == [0.0, 3.0, 6.1]
    assert [lv["map"] for lv in index["levels"]] == ["map_level0.yaml", "map_level1.yaml", None]
    assert read_map_server(paths[1]).data.max() == 100
