"""CARMEN logs: real-file counts, values, streaming, round trips, bad input, CLI."""

from __future__ import annotations

import bz2
import gzip
import logging
import math
from itertools import islice, pairwise
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from posekit.errors import FormatError
from posekit.io.carmen import (
    flaser_beam_geometry,
    read_carmen,
    read_carmen_trajectory,
    stream_carmen,
    write_carmen,
)
from posekit.io.registry import detect
from posekit.types.laserlog import LaserLog, OdometryRecord, ParamRecord, ScanRecord


@pytest.fixture(scope="module")
def intel():
    from conftest import data_path

    return read_carmen(data_path("laser/intel.clf.bz2"))


def _flaser(n: int, ranges=None, pose=(1.0, 2.0, 0.5), t=100.25) -> str:
    r = ranges if ranges is not None else [1.0 + 0.01 * i for i in range(n)]
    p = " ".join(map(str, pose))
    return f"FLASER {n} {' '.join(map(str, r))} {p} {p} {t} myhost {t + 0.5}"


def _write(tmp_path: Path, text: str, name: str = "log.clf") -> Path:
    path = tmp_path / name
    data = text.encode()
    if name.endswith(".gz"):
        data = gzip.compress(data)
    elif name.endswith(".bz2"):
        data = bz2.compress(data)
    path.write_bytes(data)
    return path


# ---------------------------------------------------------------- real files (SOURCES.md)
def test_intel_counts_and_values(intel):
    # SOURCES.md: 13,631 FLASER x 180 beams, 26,915 ODOM
    assert len(intel.scans) == 13631
    assert len(intel.odometry) == 26915
    assert intel.ranges_array().shape == (13631, 180)
    assert intel.params == {"robot_frontlaser_offset": "0.0", "robot_rearlaser_offset": "0.0"}
    assert dict(intel.skipped) == {}
    first_odom = intel.odometry[0]  # "ODOM 0.000000 0.000000 -0.002458 ... 976052857.337284 nohost 0.000000"
    assert first_odom.pose_xytheta.tolist() == [0.0, 0.0, -0.002458]
    assert first_odom.ipc_ts == 976052857.337284 and first_odom.host == "nohost"
    last_odom = intel.odometry[-1]  # "ODOM -50.883999 -35.825001 2.538102 ... 976055548.625127 nohost 2691.287843"
    assert last_odom.pose_xytheta.tolist() == [-50.883999, -35.825001, 2.538102]
    assert last_odom.logger_ts == 2691.287843
    scan = intel.scans[0]  # "FLASER 180 1.07 1.07 1.08 ... 1.05 0 0 -0.002458 0 0 -0.002458 976052857.337530 ..."
    assert scan.scan.ranges[:3].tolist() == [1.07, 1.07, 1.08]
    assert scan.scan.ranges[-1] == 1.05
    assert scan.laser_pose_xytheta.tolist() == [0.0, 0.0, -0.002458]
    assert scan.ipc_ts == 976052857.337530 and scan.logger_ts == 0.000246
    assert scan.scan.time == scan.ipc_ts
    assert scan.scan.angle_min == -math.pi / 2 and scan.scan.angle_increment == pytest.approx(math.pi / 180)
    assert intel.scans[-1].ipc_ts == 976055548.624744
    # records keep file order: the first record is a PARAM, the first ODOM precedes the first FLASER
    assert isinstance(intel.records[0], ParamRecord)
    kinds = [type(r).__name__ for r in intel.records[:4]]
    assert kinds == ["ParamRecord", "ParamRecord", "OdometryRecord", "ScanRecord"]
    ranges = intel.ranges_array()
    assert np.isposinf(ranges).sum() == 68313  # `grep -o ' 81.83' | wc -l` over the FLASER ranges
    assert np.nanmin(ranges) == 0.2


def test_intel_odometry_arrays_and_trajectory(intel, shared_data):
    times, xyt = intel.odometry_arrays()
    assert xyt.shape == (26915, 3) and times.shape == (26915,)
    traj = intel.trajectory()
    assert len(traj) == 26915  # no repeated time stamps, none dropped
    assert np.all(np.diff(traj.timestamps) > 0)
    assert traj.poses.shape == (26915, 3, 3)
    # time-sorted: the pose at the latest time is the last ODOM line's pose
    last = traj.poses[-1]
    assert last[0, 2] == pytest.approx(-50.883999) and math.atan2(last[1, 0], last[0, 0]) == pytest.approx(2.538102)
    assert set(np.round(np.sort(times), 6)) == set(np.round(traj.timestamps, 6))


def test_fr079_counts_and_params(shared_data):
    log = read_carmen(shared_data("laser/fr079.clf.bz2"))
    assert (len(log.scans), log.ranges_array().shape[1], len(log.odometry)) == (4934, 360, 8951)
    params = log.params
    assert len([r for r in log.records if isinstance(r, ParamRecord)]) == 187
    assert params["robot_front_laser_max"] == "80.99"
    assert log.scans[0].scan.angle_increment == pytest.approx(math.radians(0.5))


def test_mit_csail_has_odometry_only_inside_flaser(shared_data):
    path = shared_data("laser/mit-csail.clf.bz2")
    log = read_carmen(path)
    assert len(log.scans) == 1988 and log.ranges_array().shape == (1988, 361) and not log.odometry
    assert log.scans[0].scan.angle_max == pytest.approx(math.pi / 2)
    traj = read_carmen_trajectory(path)  # "auto": the odometry poses of the FLASER lines
    _, odom = log.scan_poses("odom")
    np.testing.assert_array_equal(traj.poses[0, :2, 2], odom[0, :2])
    assert len(traj) == 1988


def test_radish_corrected_skips_neff_with_a_counted_warning(shared_data, caplog):
    path = shared_data("laser/radish_corrected/intel-corrected.log.gz")
    with caplog.at_level(logging.WARNING, logger="posekit.io.carmen"):
        log = read_carmen(path)
    assert dict(log.skipped) == {"NEFF": 910}
    assert len(log.scans) == 910 and len(log.odometry) == 14541
    assert any("skipped 910 NEFF" in m for m in caplog.messages)
    assert detect(path).name == "carmen"
    # the FLASER poses are GMapping's corrected ones; the ODOM lines keep the drifting raw odometry
    t_scan, laser = log.scan_poses("laser")
    t_odom, odom = log.odometry_arrays()
    nearest = np.searchsorted(t_odom, t_scan).clip(0, len(t_odom) - 1)
    assert np.median(np.hypot(*(laser[:, :2] - odom[nearest, :2]).T)) > 1.0


# ------------------------------------------------------------------- streaming, progress
def test_stream_is_lazy_and_reiterable(shared_data):
    path = shared_data("laser/intel.clf.bz2")
    reached: list[float] = []

    class Recorder:
        def update(self, done, total=None):
            reached.append(done)

    stream = stream_carmen(path, chunk_bytes=1 << 16, progress=Recorder())
    head = list(islice(stream, 10))
    assert len(head) == 10 and isinstance(head[2], OdometryRecord)
    assert max(reached) < path.stat().st_size / 10  # only the start of the file was read
    again = list(islice(stream, 3))
    assert again[2].ipc_ts == head[2].ipc_ts


def test_small_chunks_give_the_same_records(shared_data):
    path = shared_data("laser/mit-csail.clf.bz2")
    whole = read_carmen(path)
    pieces = read_carmen(path, chunk_bytes=4093)  # lines are split across chunk borders
    _assert_same_records(whole, pieces)


def test_progress_reports_compressed_bytes(shared_data):
    path = shared_data("laser/mit-csail.clf.bz2")
    seen: list[tuple[float, float]] = []

    class Recorder:
        def update(self, done, total=None):
            seen.append((done, total))

    read_carmen(path, progress=Recorder())
    size = path.stat().st_size
    assert seen[-1] == (size, size)
    assert all(b[0] >= a[0] for a, b in pairwise(seen))


@pytest.mark.parametrize("name", ["log.clf", "log.clf.gz", "log.clf.bz2"])
def test_plain_gz_bz2_read_the_same(tmp_path, name):
    text = "# comment\nPARAM laser_fov 180 1.0 h 1.5\n" + _flaser(180) + "\nODOM 1 2 3 0.1 0.2 0 101 h 101.5\n"
    log = read_carmen(_write(tmp_path, text, name))
    assert len(log.scans) == 1 and len(log.odometry) == 1 and log.params == {"laser_fov": "180"}
    assert log.scans[0].scan.ranges[5] == 1.05
    assert log.odometry[0].tv == 0.1 and log.odometry[0].rv == 0.2


# ------------------------------------------------------------------------ message forms
def test_robotlaser1_fields_counted_by_n_and_nrem(tmp_path):
    ranges = [1.0, 2.0, 30.0, 0.0, 3.0]
    rem = [10, 20, 30, 40, 50]
    line = ("ROBOTLASER1 0 -1.5 3.0 0.75 30.0 0.01 0 5 " + " ".join(map(str, ranges)) + " 5 "
            + " ".join(map(str, rem)) + " 1.1 2.2 0.3 1.0 2.0 0.3 0.5 0.1 0.2 0.3 0.4 55.5 host 56.5")
    no_rem = ("ROBOTLASER1 0 -1.5 3.0 0.75 30.0 0.01 0 5 " + " ".join(map(str, ranges)) + " 0"
              " 1.1 2.2 0.3 1.0 2.0 0.3 0.5 0.1 0.2 0.3 0.4 56.0 host 57.0")
    log = read_carmen(_write(tmp_path, line + "\n" + no_rem + "\n"))
    first, second = log.scans
    assert first.message == "ROBOTLASER1"
    assert first.scan.angle_min == -1.5 and first.scan.angle_increment == 0.75 and first.scan.range_max == 30.0
    assert first.scan.ranges[:2].tolist() == [1.0, 2.0]
    assert np.isposinf(first.scan.ranges[2]) and np.isnan(first.scan.ranges[3])
    assert first.scan.intensities.tolist() == [10, 20, 30, 40, 50]
    assert first.laser_pose_xytheta.tolist() == [1.1, 2.2, 0.3]
    assert first.odom_pose_xytheta.tolist() == [1.0, 2.0, 0.3]
    assert first.extra["tv"] == 0.5 and first.extra["turn_axis"] == 0.4
    assert first.ipc_ts == 55.5 and first.logger_ts == 56.5 and first.host == "host"
    assert second.scan.intensities is None and second.ipc_ts == 56.0


def test_param_old_and_new_forms(tmp_path):
    text = ("PARAM a 1.5 nohost 0\nPARAM b some text here 10.0 h 11.0\nPARAM c on\n")
    log = read_carmen(_write(tmp_path, text))
    a, b, c = log.records
    assert (a.name, a.value, math.isnan(a.ipc_ts), a.host, a.logger_ts) == ("a", "1.5", True, "nohost", 0.0)
    assert (b.value, b.ipc_ts, b.host) == ("some text here", 10.0, "h")
    assert (c.value, math.isnan(c.ipc_ts)) == ("on", True)


def test_unknown_message_types_are_counted(tmp_path, caplog):
    text = ("TRUEPOS 1 2 3 1 2 3 5.0 h 5.0\nRAWLASER1 0 -1.5 3 0.75 30 0.01 0 1 1.0 0 5 h 5\n"
            "TRUEPOS 1 2 3 1 2 3 6.0 h 6.0\n" + _flaser(181) + "\n")
    with caplog.at_level(logging.WARNING):
        log = read_carmen(_write(tmp_path, text))
    assert dict(log.skipped) == {"TRUEPOS": 2, "RAWLASER1": 1}
    assert len(log.scans) == 1
    assert any("skipped 2 TRUEPOS" in m for m in caplog.messages)


def test_flaser_geometry_convention():
    assert flaser_beam_geometry(180) == (-math.pi / 2, math.radians(1.0))
    assert flaser_beam_geometry(361) == (-math.pi / 2, math.radians(0.5))
    a0, da = flaser_beam_geometry(91)
    assert a0 + 90 * da == pytest.approx(math.pi / 2)


# ------------------------------------------------------------------------------ round trip
def _assert_same_records(a: LaserLog, b: LaserLog) -> None:
    assert len(a.records) == len(b.records)
    for x, y in zip(a.records, b.records):
        assert type(x) is type(y)
        if isinstance(x, ScanRecord):
            assert x.scan == y.scan
            assert np.array_equal(x.laser_pose_xytheta, y.laser_pose_xytheta)
            assert np.array_equal(x.odom_pose_xytheta, y.odom_pose_xytheta)
            assert (x.ipc_ts, x.host, x.logger_ts, x.message) == (y.ipc_ts, y.host, y.logger_ts, y.message)
            assert dict(x.extra) == dict(y.extra)
        elif isinstance(x, OdometryRecord):
            assert np.array_equal(x.pose_xytheta, y.pose_xytheta)
            assert (x.ipc_ts, x.tv, x.rv, x.accel, x.host, x.logger_ts) == (y.ipc_ts, y.tv, y.rv, y.accel,
                                                                          y.host, y.logger_ts)
        else:
            assert (x.name, x.value, x.host) == (y.name, y.value, y.host)


@pytest.mark.parametrize("suffix", [".clf", ".clf.bz2"])
def test_round_trip_real_records(intel, tmp_path, suffix):
    part = LaserLog.from_records(intel.records[:3000])
    out = tmp_path / f"out{suffix}"
    write_carmen(part, out)
    _assert_same_records(part, read_carmen(out))


def test_round_trip_robotlaser_and_special_values(tmp_path):
    from posekit.types.scan import LaserScan

    scan = LaserScan([1.0, np.inf, np.nan, 2.5], -0.5, 0.25, 10.0, 0.0, 20.0, intensities=[1, 2, 3, 4])
    rec = ScanRecord(scan, [1, 2, 3], [4, 5, 6], 10.0, "h", 11.0, "FLASER")
    flaser_scan = LaserScan([1.0, np.inf, np.nan] + [2.0] * 177, -math.pi / 2, math.radians(1), 12.0, 0.0, 81.0)
    rec2 = ScanRecord(flaser_scan, [1, 2, 3], [4, 5, 6], 12.0, "h", 13.0, "FLASER")
    out = tmp_path / "x.clf"
    write_carmen([rec, rec2], out)
    text = out.read_text().splitlines()
    assert text[2].startswith("ROBOTLASER1 ") and text[3].startswith("FLASER 180 1.0 81.91 0.0 2.0")
    back = read_carmen(out).scans
    assert back[0].scan == scan and back[0].message == "ROBOTLASER1"
    assert back[1].scan == flaser_scan


def test_writer_is_atomic_on_error(tmp_path):
    from posekit.errors import DataError
    from posekit.types.laserlog import WheelTicksRecord

    out = tmp_path / "bad.clf"
    with pytest.raises(DataError, match="wheel-encoder ticks"):
        write_carmen([OdometryRecord([0, 0, 0], 1.0), WheelTicksRecord(1.0, 5, 6)], out)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------- bad input
def _error(tmp_path, text, name="bad.clf", **kw) -> FormatError:
    path = _write(tmp_path, text, name)
    with pytest.raises(FormatError) as info:
        read_carmen(path, **kw)
    return info.value


def test_wrong_beam_count_names_file_line_and_expectation(tmp_path):
    rows = _flaser(180).split()
    del rows[100]  # n says 180, only 179 ranges
    err = _error(tmp_path, "ODOM 1 2 3 0 0 0 5 h 5\n" + " ".join(rows) + "\nODOM 1 2 3 0 0 0 6 h 6\n")
    assert err.line == 2 and err.path.endswith("bad.clf")
    assert "FLASER with n = 180 needs 180 ranges" in str(err) and "got 188" in str(err)
    assert str(err).startswith(f"{err.path}:2:")


def test_truncated_line_in_the_middle(tmp_path):
    err = _error(tmp_path, "ODOM 1 2 3 0 0 0 5 h 5\nODOM 1 2 3 0\nODOM 1 2 3 0 0 0 6 h 6\n")
    assert err.line == 2 and "ODOM needs 9 fields" in err.detail and "got 4" in err.detail


def test_non_numeric_range_names_the_field(tmp_path):
    rows = _flaser(180).split()
    rows[6] = "1.2.3"
    err = _error(tmp_path, "\n" + " ".join(rows) + "\n")
    assert err.line == 2 and "range 5 of 180 of FLASER" in err.detail and "'1.2.3'" in err.detail


def test_non_integer_beam_count(tmp_path):
    err = _error(tmp_path, "FLASER 18x0 1 2 3\n")
    assert err.line == 1 and "integer beam count" in err.detail


def test_nan_pose_is_rejected(tmp_path):
    err = _error(tmp_path, _flaser(180) + "\n" + _flaser(180, pose=(1.0, "nan", 0.0)) + "\n")
    assert err.line == 2 and "y is nan" in err.detail
    err = _error(tmp_path, "ODOM 1 nan 3 0 0 0 5 h 5\n")
    assert err.line == 1 and "y is nan" in err.detail


def test_robotlaser_remission_count_mismatch(tmp_path):
    line = "ROBOTLASER1 0 -1.5 3.0 0.75 30.0 0.01 0 3 1 2 3 2 5 6 1 2 3 1 2 3 0 0 0 0 0 5 h 5"
    err = _error(tmp_path, line + "\n")
    assert "2 remission values for 3 ranges" in err.detail


def test_empty_and_comment_only_files(tmp_path):
    assert "no CARMEN messages" in _error(tmp_path, "").detail
    assert "no CARMEN messages" in _error(tmp_path, "# just a header\n# nothing else\n").detail


def test_cut_off_bz2_and_gz(tmp_path):
    text = "\n".join(_flaser(180, t=100.0 + i) for i in range(300)) + "\n"
    for name, compress in (("cut.clf.bz2", bz2.compress), ("cut.clf.gz", gzip.compress)):
        data = compress(text.encode())
        path = tmp_path / name
        path.write_bytes(data[: len(data) // 2])
        with pytest.raises(FormatError, match="stream is cut off") as info:
            read_carmen(path)
        assert info.value.path == str(path) and "reading stopped in line" in info.value.detail


def test_truncated_last_line_warns_or_raises(tmp_path, caplog):
    text = _flaser(180) + "\n" + _flaser(180, t=101.0)[:300]
    path = _write(tmp_path, text)
    with caplog.at_level(logging.WARNING):
        log = read_carmen(path)
    assert len(log.scans) == 1 and dict(log.skipped) == {"truncated last line": 1}
    assert any("ends inside this line" in m for m in caplog.messages)
    with pytest.raises(FormatError, match="cut off") as info:
        read_carmen(path, truncated_tail="error")
    assert info.value.line == 2
    # a complete last line without newline is fine
    assert len(read_carmen(_write(tmp_path, _flaser(180), "ok.clf")).scans) == 1


# ------------------------------------------------------------------------------------ CLI
def test_posekit_info_prints_intel_counts(shared_data, capsys):
    from posekit.cli.main import main

    assert main(["info", str(shared_data("laser/intel.clf.bz2"))]) == 0
    out = capsys.readouterr().out
    assert "13631" in out and "26915" in out and "180" in out and "FLASER" in out


def test_posekit_convert_odometry_to_tum(shared_data, tmp_path):
    from posekit.cli.main import main
    from posekit.io.tum import read_tum

    out = tmp_path / "odom.tum"
    assert main(["convert", str(shared_data("laser/mit-csail.clf.bz2")), str(out)]) == 0
    traj = read_tum(out)
    log = read_carmen(shared_data("laser/mit-csail.clf.bz2"))
    times, odom = log.scan_poses("odom")
    assert len(traj) == 1988
    np.testing.assert_allclose(traj.timestamps, times)
    np.testing.assert_allclose(traj.poses[:, :2, 3], odom[:, :2], atol=1e-12)


# counts per Radish log (GMapping-corrected), from `zcat X | awk '{print $1}' | sort | uniq -c`
RADISH = {
    "acapulco": (861, 181, 12142), "belgioioso": (395, 361, 4442), "csail": (406, 361, 2394),
    "edmonton": (340, 180, 6351), "fhw": (488, 180, 13935), "freiburg-079": (4791, 360, 9725),
    "freiburg-101": (292, 360, 4569), "freiburg-campus": (2008, 360, 17691),
    "infinite-corridor": (1941, 180, 18191), "intel": (910, 180, 14541), "orebro": (237, 181, 255),
    "seattle": (241, 361, 19311),
}


@pytest.mark.parametrize("name", sorted(RADISH))
def test_radish_corrected_summaries(shared_data, name):
    path = shared_data(f"laser/radish_corrected/{name}-corrected.log.gz")
    spec = detect(path)
    summary = spec.summarize(path, None)
    scans, beams, odom = RADISH[name]
    assert spec.name == "carmen"
    assert (summary["scans"], summary["beams per scan"], summary["odometry"]) == (scans, beams, odom)
    assert summary["skipped"] == {"NEFF": scans}  # one particle-filter NEFF line per scan


def test_posekit_convert_carmen_to_carmen_round_trips_a_whole_log(shared_data, tmp_path):
    from posekit.cli.main import main

    src = shared_data("laser/mit-csail.clf.bz2")
    out = tmp_path / "copy.clf.gz"
    assert main(["convert", str(src), str(out)]) == 0
    _assert_same_records(read_carmen(src), read_carmen(out))


def test_first_bad_line_is_reported_whatever_its_type(tmp_path):
    rows = _flaser(180).split()
    del rows[10]
    err = _error(tmp_path, "PARAM a 1 h 0\nODOM 1 2 3\n" + " ".join(rows) + "\nPARAM b\n")
    assert err.line == 2 and "ODOM" in err.detail
    err = _error(tmp_path, "PARAM b\n" + " ".join(rows) + "\n")
    assert err.line == 1 and "PARAM needs a name and a value" in err.detail


def test_writer_refuses_records_without_time_stamps(shared_data, tmp_path):
    from posekit.errors import DataError
    from posekit.io.dpslam import read_dpslam

    log = read_dpslam(shared_data("laser/loop5.log"))
    out = tmp_path / "loop5.clf"
    with pytest.raises(DataError, match="finite ipc_ts"):
        write_carmen(log, out)
    assert not out.exists()


def test_flaser_beams_run_counter_clockwise_from_minus_90_deg(intel):
    # end points of scans i and i+3 placed at their FLASER laser poses agree far better with
    # beam k at -90 deg + k deg (CCW, the CARMEN convention) than with the order reversed
    # (measured on the first 3,000 scans: mean of median NN distances 0.027 m vs 0.10 m)
    from scipy.spatial import cKDTree

    from posekit.geometry.se2 import se2_from_xytheta, transform_points_2d

    scans = intel.scans[:3000]

    def world(rec, flip):
        r = rec.scan.ranges[::-1] if flip else rec.scan.ranges
        ok = np.isfinite(r)
        a = rec.scan.angles[ok]
        return transform_points_2d(se2_from_xytheta(rec.laser_pose_xytheta),
                                   np.column_stack((r[ok] * np.cos(a), r[ok] * np.sin(a))))

    def overlap(flip):
        return np.mean([np.median(cKDTree(world(scans[i], flip)).query(world(scans[i + 3], flip))[0])
                        for i in range(0, len(scans) - 3, 4)])

    ccw, cw = overlap(False), overlap(True)
    assert ccw < 0.04 and cw > 2 * ccw


# ------------------------------------------------------------------ property: write -> read
_finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
_range = st.one_of(st.floats(0.01, 80.0), st.just(math.inf), st.just(math.nan))


@st.composite
def _records(draw):
    from posekit.types.scan import LaserScan

    out = []
    t = draw(st.floats(0.0, 2e9))
    for kind in draw(st.lists(st.sampled_from(["FLASER", "ROBOTLASER1", "ODOM", "PARAM"]), min_size=1,
                              max_size=6)):
        t += draw(st.floats(1e-3, 10.0))
        pose = draw(st.lists(_finite, min_size=3, max_size=3))
        if kind == "ODOM":
            v = draw(st.lists(_finite, min_size=3, max_size=3))
            out.append(OdometryRecord(pose, t, *v, host="h1", logger_ts=t + 0.5))
        elif kind == "PARAM":
            name = draw(st.from_regex(r"[a-z_]{1,12}", fullmatch=True))
            value = draw(st.from_regex(r"[A-Za-z0-9.]{1,8}( [a-z]{1,4}){0,2}", fullmatch=True))
            out.append(ParamRecord(name, value, t, "h2", t))
        else:
            n = draw(st.sampled_from([180, 181, 360, 361])) if kind == "FLASER" else draw(st.integers(1, 40))
            ranges = draw(st.lists(_range, min_size=n, max_size=n))
            if kind == "FLASER":
                a0, da = flaser_beam_geometry(n)
                scan = LaserScan(ranges, a0, da, t, 0.0, 81.0)
            else:
                rem = draw(st.none() | st.lists(st.floats(0, 1e4), min_size=n, max_size=n))
                scan = LaserScan(ranges, draw(st.floats(-3.0, 0.0)), draw(st.floats(1e-3, 0.05)), t, 0.0,
                                 draw(st.floats(81.0, 100.0)), rem)
            extra = {}
            if kind == "ROBOTLASER1":
                keys = ("laser_type", "accuracy", "remission_mode", "tv", "rv", "forward_safety_dist",
                        "side_safety_dist", "turn_axis", "fov")
                extra = dict(zip(keys, draw(st.lists(_finite, min_size=len(keys), max_size=len(keys)))))
            out.append(ScanRecord(scan, pose, draw(st.lists(_finite, min_size=3, max_size=3)), t, "h3",
                                  t + 1.0, kind, extra))
    return out


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(records=_records())
def test_write_read_round_trip_property(tmp_path, records):
    out = tmp_path / "prop.clf"
    write_carmen(records, out)
    back = read_carmen(out)
    _assert_same_records(LaserLog.from_records(records), back)
    for a, b in zip(records, back.records):
        if isinstance(a, ScanRecord):
            assert a.message == b.message
