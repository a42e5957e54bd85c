"""Mines Hokuyo .dat, DP-SLAM loop5.log, Kümmerle .relations and the textlines helper."""

from __future__ import annotations

import bz2
import gzip
import logging
import math

import numpy as np
import pytest

from posekit.errors import FormatError
from posekit.io.dpslam import read_dpslam, read_dpslam_trajectory
from posekit.io.mines import read_mines
from posekit.io.registry import detect
from posekit.io.relations import read_relations, write_relations
from posekit.io.textlines import TokenBatch, iter_line_chunks, to_float, to_int
from posekit.types.laserlog import OdometryRecord, PoseRelations, ScanRecord, WheelTicksRecord


# --------------------------------------------------------------------------------- Mines
def test_mines_exp1_values(shared_data):
    path = shared_data("laser/mines_hokuyo/exp1.dat")
    log = read_mines(path)
    assert detect(path).name == "mines"
    assert len(log.scans) == 756 and len(log.wheel_ticks) == 756 and not log.skipped
    ticks, scan = log.records[0], log.records[1]
    # first line: "212387282 14710 29221 25178 ..." -> µs, ignored, left, right
    assert isinstance(ticks, WheelTicksRecord) and (ticks.left, ticks.right) == (29221, 25178)
    assert ticks.time == pytest.approx(212.387282)
    assert isinstance(scan, ScanRecord) and scan.laser_pose_xytheta is None and scan.odom_pose_xytheta is None
    r = scan.scan.ranges
    assert r.shape == (682,)
    assert np.isposinf(r[:57]).all()  # raw 0 mm: no return
    assert np.isnan(r[57])  # raw 1 mm: a Hokuyo error code
    assert r[173] == pytest.approx(2.229)  # raw 2229 mm, the first reading >= 20 mm
    assert scan.scan.angle_min == pytest.approx(-math.radians(120))
    assert scan.scan.angle_max == pytest.approx(math.radians(120))
    times, t = log.wheel_ticks_arrays()
    assert t.dtype == np.int64 and t.shape == (756, 2) and np.all(np.diff(times) > 0)
    assert log.ranges_array().shape == (756, 682)


def test_mines_test_lab_layout_and_truncated_tail(shared_data, caplog):
    path = shared_data("laser/mines_hokuyo/test_lab.dat")
    with caplog.at_level(logging.WARNING):
        log = read_mines(path)
    # 590 lines of 695 numbers, the file ends inside line 591 (667 numbers)
    assert len(log.scans) == 590 and dict(log.skipped) == {"truncated last line": 1}
    assert any("test_lab.dat:591" in m for m in caplog.messages)
    first = log.wheel_ticks[0]  # "225820438 94981 -102848 ..." (q2 stored negated)
    assert (first.left, first.right) == (94981, 102848)
    _, ticks = log.wheel_ticks_arrays()
    assert ticks[-1, 0] > ticks[0, 0] and ticks[-1, 1] > ticks[0, 1]  # both wheels counted forward
    with pytest.raises(FormatError, match="cut off") as info:
        read_mines(path, truncated_tail="error")
    assert info.value.line == 591 and "expected 695 numbers" in info.value.detail


def test_mines_other_files_counts(shared_data):
    assert len(read_mines(shared_data("laser/mines_hokuyo/exp2.dat")).scans) == 641
    log = read_mines(shared_data("laser/mines_hokuyo/test_lab2.dat"))
    assert len(log.scans) == 404 and dict(log.skipped) == {"truncated last line": 1}


def _mines_line(ts: int, left: int, right: int, ranges=None) -> str:
    r = ranges if ranges is not None else [1000 + i for i in range(682)]
    return " ".join(map(str, [ts, 7, left, right] + [0] * 21 + list(r)))


def test_mines_bad_input(tmp_path):
    path = tmp_path / "bad.dat"
    path.write_text(_mines_line(1000, 1, 2) + "\n" + _mines_line(2000, 3, 4)[:-5] + "\n" + _mines_line(3000, 5, 6) + "\n")
    with pytest.raises(FormatError) as info:
        read_mines(path)
    assert info.value.line == 2 and "expected 707 numbers" in info.value.detail
    fields = _mines_line(1000, 1, 2).split()
    fields[30] = "x1"
    path.write_text(" ".join(fields) + "\n")
    with pytest.raises(FormatError) as info:
        read_mines(path)
    assert info.value.line == 1 and "range 6" in info.value.detail and "'x1'" in info.value.detail
    path.write_text(_mines_line(1000, 1, 2).replace(" 1 2 ", " 1.5 2 ", 1) + "\n")
    with pytest.raises(FormatError, match="integer wheel ticks"):
        read_mines(path)
    path.write_text("")
    with pytest.raises(FormatError, match="no scans"):
        read_mines(path)
    path.write_text("1 2 3\n")
    with pytest.raises(FormatError, match="707 or 695"):
        read_mines(path)


# -------------------------------------------------------------------------------- DP-SLAM
def test_dpslam_loop5(shared_data):
    path = shared_data("laser/loop5.log")
    assert detect(path).name == "dpslam"
    log = read_dpslam(path)
    assert len(log.odometry) == 551 and len(log.scans) == 551
    odom, scan = log.records[0], log.records[1]
    assert isinstance(odom, OdometryRecord) and odom.pose_xytheta.tolist() == [-2.424026, 4.800517, 2.590948]
    assert math.isnan(odom.ipc_ts)
    assert np.array_equal(scan.odom_pose_xytheta, odom.pose_xytheta)
    assert scan.scan.ranges[:2].tolist() == [0.642, 0.645] and scan.scan.ranges[-1] == 1.264
    assert scan.scan.beam_count == 181 and scan.scan.angle_increment == pytest.approx(math.pi / 180)
    # readings >= 8.18 m are the SICK no-return codes (awk count over the Laser lines: 6,726)
    assert np.isposinf(log.ranges_array()).sum() == 6726
    traj = read_dpslam_trajectory(path)
    assert len(traj) == 551 and traj.timestamps[-1] == 550.0


def test_dpslam_bad_input(tmp_path):
    path = tmp_path / "bad.log"
    path.write_text("Laser 3 1 2 3\n")
    with pytest.raises(FormatError, match="before any Odometry"):
        read_dpslam(path)
    path.write_text("Odometry 1 2 3\nLaser 181 1 2 3\n")
    with pytest.raises(FormatError) as info:
        read_dpslam(path)
    assert info.value.line == 2 and "n = 181 needs 181 ranges, got 3" in info.value.detail
    path.write_text("Odometry 1 nan 3\n")
    with pytest.raises(FormatError, match="not finite"):
        read_dpslam(path)
    path.write_text("Odometry 1 2 3\nSonar 1 2\n")
    with pytest.raises(FormatError, match="expected an 'Odometry' or 'Laser' line") as info:
        read_dpslam(path)
    assert info.value.line == 2


# ------------------------------------------------------------------------------ relations
def test_relations_round_trip_and_summary(tmp_path, rng):
    k = 50
    rel = PoseRelations(t1=976052857.0 + np.arange(k), t2=976052858.5 + np.arange(k),
                        translation=np.column_stack((rng.normal(size=(k, 2)), np.zeros(k))),
                        rpy=np.column_stack((np.zeros((k, 2)), rng.uniform(-3, 3, k))))
    path = tmp_path / "intel.relations"
    write_relations(rel, path)
    back = read_relations(path)
    for name in ("t1", "t2", "translation", "rpy"):
        assert np.array_equal(getattr(back, name), getattr(rel, name))
    assert np.array_equal(back.xytheta[:, 2], rel.rpy[:, 2])
    spec = detect(path)
    summary = spec.summarize(path, None)
    assert summary["relations"] == k and summary["relations with z/roll/pitch != 0"] == 0


def test_relations_bad_input(tmp_path):
    path = tmp_path / "bad.relations"
    path.write_text("1 2 0.1 0 0 0 0 0.1\n1 2 0.1 0 0 0 0\n")
    with pytest.raises(FormatError) as info:
        read_relations(path)
    assert info.value.line == 2 and "expected 8 numbers" in info.value.detail and "got 7" in info.value.detail
    path.write_text("# header\n1 2 0.1 0 0 0 zero 0.1\n")
    with pytest.raises(FormatError) as info:
        read_relations(path)
    assert info.value.line == 2 and "pitch" in info.value.detail and "'zero'" in info.value.detail
    path.write_text("1 nan 0.1 0 0 0 0 0.1\n")
    with pytest.raises(FormatError, match="t2 is nan"):
        read_relations(path)
    path.write_text("# nothing\n")
    with pytest.raises(FormatError, match="no relations"):
        read_relations(path)


# ------------------------------------------------------------------------------ textlines
def test_iter_line_chunks_numbers_lines_across_chunks(tmp_path):
    lines = [f"line {i} " + "x" * (i % 37) for i in range(1, 2001)]
    for name, data in (("a.txt", None), ("a.txt.gz", gzip.compress), ("a.txt.bz2", bz2.compress)):
        raw = ("\r\n".join(lines) + "\r\n").encode()
        path = tmp_path / name
        path.write_bytes(data(raw) if data else raw)
        seen = [(n, ln) for chunk in iter_line_chunks(path, chunk_bytes=1000) for n, ln in chunk.numbered()]
        assert [n for n, _ in seen] == list(range(1, 2001))
        assert all(ln.decode() == lines[n - 1] for n, ln in seen)


def test_iter_line_chunks_flags_unterminated_last_line(tmp_path):
    path = tmp_path / "a.txt"
    path.write_bytes(b"a\nb\nc")
    chunks = list(iter_line_chunks(path))
    assert chunks[-1].unterminated_last and chunks[-1].lines == [b"c"] and chunks[-1].first_line == 3
    with pytest.raises(FormatError, match="cannot open"):
        list(iter_line_chunks(tmp_path / "missing.txt"))


def test_token_batch_converts_in_bulk_and_names_bad_token():
    batch = TokenBatch("f.txt")
    batch.add(3, [b"1", b"2.5"], label="ROW", fields=("a", "b"))
    batch.add(7, [b"1e3", b"nan", b"-inf"], label="ROW", fields=lambda k: f"col{k}")
    out = batch.floats()
    assert out[:3].tolist() == [1.0, 2.5, 1000.0] and np.isnan(out[3]) and np.isneginf(out[4])
    batch.add(9, [b"4", b"oops"], label="ROW", fields=("a", "b"))
    with pytest.raises(FormatError) as info:
        batch.floats()
    assert str(info.value) == "f.txt:9: expected a number for b of ROW, got 'oops'"
    assert to_float(b"2.5", "f", 1, "x") == 2.5 and to_int("7", "f", 1, "n") == 7
    with pytest.raises(FormatError, match="f:4: expected an integer for n, got '7.5'"):
        to_int("7.5", "f", 4, "n")


def test_info_summaries_of_mines_and_dpslam(shared_data, capsys):
    from posekit.cli.main import main

    path = shared_data("laser/mines_hokuyo/test_lab.dat")
    summary = detect(path).summarize(path, None)
    assert summary["scans"] == 590 and summary["beams per scan"] == 682 and summary["layout"] == "ticks695"
    assert summary["skipped"] == {"truncated last line": 1}
    assert summary["wheel ticks right"][0] == 102848  # q2 = -102848 in the first line, negated back
    assert summary["time span s"][0] == pytest.approx(225.820438)
    loop5 = shared_data("laser/loop5.log")
    assert main(["info", "--json", str(loop5)]) == 0
    out = capsys.readouterr().out
    assert '"scans": 551' in out and '"format": "dpslam"' in out


# ------------------------------------------------------- beam order (counter-clockwise) check
def _overlap(scans, poses, flip: bool, gap: int = 5) -> float:
    """Mean over scan pairs (i, i+gap) of the median nearest-neighbour distance (m) between
    their end points placed in the world with ``poses`` (N, 3); ``flip`` reverses beam order."""
    from scipy.spatial import cKDTree

    def world(i):
        s = scans[i]
        r = s.ranges[::-1] if flip else s.ranges
        ok = np.isfinite(r) & (r > s.range_min)
        a = s.angles[ok]
        x, y, th = poses[i]
        px, py = r[ok] * np.cos(a), r[ok] * np.sin(a)
        return np.column_stack((x + np.cos(th) * px - np.sin(th) * py, y + np.sin(th) * px + np.cos(th) * py))

    return float(np.mean([np.median(cKDTree(world(i)).query(world(i + gap))[0])
                          for i in range(0, len(scans) - gap, 3)]))


def test_dpslam_beams_run_counter_clockwise(shared_data):
    # scans placed at their odometry poses agree far better with beam i at -90 deg + i deg (CCW)
    # than with the beam order reversed (measured: 0.049 m vs 0.111 m)
    log = read_dpslam(shared_data("laser/loop5.log"))
    scans = [r.scan for r in log.scans]
    _, poses = log.scan_poses("odom")
    ccw, cw = _overlap(scans, poses, False), _overlap(scans, poses, True)
    assert ccw < 0.07 and cw > 1.8 * ccw


def test_mines_beams_run_counter_clockwise(shared_data):
    # wheel odometry from the robot of SOURCES.md (r = 77 mm, half axle 165 mm, 2000 ticks/turn,
    # laser 145 mm ahead); measured on exp1: 0.063 m (CCW) vs 0.167 m (reversed)
    log = read_mines(shared_data("laser/mines_hokuyo/exp1.dat"))
    _, ticks = log.wheel_ticks_arrays()
    per_tick = 2 * math.pi * 0.077 / 2000
    d_left, d_right = np.diff(ticks[:, 0]) * per_tick, np.diff(ticks[:, 1]) * per_tick
    d_s, d_th = (d_left + d_right) / 2, (d_right - d_left) / (2 * 0.165)
    th = np.concatenate(([0.0], np.cumsum(d_th)))
    mid = th[:-1] + d_th / 2
    x = np.concatenate(([0.0], np.cumsum(d_s * np.cos(mid))))
    y = np.concatenate(([0.0], np.cumsum(d_s * np.sin(mid))))
    poses = np.column_stack((x + 0.145 * np.cos(th), y + 0.145 * np.sin(th), th))
    assert np.ptp(th) > 6.0  # the robot turns a full circle: the test can tell CCW from CW
    scans = [r.scan for r in log.scans]
    ccw, cw = _overlap(scans, poses, False), _overlap(scans, poses, True)
    assert ccw < 0.09 and cw > 1.8 * ccw
