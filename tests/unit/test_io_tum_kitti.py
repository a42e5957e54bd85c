"""TUM and KITTI trajectory files: real files, round trips, detection, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from posekit.errors import FormatError
from posekit.io.kitti import read_kitti, times_sidecar_path, write_kitti
from posekit.io.registry import convert, detect
from posekit.io.tum import read_tum, write_tum
from posekit.types.trajectory import Trajectory

SLAMBOOK = "images/slambook2_trajectories"


def _random_traj(rng, n=50, t0=1305031526.671473) -> Trajectory:
    t = t0 + np.cumsum(rng.uniform(0.01, 0.05, n))
    return Trajectory.from_positions_quat_xyzw(t, rng.normal(size=(n, 3)) * 10,
                                               Rotation.random(n, random_state=rng).as_quat())


# ---------------------------------------------------------------------------- real files


def test_slambook2_trajectories(shared_data):
    gt = read_tum(shared_data(f"{SLAMBOOK}/groundtruth.txt"))
    est = read_tum(shared_data(f"{SLAMBOOK}/estimated.txt"))
    assert len(gt) == len(est) == 612  # SOURCES.md: 612 poses each
    # first line of groundtruth.txt, verbatim
    assert gt.timestamps[0] == 1305031526.67210007
    np.testing.assert_array_equal(gt.positions[0], [-0.0355094123046875154, -0.0070967674641926326,
                                                    0.0100241180501300375])
    q = np.array([0.747064124448400424, 0.448673366467715162, -0.443835884862102847, 0.208799213344654372])
    np.testing.assert_allclose(gt.rotations[0], Rotation.from_quat(q).as_matrix(), atol=1e-12)
    # estimated.txt starts at the origin with q = (0, 0, 1, 0): half a turn about z
    np.testing.assert_allclose(est.poses[0], np.diag([-1.0, -1.0, 1.0, 1.0]), atol=1e-15)
    # slambook2 ch4 example trajectoryError.cpp computes this RMSE of |log(gt_i^-1 est_i)| on these two
    # files (pairs by index, Sophus se(3) log): about 2.2073; posekit gives 2.2072786
    from posekit.geometry.se3 import se3_inverse, se3_log

    err = np.linalg.norm(se3_log(se3_inverse(gt.poses) @ est.poses), axis=1)
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(2.2072786, abs=1e-6)


def test_rgbd5_pose_file_without_timestamps(shared_data):
    path = shared_data("images/slambook2_rgbd5_poses/pose.txt")
    traj = read_tum(path)
    assert len(traj) == 5
    np.testing.assert_array_equal(traj.timestamps, np.arange(5.0))  # line index
    np.testing.assert_array_equal(traj.positions[4], [-1.55819, -0.301094, 1.6215])
    q = np.array([-0.02707, -0.250946, -0.0412848, 0.966741])
    np.testing.assert_allclose(traj.rotations[4], Rotation.from_quat(q).as_matrix(), atol=1e-12)
    assert detect(path).name == "tum"
    with pytest.raises(FormatError, match="expected 8 numbers"):
        read_tum(path, layout="tum")


def test_info_summaries_of_real_files(shared_data):
    path = shared_data(f"{SLAMBOOK}/groundtruth.txt")
    spec = detect(path)
    assert spec.name == "tum"
    summary = spec.summarize(path, None)
    assert summary["poses"] == 612
    assert summary["duration s"] == pytest.approx(1305031547.9431 - 1305031526.6721, abs=1e-3)
    gt = read_tum(path)
    assert summary["path length m"] == pytest.approx(np.linalg.norm(np.diff(gt.positions, axis=0), axis=1).sum())
    np.testing.assert_allclose(summary["bounds min"], gt.positions.min(axis=0))
    out = subprocess.run([sys.executable, "-m", "posekit", "info", str(path), "--json"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["format"] == "tum" and data["poses"] == 612


# ---------------------------------------------------------------------------- round trips


def test_tum_round_trip_exact(tmp_path, rng):
    traj = _random_traj(rng)
    path = tmp_path / "traj.tum"
    write_tum(traj, path, header="written by the test")
    back = read_tum(path)
    np.testing.assert_array_equal(back.timestamps, traj.timestamps)
    np.testing.assert_array_equal(back.positions, traj.positions)
    np.testing.assert_allclose(back.poses, traj.poses, rtol=0, atol=1e-15)
    assert path.read_text().startswith("# written by the test\n")


def test_real_tum_file_round_trip(tmp_path, shared_data):
    gt = read_tum(shared_data(f"{SLAMBOOK}/groundtruth.txt"))
    write_tum(gt, tmp_path / "gt.txt")
    back = read_tum(tmp_path / "gt.txt")
    np.testing.assert_array_equal(back.timestamps, gt.timestamps)
    np.testing.assert_allclose(back.poses, gt.poses, rtol=0, atol=1e-15)


def test_kitti_round_trip_with_times_sidecar(tmp_path, rng):
    traj = _random_traj(rng)
    path = tmp_path / "00.txt"
    write_kitti(traj, path)
    sidecar = times_sidecar_path(path)
    assert sidecar.name == "00.times.txt" and sidecar.exists()
    back = read_kitti(path)
    np.testing.assert_array_equal(back.timestamps, traj.timestamps)
    np.testing.assert_array_equal(back.poses, traj.poses)  # 12 numbers written exactly
    # without the sidecar the line index is the time
    sidecar.unlink()
    np.testing.assert_array_equal(read_kitti(path).timestamps, np.arange(len(traj), dtype=float))
    # explicit times
    np.testing.assert_array_equal(read_kitti(path, times=traj.timestamps).timestamps, traj.timestamps)
    # index timestamps need no sidecar
    write_kitti(traj.with_timestamps(np.arange(len(traj), dtype=float)), tmp_path / "b.kitti")
    assert not (tmp_path / "b.times.txt").exists()


def test_se2_trajectory_written_lifted(tmp_path):
    traj = Trajectory.from_xytheta([0.0, 0.5, 1.0], [[0, 0, 0], [1, 0, 0.5], [1, 1, 3.1]])
    write_tum(traj, tmp_path / "a.tum")
    back = read_tum(tmp_path / "a.tum")
    np.testing.assert_allclose(back.poses, traj.as_se3().poses, atol=1e-15)


def test_convert_tum_to_kitti_and_back(tmp_path, shared_data):
    src = shared_data(f"{SLAMBOOK}/estimated.txt")
    kitti = tmp_path / "est.kitti"
    _, dst_spec, kind = convert(src, kitti)
    assert (dst_spec.name, kind) == ("kitti", "trajectory")
    assert detect(kitti).name == "kitti"
    tum = tmp_path / "est_again.tum"
    convert(kitti, tum)
    a, b = read_tum(src), read_tum(tum)
    np.testing.assert_array_equal(a.timestamps, b.timestamps)
    np.testing.assert_allclose(a.poses, b.poses, atol=1e-15)
    # a ".txt" output name defaults to TUM; a .txt with 12 columns is detected as KITTI
    txt = tmp_path / "est_kitti.txt"
    convert(src, txt, dst_format="kitti")
    assert detect(txt).name == "kitti"
    _, spec, _ = convert(txt, tmp_path / "plain.txt")
    assert spec.name == "tum"
    summary = detect(kitti).summarize(kitti, None)
    assert summary["poses"] == 612 and summary["timestamps from"] == "est.times.txt"
    assert summary["time start"] == a.timestamps[0]


# ------------------------------------------------------------------------------ bad input


def _write(tmp_path, name: str, text: str):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = "1.0 0 0 0 0 0 0 1\n"


@pytest.mark.parametrize("text, line, message", [
    (GOOD + "2.0 0 0 0 0 0 1\n", 2, "expected 8 numbers per line"),
    (GOOD + "2.0 0 0 0 0 0 0 1 5\n", 2, "expected 8 numbers per line"),
    ("# header\n" + GOOD + "2.0 0 x 0 0 0 0 1\n", 3, "found 'x'"),
    (GOOD + "2.0 0 nan 0 0 0 0 1\n", 2, "non-finite"),
    (GOOD + "0.5 0 0 0 0 0 0 1\n", 2, "increase strictly"),
    (GOOD + "1.0 0 0 0 0 0 0 1\n", 2, "increase strictly"),
    ("# a\n\n" + GOOD + "# mid\n1.5 0 0 0 0 0 0 1 # ok\n\n0.5 0 0 0 0 0 0 1\n", 7, "increase strictly"),
    (GOOD + "2.0 0 0 0 0 0 0 0\n", 2, "quaternion qx qy qz qw is zero"),
    (GOOD + "2.0,0,0,0,0,0,0,1\n", 2, "expected numbers"),
])
def test_tum_bad_input_names_file_and_line(tmp_path, text, line, message):
    path = _write(tmp_path, "bad.tum", text)
    with pytest.raises(FormatError, match=message) as info:
        read_tum(path)
    assert info.value.line == line and info.value.path == str(path)
    assert f"bad.tum:{line}" in str(info.value)


def test_non_unit_quaternion_is_normalised_with_a_warning(tmp_path, caplog):
    path = _write(tmp_path, "q.tum", GOOD + "2.0 0 0 0 0 0 0 2\n")
    with caplog.at_level("WARNING", logger="posekit.io.tum"):
        traj = read_tum(path)
    np.testing.assert_array_equal(traj.poses[1], np.eye(4))
    assert "q.tum:2: quaternion norm 2" in caplog.text


def test_empty_files(tmp_path):
    for name, reader in (("empty.tum", read_tum), ("empty.kitti", read_kitti)):
        path = _write(tmp_path, name, "# only a comment\n\n")
        with pytest.raises(FormatError, match="no data lines"):
            reader(path)
    with pytest.raises(FormatError, match="file is empty"):
        detect(_write(tmp_path, "zero.tum", ""))


KITTI_ID = "1 0 0 0 0 1 0 0 0 0 1 0\n"


@pytest.mark.parametrize("text, line, message", [
    (KITTI_ID + "1 0 0 0 0 1 0 0 0 0 1\n", 2, "expected 12 numbers"),
    (KITTI_ID + "1 0 0 0 0 1 0 0 0 0 1 0 1\n", 2, "expected 12 numbers"),
    (KITTI_ID + "1 0 0 0 0 1 0 0 0 0 1 a\n", 2, "found 'a'"),
    (KITTI_ID + "1 0 0 0 0 1 0 0 0 0 nan 0\n", 2, "non-finite"),
    (KITTI_ID + "2 0 0 0 0 1 0 0 0 0 1 0\n", 2, "not a rotation"),
    (KITTI_ID + "-1 0 0 0 0 1 0 0 0 0 1 0\n", 2, "not a rotation"),
])
def test_kitti_bad_input(tmp_path, text, line, message):
    path = _write(tmp_path, "bad.kitti", text)
    with pytest.raises(FormatError, match=message) as info:
        read_kitti(path)
    assert info.value.line == line


def test_kitti_times_mismatch_and_unsorted(tmp_path):
    path = _write(tmp_path, "p.kitti", KITTI_ID * 3)
    _write(tmp_path, "p.times.txt", "0.0\n0.1\n")
    with pytest.raises(FormatError, match="3 poses but 2 timestamps"):
        read_kitti(path)
    _write(tmp_path, "p.times.txt", "0.0\n0.2\n0.1\n")
    with pytest.raises(FormatError, match="increase strictly") as info:
        read_kitti(path)
    assert info.value.line == 3 and info.value.path.endswith("p.times.txt")


def test_failed_write_leaves_no_file(tmp_path, rng):
    traj = _random_traj(rng, 5)

    class Boom(Trajectory):
        def quat_xyzw(self):
            raise RuntimeError("disk on fire")

    bad = Boom(traj.timestamps, traj.poses)
    with pytest.raises(RuntimeError):
        write_tum(bad, tmp_path / "out.tum")
    assert list(tmp_path.iterdir()) == []


def test_sniff_rejects_other_numeric_files(tmp_path):
    # 8 numeric columns whose last four are not a unit quaternion: not TUM
    path = _write(tmp_path, "data.txt", "1 2 3 4 5 6 7 8\n2 3 4 5 6 7 8 9\n")
    with pytest.raises(FormatError, match="cannot tell the file format"):
        detect(path)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(1, 30), st.integers(-6, 9))
def test_tum_and_kitti_round_trip_property(tmp_path_factory, seed, n, exponent):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 10.0 ** exponent) + np.cumsum(rng.uniform(1e-6, 1.0, n))
    traj = Trajectory.from_positions_quat_xyzw(t, rng.normal(size=(n, 3)) * 10.0 ** exponent,
                                               Rotation.random(n, random_state=rng).as_quat())
    folder = tmp_path_factory.mktemp("rt")
    write_tum(traj, folder / "a.tum")
    write_kitti(traj, folder / "a.kitti")
    for back in (read_tum(folder / "a.tum"), read_kitti(folder / "a.kitti")):
        np.testing.assert_array_equal(back.timestamps, traj.timestamps)
        np.testing.assert_array_equal(back.positions, traj.positions)
        np.testing.assert_allclose(back.rotations, traj.rotations, rtol=0, atol=1e-15)
