"""Folders of planar laser scans (io/laser_scan_folder.py) as inputs of ``odometry`` / ``slam``, and
the registry's scan-folder formats (2D and 3D) that ``posekit info`` lists and detects (issue 23)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from posekit.apps.info import formats, summarize_file
from posekit.apps.log_inputs import read_odometry_inputs
from posekit.cli.main import main
from posekit.errors import DataError, FormatError
from posekit.io.laser_scan_folder import (
    laser_scan_from_points,
    open_laser_scan_folder,
    read_laser_scan_folder,
    read_scan_points,
)
from posekit.io.pcd_write import write_pcd
from posekit.io.ply_write import write_ply
from posekit.io.registry import detect
from posekit.io.tum import write_tum
from posekit.types.cloud import PointCloud
from posekit.types.trajectory import Trajectory


def _beams(n: int, angle_min: float, step: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    angles = angle_min + step * np.arange(n)
    return angles, rng.uniform(0.5, 20.0, n)


def _xy(angles: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    return np.column_stack([ranges * np.cos(angles), ranges * np.sin(angles)])


def test_points_back_to_beams_with_gaps_and_nearest_return():
    rng = np.random.default_rng(0)
    angles, ranges = _beams(271, np.radians(-135.0), np.radians(1.0), rng)  # a 270-degree scanner
    keep = np.ones(271, bool)
    keep[[0, 1, 50, 51, 52, 200]] = False  # no return on these beams: no point in the file
    pts = _xy(angles[keep], ranges[keep])
    near = _xy(angles[[100]], ranges[[100]] * 0.5)  # a second, nearer point in beam 100
    scan = laser_scan_from_points(np.vstack([pts, near]), time=3.5)
    assert scan.beam_count == 269 and scan.time == 3.5  # beams 2..270: the first valid beam starts the grid
    assert scan.angle_min == pytest.approx(np.radians(-133.0), abs=1e-12)
    assert scan.angle_increment == pytest.approx(np.radians(1.0), abs=1e-13)
    expected = ranges[2:].copy()
    expected[[48, 49, 50, 198]] = np.nan  # beams 50, 51, 52, 200: nan (no valid reading)
    expected[98] = ranges[100] * 0.5  # the nearer of the two points of beam 100
    np.testing.assert_allclose(scan.ranges, expected, rtol=1e-13, equal_nan=True)


def test_a_scan_across_plus_minus_pi_stays_in_one_piece():
    rng = np.random.default_rng(1)
    angles, ranges = _beams(91, np.radians(135.0), np.radians(1.0), rng)  # 135 .. 225 degrees
    scan = laser_scan_from_points(_xy(angles, ranges))
    assert scan.beam_count == 91
    assert scan.angle_min == pytest.approx(np.radians(135.0), abs=1e-12)
    np.testing.assert_allclose(scan.ranges, ranges, rtol=1e-13)


def test_out_of_plane_points_warn_and_an_empty_scan_is_an_error(caplog):
    pts = np.column_stack([_xy(np.linspace(-1, 1, 20), np.full(20, 2.0)), np.full(20, 0.4)])
    with caplog.at_level(logging.WARNING):
        scan = laser_scan_from_points(pts, source="tilted.pcd")
    assert scan.beam_count == 20
    assert "tilted.pcd" in caplog.text and "|z| = 0.400 m" in caplog.text
    with pytest.raises(DataError, match="no point away from the sensor"):
        laser_scan_from_points(np.zeros((3, 2)), source="empty.csv")


def test_text_scans_csv_with_header_and_txt(tmp_path):
    (tmp_path / "a.csv").write_text("x,y,z\n1.0,0.0,0\n0.0,2.0,0\n")
    (tmp_path / "b.txt").write_text("# x y\n1 1\n-1 1  # comment\n")
    np.testing.assert_array_equal(read_scan_points(tmp_path / "a.csv"), [[1, 0, 0], [0, 2, 0]])
    np.testing.assert_array_equal(read_scan_points(tmp_path / "b.txt"), [[1, 1], [-1, 1]])
    (tmp_path / "bad.csv").write_text("x,y\n1,2\n3,four\n")
    with pytest.raises(FormatError, match=r"bad\.csv:3"):
        read_scan_points(tmp_path / "bad.csv")


def _write_folder(root, rng, *, n=6, suffix=".pcd", odometry=True):
    scans = root / "scans"
    scans.mkdir(parents=True)
    times = 100.0 + 0.2 * np.arange(n)
    truth = []
    for k in range(n):
        angles, ranges = _beams(181, -np.pi / 2, np.pi / 180, rng)
        xyz = np.column_stack([_xy(angles, ranges), np.zeros(181)])
        truth.append(ranges)
        if suffix == ".pcd":
            write_pcd(PointCloud(xyz=xyz), scans / f"{k}.pcd", precision="float64")
        elif suffix == ".ply":
            write_ply(PointCloud(xyz=xyz), scans / f"{k}.ply", precision="float64")
        else:
            np.column_stack([xyz, np.ones(181)]).astype("<f4").tofile(scans / f"{k}.bin")
    (root / "times.txt").write_text("".join(f"{float(t)!r}\n" for t in times))
    if odometry:  # straight line at 1 m/s, heading +0.1 rad/s, sampled every 0.1 s from before the first scan
        t = np.arange(99.9, 101.3, 0.1)
        write_tum(Trajectory.from_xytheta(t, np.column_stack([t - 100.0, np.zeros_like(t), 0.1 * (t - 100.0)])),
                  root / "odometry.tum")
    return times, truth


@pytest.mark.parametrize("suffix", [".pcd", ".ply", ".bin"])
def test_folder_reads_as_a_laser_log_with_interpolated_odometry(tmp_path, suffix):
    times, truth = _write_folder(tmp_path, np.random.default_rng(2), suffix=suffix)
    log = read_laser_scan_folder(tmp_path)
    assert [r.ipc_ts for r in log.scans] == list(times)
    tol = 1e-6 if suffix == ".bin" else 1e-12  # .bin is float32
    for record, ranges in zip(log.scans, truth, strict=True):
        np.testing.assert_allclose(record.scan.ranges, ranges, rtol=tol)
    spec, _, inputs = read_odometry_inputs(tmp_path)
    assert spec.name == "laser_scan_folder" and inputs.odometry_source == "scan records"
    expected = np.column_stack([times - 100.0, np.zeros_like(times), 0.1 * (times - 100.0)])
    np.testing.assert_allclose(inputs.odometry_xytheta, expected, atol=1e-9)
    np.testing.assert_array_equal(inputs.laser_in_base_xytheta, np.zeros(3))


def test_folder_without_odometry_and_times_from_a_one_pose_per_scan_file(tmp_path):
    _write_folder(tmp_path / "a", np.random.default_rng(3), odometry=False)
    _, _, inputs = read_odometry_inputs(tmp_path / "a")
    assert inputs.odometry_source == "none" and inputs.odometry_xytheta is None
    times, _ = _write_folder(tmp_path / "b", np.random.default_rng(3), n=4, odometry=False)
    (tmp_path / "b" / "times.txt").unlink()
    write_tum(Trajectory.from_xytheta(times, np.zeros((4, 3))), tmp_path / "b" / "odometry.tum")
    folder = open_laser_scan_folder(tmp_path / "b")
    np.testing.assert_array_equal(folder.times, times)
    assert "one pose per scan" in folder.times_source


def test_folder_errors_name_the_file(tmp_path):
    _write_folder(tmp_path, np.random.default_rng(4))
    (tmp_path / "times.txt").write_text("1\n2\n")
    with pytest.raises(FormatError, match=r"times\.txt.*2 times for 6 scans"):
        read_laser_scan_folder(tmp_path)
    (tmp_path / "times.txt").write_text("".join(f"{200.0 + k}\n" for k in range(6)))
    with pytest.raises(FormatError, match=r"odometry\.tum.*scan 0 at t=200\.0 s lies outside"):
        read_laser_scan_folder(tmp_path)


def test_registry_tells_2d_from_3d_folders_and_info_lists_both(tmp_path):
    _write_folder(tmp_path / "planar", np.random.default_rng(5))
    lidar = tmp_path / "lidar"
    lidar.mkdir()
    rng = np.random.default_rng(6)
    for k in range(3):
        write_pcd(PointCloud(xyz=rng.normal(size=(100, 3)) * 10.0), lidar / f"{k:06d}.pcd")
    assert detect(tmp_path / "planar").name == "laser_scan_folder"
    assert detect(tmp_path / "planar", kind="laserlog").name == "laser_scan_folder"
    assert detect(lidar).name == "scan_folder"
    assert detect(lidar, kind="laserlog").name == "scan_folder"  # nothing reads it as a laser log: said so
    with pytest.raises(DataError, match="format scan_folder holds no laser scans"):
        read_odometry_inputs(lidar)
    two = summarize_file(tmp_path / "planar")
    assert two.summary["scans"] == 6 and two.summary["first scan beams"] == 181
    assert two.summary["first scan angular step deg"] == pytest.approx(1.0, abs=1e-9)
    three = summarize_file(lidar)
    assert three.summary["scans"] == 3 and three.summary["first scan points"] == 100
    names = {spec.name for spec in formats()}
    assert {"laser_scan_folder", "scan_folder"} <= names
    assert main(["-q", "info", str(tmp_path / "planar")]) == 0


def test_side_text_files_are_not_scans(tmp_path):
    """A README.txt or notes.csv beside .pcd scans is ignored; text scans skip times/README/unnumbered names."""
    _, truth = _write_folder(tmp_path / "pcd", np.random.default_rng(7), odometry=False)
    (tmp_path / "pcd" / "scans" / "README.txt").write_text("scans of the lab, 2024\n")
    (tmp_path / "pcd" / "scans" / "notes.csv").write_text("a,b\nnot,numbers\n")
    folder = open_laser_scan_folder(tmp_path / "pcd")
    assert [f.name for f in folder.files] == [f"{k}.pcd" for k in range(6)]
    assert detect(tmp_path / "pcd").name == "laser_scan_folder"
    log = read_laser_scan_folder(tmp_path / "pcd")
    np.testing.assert_allclose(log.scans[5].scan.ranges, truth[5], rtol=1e-12)
    text = tmp_path / "text"
    text.mkdir()
    rng = np.random.default_rng(8)
    for k in (10, 2, 1):
        np.savetxt(text / f"scan_{k}.txt", _xy(*_beams(91, -np.pi / 4, np.pi / 180, rng)))
    (text / "times.txt").write_text("0.0\n0.1\n0.2\n")
    (text / "README.md.txt").write_text("read me\n")
    (text / "summary.csv").write_text("1,2\n3,4\n")  # unnumbered while the scans are numbered
    (text / "poses.txt").write_text("0 0 0\n")
    folder = open_laser_scan_folder(text)
    assert [f.name for f in folder.files] == ["scan_1.txt", "scan_2.txt", "scan_10.txt"]
    np.testing.assert_array_equal(folder.times, [0.0, 0.1, 0.2])
    assert repr(folder) == f"LaserScanFolder({str(text)!r}, 3 scans, times from times.txt, odometry none)"
