"""Hostile input for every reader (issue 22): a seeded fuzz run, hand-written reproducers of
what it found, and the
named crashes of the issue, each with the message a user now gets.

The fuzz run (``tests/fuzz_readers_engine.py``) mutates small synthetic seeds of every format and
runs each mutant through ``detect``, ``summarize`` (``posekit info``) and every reader
(``posekit convert``) in a child process whose address space is capped at 2 GiB, with a deadline
of 10 s CPU (30 s wall) per mutant.  ``POSEKIT_FUZZ_EXAMPLES`` (mutants per format, default 40) and
``POSEKIT_FUZZ_SEED`` (default 0) run a longer or different campaign.
"""

from __future__ import annotations

import bz2
import gzip
import json
import os
import re
import subprocess
import sys
import tracemalloc
from pathlib import Path

import fuzz_readers_engine as engine
import numpy as np
import pytest

from posekit.errors import FormatError
from posekit.io.registry import detect, get_format

ROOT = Path(__file__).resolve().parents[2]
FORMATS = ["bop", "carmen", "dpslam", "g2o", "isam", "kitti", "mines", "opencv-xml", "opencv-yaml", "pcd", "ply",
           "relations", "tum", "uavlog", "vtk"]
EXAMPLES = int(os.environ.get("POSEKIT_FUZZ_EXAMPLES", "40"))
SEED = int(os.environ.get("POSEKIT_FUZZ_SEED", "0"))


# ------------------------------------------------------------------------------ the fuzz run
@pytest.fixture(scope="module")
def fuzz_report() -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join(
        [str(ROOT / "src"), str(ROOT / "tests"), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, str(ROOT / "tests" / "fuzz_readers_engine.py"), "--seed", str(SEED),
                           "--examples", str(EXAMPLES)], capture_output=True, text=True, env=env,
                          timeout=60 + 20 * EXAMPLES, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


@pytest.mark.slow
@pytest.mark.parametrize("fmt", FORMATS)
def test_every_mutant_gives_a_clean_error_or_a_valid_object(fuzz_report, fmt):
    result = fuzz_report[fmt]
    assert result["mutants"] == EXAMPLES
    assert result["findings"] == [], f"{fmt}: {json.dumps(result['findings'][:5], indent=1)}"


def test_mutators_produce_the_hostile_kinds_the_issue_names():
    import random

    rnd = random.Random(3)
    kinds = {engine.mutate("graph.g2o.gz", gzip.compress(b"VERTEX_SE2 0 0 0 0\n"), rnd)[0] for _ in range(300)}
    assert {"truncate", "bitflip", "number", "lying_header", "bomb", "wrong_type", "raw_bitflip",
            "gzip_bomb", "blank_bomb", "utf8"} <= kinds
    bomb = engine._bomb("calib.yml", random.Random(1))
    assert bomb.startswith(b"%YAML:1.0")


def test_a_mutant_that_crashes_is_reported_with_its_exception(tmp_path):
    from posekit.io.registry import FormatSpec

    buggy = FormatSpec(name="buggy", description="a reader with a bug", suffixes=(".tum",),
                       summarize=lambda p, progress: {}, readers={"thing": lambda p: int("x")})
    path = tmp_path / "a.tum"
    path.write_text("1 0 0 0 0 0 0 1\n")
    found = engine.run_one(buggy, path, "a.tum")
    assert found is not None and found["error"] == "ValueError"


# ------------------------------------------------------------------ regression cases
def _corrupt_gzip(text: bytes) -> bytes:
    data = bytearray(gzip.compress(text, mtime=0))
    data[len(data) // 2] ^= 0xFF  # a flipped byte in the deflate stream
    return bytes(data)


def _uavlog_files(**replace: bytes) -> dict[str, bytes]:
    return {**engine.uavlog_seed(), **replace}


_NPY_TIMES = engine.uavlog_seed()["laser_times.npy"]
_G2O = b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n" * 20

_PCD_4GB = (b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 357913941\n"
            b"HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 357913941\nDATA binary_compressed\n"
            + (256 * 170).to_bytes(4, "little") + (0xFFFFFFFC).to_bytes(4, "little")  # 43 KB said to expand to 4 GiB
            + bytes(range(256)) * 170)

#: The files of the issue's named crashes, hand-written: (format, kind) -> (file name, content).
ISSUE_FILES: dict[tuple[str, str], tuple[str, bytes]] = {
    ("bop", "depth_scale_list"): ("scene_camera.json", b'{"0": {"cam_K": [572.4, 0, 325.3, 0, 573.6, 242.0, 0, 0, 1], "depth_scale": [0.1], "cam_R_w2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_w2c": [0, 0, 0]}}'),
    ("bop", "invalid_utf8"): ("scene_gt.json", b'{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [10, 20, 500], "obj_\xff": 1}], "1": [{"cam_R_m2c": [0, -1, 0, 1, 0, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 700], "obj_id": 5}]}'),
    ("bop", "obj_id_fraction"): ("scene_gt.json", b'{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [10, 20, 500], "obj_id": 1.5}], "1": [{"cam_R_m2c": [0, -1, 0, 1, 0, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 700], "obj_id": 5}]}'),
    ("bop", "obj_id_string"): ("scene_gt.json", b'{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [10, 20, 500], "obj_id": "one"}], "1": [{"cam_R_m2c": [0, -1, 0, 1, 0, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 700], "obj_id": 5}]}'),
    ("bop", "symmetry_axis_missing"): ("models_info.json", b'{"1": {"diameter": 102.1, "min_x": -37.9, "min_y": -38.8, "min_z": -45.9, "size_x": 75.9, "size_y": 77.6, "size_z": 91.8, "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]], "symmetries_continuous": [{"offset": [0, 0, 0]}]}}'),
    ("bop", "symmetry_not_list"): ("models_info.json", b'{"1": {"diameter": 102.1, "min_x": -37.9, "min_y": -38.8, "min_z": -45.9, "size_x": 75.9, "size_y": 77.6, "size_z": 91.8, "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]], "symmetries_continuous": [7]}}'),
    ("bop", "symmetry_wrong_size"): ("models_info.json", b'{"1": {"diameter": 102.1, "min_x": -37.9, "min_y": -38.8, "min_z": -45.9, "size_x": 75.9, "size_y": 77.6, "size_z": 91.8, "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 1]], "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}}'),
    ("carmen", "huge_timestamps"): ("log.clf", (
        b'# CARMEN log\n'
        b'PARAM robot_front_laser_max 81.9 nohost 1e300\n'
        b'ODOM 0.0 0.0 0.0 0.0 0.0 0.0 1e300 host 1e300\n'
        b'FLASER 8 1.00 1.10 1.20 1.30 1.40 1.50 1.60 1.70 0.1 0.0 0.0 0.1 0.0 0.0 2e300 host 1e300\n'
        b'ODOM 0.2 0.0 0.01 0.0 0.0 0.0 3e300 host 1e300\n'
        b'FLASER 8 1.00 1.10 1.20 1.30 1.40 1.50 1.60 1.70 0.3 0.0 0.02 0.3 0.0 0.02 4e300 host 1e300\n'
        b'ROBOTLASER1 0 -1.57 3.14 0.39 81.9 0.01 0 8 1.00 1.10 1.20 1.30 1.40 1.50 1.60 1.70 0 0.3 0.0 0.02 0.3 0.0 0.02 0 0 0 0 0 5e300 host 1e300\n'
    )),
    ("g2o", "fractional_node_id"): ("graph.g2o", (
        b'VERTEX_SE2 0 0 0 0\n'
        b'VERTEX_SE2 1 1 0 0.1\n'
        b'VERTEX_SE2 2 2 0.1 0.2\n'
        b'EDGE_SE2 0 1 1 0 0.1 500 0 0 500 0 5000\n'
        b'EDGE_SE2 1.5 2 1 0.1 0.1 500 0 0 500 0 5000\n'
        b'EDGE_SE2 0 2 2 0.1 0.2 500 0 0 500 0 5000\n'
    )),
    ("g2o", "node_id_beyond_int64"): ("graph.g2o", (
        b'VERTEX_SE2 0 0 0 0\n'
        b'VERTEX_SE2 1 1 0 0.1\n'
        b'VERTEX_SE2 99999999999999999999999 2 0.1 0.2\n'
        b'EDGE_SE2 0 1 1 0 0.1 500 0 0 500 0 5000\n'
        b'EDGE_SE2 1 2 1 0.1 0.1 500 0 0 500 0 5000\n'
        b'EDGE_SE2 0 2 2 0.1 0.2 500 0 0 500 0 5000\n'
    )),
    ("isam", "fractional_node_id"): ("graph.isam", (
        b'ODOMETRY 0 1 1 0 0.1 10 0 0 10 0 30\n'
        b'EDGE2 1.5 2 1 0 0.1 10 0 0 10 0 30\n'
        b'EDGE2 0 2 2 0.1 0.2 10 0 0 10 0 30\n'
    )),
    ("isam", "huge_information"): ("graph.isam", (
        b'ODOMETRY 0 1 1 0 0.1 1e200 0 0 10 0 30\n'
        b'EDGE2 1 2 1 0 0.1 10 0 0 10 0 30\n'
        b'EDGE2 0 2 2 0.1 0.2 10 0 0 10 0 30\n'
    )),
    ("opencv-yaml", "nested_aliases"): ("calib.yml", (
        b'%YAML:1.0\n'
        b'---\n'
        b'a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n'
        b'a1: &a1 [*a0, *a0, *a0, *a0, *a0, *a0, *a0, *a0, *a0]\n'
        b'a2: &a2 [*a1, *a1, *a1, *a1, *a1, *a1, *a1, *a1, *a1]\n'
        b'a3: &a3 [*a2, *a2, *a2, *a2, *a2, *a2, *a2, *a2, *a2]\n'
        b'a4: &a4 [*a3, *a3, *a3, *a3, *a3, *a3, *a3, *a3, *a3]\n'
        b'a5: &a5 [*a4, *a4, *a4, *a4, *a4, *a4, *a4, *a4, *a4]\n'
        b'a6: &a6 [*a5, *a5, *a5, *a5, *a5, *a5, *a5, *a5, *a5]\n'
        b'a7: &a7 [*a6, *a6, *a6, *a6, *a6, *a6, *a6, *a6, *a6]\n'
        b'a8: &a8 [*a7, *a7, *a7, *a7, *a7, *a7, *a7, *a7, *a7]\n'
        b'a9: &a9 [*a8, *a8, *a8, *a8, *a8, *a8, *a8, *a8, *a8]\n'
    )),
    ("pcd", "rgb_wrong_size"): ("cloud.pcd", (
        b'# .PCD v0.7\n'
        b'VERSION 0.7\n'
        b'FIELDS x y z rgb\n'
        b'SIZE 4 4 4 2\n'
        b'TYPE F F F U\n'
        b'COUNT 1 1 1 2\n'
        b'WIDTH 2\n'
        b'HEIGHT 1\n'
        b'VIEWPOINT 0 0 0 1 0 0 0\n'
        b'POINTS 2\n'
        b'DATA ascii\n'
        b'1 2 3 7 8\n'
        b'4 5 6 9 10\n'
    )),
    ("tum", "huge_quaternion"): ("traj.tum", (
        b'# t x y z qx qy qz qw\n'
        b'1.0 0 0 0 0 0 0 1\n'
        b'1.1 0.1 0 0 0 0 1e200 1e200\n'
        b'1.2 0.2 0.01 0 0 0 0.0998334 0.9950042\n'
    )),
    ("vtk", "negative_cell_count"): ("mesh.vtk", (
        b'# vtk DataFile Version 3.0\n'
        b't\n'
        b'ASCII\n'
        b'DATASET POLYDATA\n'
        b'POINTS 3 float\n'
        b'0 0 0 1 0 0 0 1 0\n'
        b'POLYGONS 2 8\n'
        b'3 0 1 2\n'
        b'-3 0 1 2\n'
    )),
    ("vtk", "negative_polygon_count"): ("mesh.vtk", (
        b'# vtk DataFile Version 3.0\n'
        b't\n'
        b'ASCII\n'
        b'DATASET POLYDATA\n'
        b'POINTS 3 float\n'
        b'0 0 0 1 0 0 0 1 0\n'
        b'POLYGONS -1 4\n'
        b'3 0 1 2\n'
    )),
    ("g2o", "corrupt_gzip"): ("graph.g2o.gz", _corrupt_gzip(_G2O)),
    ("pcd", "header_claims_4gb"): ("cloud.pcd", _PCD_4GB),
}

#: Tiny hand-written reproducers of the crash kinds the fuzzer found (one per kind): format,
#: file name, content (bytes, or the files of a UAV log folder).
REGRESSIONS: list[tuple[str, str, bytes | dict[str, bytes]]] = [
    ("bop", "scene_camera.json", b'{"0": {"cam_K": "one", "depth_scale": 1.0}}'),  # TypeError
    ("bop", "models_info.json", b'{"1": {"diameter": 10, "symmetries_discrete": [[1, 2]]}}'),
    ("bop", "scene_gt.json", b'{"0": [{"obj_id": 1, "cam_R_m2c": "\xff\xfe"}]}'),  # UnicodeDecodeError
    ("bop", "scene_camera.json", b"[" * 100_000),  # RecursionError
    ("opencv-xml", "calib.xml", b"<?xml version='1.0'?><opencv_storage>" + b"<a>" * 100_000),
    ("g2o", "graph.g2o.gz", gzip.compress(_G2O)[:-12]),  # EOFError: a truncated gzip stream
    ("g2o", "graph.g2o.gz", _corrupt_gzip(_G2O)),  # zlib.error
    ("relations", "log.relations.gz", _corrupt_gzip(b"1.0 2.0 0.1 0 0 0 0 0.01\n" * 40)),
    ("isam", "graph.isam", (b"Pose2d_Node 0\nPose2d_Node 1\n"
                            b"Pose2d_Pose2d_Factor 0 1 (1, 0, 0) {1e300, 0, 0, 1, 0, 1}\n")),  # LinAlgError
    ("carmen", "log.clf.bz2", bz2.compress(b"ODOM 0 0 0 0 0 0 1e300 h 1e300\n" * 3)),
    ("uavlog", "flight.uavlog", _uavlog_files(  # a bit-flipped .npy header: TokenError
        **{"laser_times.npy": _NPY_TIMES.replace(b"'shape': (", b"'shape': \x00(", 1)})),
    ("uavlog", "flight.uavlog", _uavlog_files(  # a header longer than the file: a 4 GB read
        **{"laser_times.npy": _NPY_TIMES[:8] + b"\xff\xff\xff\x7f" + _NPY_TIMES[12:]})),
]


@pytest.mark.parametrize("fmt, name, content", REGRESSIONS,
                         ids=[f"{fmt}/{name}#{k}" for k, (fmt, name, _) in enumerate(REGRESSIONS)])
def test_regression_case_gives_a_clean_error_or_a_valid_object(fmt, name, content, tmp_path):
    target = tmp_path / name
    if isinstance(content, dict):
        target.mkdir()
        for file, data in content.items():
            (target / file).write_bytes(data)
    else:
        target.write_bytes(content)
    found = engine.run_one(get_format(fmt), target, name)
    assert found is None, found


def test_there_is_a_reproducer_for_every_crash_kind_of_the_issue():
    kinds = " ".join(kind for _, kind in ISSUE_FILES)
    for kind in ("huge_timestamps", "huge_quaternion", "fractional_node_id", "huge_information", "rgb_wrong_size",
                 "header_claims_4gb", "negative_cell_count", "nested_aliases", "obj_id_string", "depth_scale_list",
                 "symmetry_wrong_size", "invalid_utf8", "corrupt_gzip"):
        assert kind in kinds
    assert any(content[:1] == b"[" and len(content) >= 100_000 for _, _, content in REGRESSIONS
               if isinstance(content, bytes))  # the recursion bomb


# -------------------------------------------------------------------- the issue's crashes
def _error(read, path) -> FormatError:
    with pytest.raises(FormatError) as info:
        read(path)
    assert Path(path).name in str(info.value)
    return info.value


def _case(tmp_path: Path, fmt: str, kind: str) -> Path:
    name, content = ISSUE_FILES[(fmt, kind)]
    target = tmp_path / name
    target.write_bytes(content)
    return target


def test_corrupt_gzip_is_a_format_error_in_detection_and_reading(tmp_path):
    from posekit.io.g2o import read_g2o

    path = _case(tmp_path, "g2o", "corrupt_gzip")
    err = _error(read_g2o, path)
    assert "gzip data cannot be read" in err.detail
    head = tmp_path / "head.clf.gz"
    head.write_bytes(path.read_bytes())
    with pytest.raises(FormatError, match="head.clf.gz"):
        detect(head)


def test_huge_carmen_timestamps_are_summarised_without_a_date(tmp_path):
    from posekit.io.carmen import summarize_carmen

    summary = summarize_carmen(_case(tmp_path, "carmen", "huge_timestamps"))
    assert summary["time span s"][0] == pytest.approx(1e300)
    assert "start (UTC)" not in summary


def test_huge_tum_quaternion_names_the_line(tmp_path):
    from posekit.io.tum import read_tum

    err = _error(read_tum, _case(tmp_path, "tum", "huge_quaternion"))
    assert err.line == 3 and "too large to normalise" in err.detail


@pytest.mark.parametrize(("fmt", "read_name", "line"), [("g2o", "read_g2o", 5), ("isam", "read_isam", 2)])
def test_fractional_node_ids_are_errors_naming_the_line(tmp_path, fmt, read_name, line):
    import importlib

    read = getattr(importlib.import_module(f"posekit.io.{fmt}"), read_name)
    err = _error(read, _case(tmp_path, fmt, "fractional_node_id"))
    assert err.line == line and "expected an integer node id" in err.detail and "'1.5'" in err.detail


def test_node_id_beyond_64_bits_is_refused(tmp_path):
    from posekit.io.g2o import read_g2o

    err = _error(read_g2o, _case(tmp_path, "g2o", "node_id_beyond_int64"))
    assert err.line == 3 and "64-bit" in err.detail


def test_huge_isam_information_overflows_into_a_message(tmp_path):
    from posekit.io.isam import read_isam

    with np.errstate(over="ignore"):
        err = _error(read_isam, _case(tmp_path, "isam", "huge_information"))
    assert err.line == 1 and "too large for float64" in err.detail


def test_pcd_rgb_of_the_wrong_size_stays_a_plain_field(tmp_path):
    from posekit.io.pcd import read_pcd

    cloud = read_pcd(_case(tmp_path, "pcd", "rgb_wrong_size"))
    assert cloud.colors is None
    np.testing.assert_array_equal(cloud.fields["rgb"], [[7, 8], [9, 10]])


def test_pcd_header_claiming_4_gib_fails_before_allocating(tmp_path):
    from posekit.io.pcd import read_pcd

    path = _case(tmp_path, "pcd", "header_claims_4gb")
    tracemalloc.start()
    try:
        err = _error(read_pcd, path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "expands at most 88x" in err.detail
    assert peak < 8 * path.stat().st_size + (1 << 20)


def test_negative_vtk_cell_counts_name_the_line(tmp_path):
    from posekit.io.vtk import read_vtk

    err = _error(read_vtk, _case(tmp_path, "vtk", "negative_cell_count"))
    assert "negative point count -3" in err.detail and err.line == 9
    err = _error(read_vtk, _case(tmp_path, "vtk", "negative_polygon_count"))
    assert "must not be negative" in err.detail


def test_binary_vtk_keyword_line_cut_short_is_a_format_error(tmp_path):
    from posekit.io.vtk import read_vtk

    path = tmp_path / "cut.vtk"
    path.write_bytes(b"# vtk DataFile Version 3.0\nt\nBINARY\nDATASET POLYDATA\nPOINTS 3\n")
    err = _error(read_vtk, path)
    assert "expected 3 words" in err.detail


@pytest.mark.parametrize("name", ["scene_gt.json", "scene_camera.json", "models_info.json"])
def test_deep_json_is_refused(tmp_path, name):
    from posekit.io.bop import summarize_bop

    path = tmp_path / name
    path.write_text("[" * 100000 + "]" * 100000)
    assert "nested too deeply" in _error(lambda p: summarize_bop(p), path).detail


@pytest.mark.parametrize(("kind", "message"), [
    ("obj_id_string", "'obj_id' of entry '0' must be an integer, got 'one'"),
    ("obj_id_fraction", "'obj_id' of entry '0' must be an integer, got '1.5'"),
    ("depth_scale_list", "'depth_scale' of entry '0' must be a positive number, got '[0.1]'"),
    ("symmetry_wrong_size", "'symmetries_discrete' of entry '1' must hold 16 numbers each"),
    ("symmetry_not_list", "'symmetries_continuous' of entry '1' must be objects"),
    ("symmetry_axis_missing", "has no 'axis'"),
    ("invalid_utf8", "not UTF-8 text"),
])
def test_wrongly_typed_bop_fields_are_format_errors(tmp_path, kind, message):
    from posekit.io.bop import summarize_bop

    err = _error(lambda p: summarize_bop(p), _case(tmp_path, "bop", kind))
    assert message in err.detail


def test_deep_xml_is_refused(tmp_path):
    from posekit.io.opencv_yaml import read_opencv_storage

    path = tmp_path / "deep.xml"
    path.write_text('<?xml version="1.0"?>\n<opencv_storage>' + "<a>" * 5000 + "</a>" * 5000 + "</opencv_storage>")
    assert "nested more than 100 levels" in _error(read_opencv_storage, path).detail


def test_deep_and_aliased_yaml_are_refused_quickly(tmp_path):
    from posekit.io.opencv_yaml import read_opencv_storage

    path = _case(tmp_path, "opencv-yaml", "nested_aliases")
    assert path.stat().st_size < 600
    assert "YAML alias" in _error(read_opencv_storage, path).detail
    deep = tmp_path / "deep.yml"
    deep.write_text("%YAML:1.0\n---\nk: " + "[" * 5000 + "]" * 5000 + "\n")
    assert "nesting depth" in _error(read_opencv_storage, deep).detail


def test_gzip_of_blank_lines_is_read_in_well_under_a_second_per_100_mb(tmp_path):
    import time

    from posekit.io.relations import read_relations

    path = tmp_path / "blank.relations.gz"
    path.write_bytes(gzip.compress(b"\n" * (100 << 20), compresslevel=9, mtime=0))
    assert path.stat().st_size < 200_000
    start = time.process_time()
    err = _error(read_relations, path)
    assert time.process_time() - start < 5.0
    assert "no relations" in err.detail or "empty" in err.detail or "holds no" in err.detail


def test_decompressed_size_limit_is_configurable(tmp_path, monkeypatch):
    from posekit.io.carmen import read_carmen
    from posekit.util.limits import DEFAULT_MAX_DECOMPRESSED_BYTES, max_decompressed_bytes

    assert max_decompressed_bytes() == DEFAULT_MAX_DECOMPRESSED_BYTES == 4 << 30
    monkeypatch.setenv("POSEKIT_MAX_DECOMPRESSED_BYTES", "1M")
    assert max_decompressed_bytes() == 1 << 20
    path = tmp_path / "big.clf.bz2"
    path.write_bytes(bz2.compress(b"# comment\n" * 300_000))
    err = _error(read_carmen, path)
    assert "decompresses to more than 1048576 bytes" in err.detail
    monkeypatch.setenv("POSEKIT_MAX_DECOMPRESSED_BYTES", "lots")
    with pytest.raises(FormatError, match="POSEKIT_MAX_DECOMPRESSED_BYTES"):
        max_decompressed_bytes()


def test_lzf_block_larger_than_the_limit_is_refused(monkeypatch):
    from posekit.io.lzf import lzf_compress_python, lzf_decompress

    data = lzf_compress_python(b"\0" * 100_000)
    monkeypatch.setenv("POSEKIT_MAX_DECOMPRESSED_BYTES", "50000")
    with pytest.raises(FormatError, match="more than the limit 50000"):
        lzf_decompress(data, 100_000)


# ---------------------------------------------------------------------------- UAV log folders
def _uavlog(tmp_path: Path, **files: bytes | str | None) -> Path:
    folder = tmp_path / "f.uavlog"
    folder.mkdir()
    for name, content in {**engine.uavlog_seed(), **files}.items():
        if content is None:
            (folder / name).mkdir()
        elif isinstance(content, str):
            os.symlink(content, folder / name)
        else:
            (folder / name).write_bytes(content)
    return folder


def _uav_error(folder: Path) -> FormatError:
    from posekit.io.uavlog import read_uavlog

    with pytest.raises(FormatError) as info:
        read_uavlog(folder)
    assert "f.uavlog" in str(info.value)
    return info.value


def test_uavlog_seed_is_valid(tmp_path):
    from posekit.io.uavlog import read_uavlog

    log = read_uavlog(_uavlog(tmp_path))
    assert log.ranges.shape == (3, 16) and len(log.imu) == 12 and log.meta["seed"] == 3


@pytest.mark.parametrize(("files", "message"), [
    ({"meta.yaml": None}, "is a folder; expected a regular file"),
    ({"meta.yaml": engine.uavlog_seed()["meta.yaml"] + b"note: \xff\n"}, "not UTF-8 text"),
    ({"meta.yaml": b"format: posekit-uavlog\nversion: 1\nlaser: 5\n"}, "'laser' block must be a mapping"),
    ({"meta.yaml": engine.uavlog_seed()["meta.yaml"] + b"a: &a [1, 2]\nb: *a\n"}, "YAML alias"),
    ({"imu.txt": b"0 0 0 0 0.1 0 9.8\nnan 0 0 0 0.1 0 9.8\n"}, "non-finite value"),
    ({"imu.txt": b"0 0 0 0 0 0 0\n0.005 0 0 0 0 0 0\n"}, "no gravity"),
    ({"imu.txt": "/dev/zero"}, "leads out of its folder"),
    ({"baro.txt": "../outside.txt"}, "leads out of its folder"),
    ({"laser_times.npy": engine._npy_bytes(np.array([0.0, np.nan, 0.05]))}, "NaN or infinite"),
])
def test_hostile_uavlog_folders_are_refused(tmp_path, files, message):
    (tmp_path / "outside.txt").write_bytes(engine.uavlog_seed()["baro.txt"])
    assert message in _uav_error(_uavlog(tmp_path, **files)).detail


def test_npy_header_declaring_2_to_the_40_elements_is_refused_before_allocating(tmp_path):
    raw = engine.uavlog_seed()["laser_times.npy"]
    lying = re.sub(rb"'shape': \([^)]*\)", b"'shape': (1099511627776,)", raw, count=1)
    tracemalloc.start()
    try:
        err = _uav_error(_uavlog(tmp_path, **{"laser_times.npy": lying}))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "header declares shape (1099511627776,)" in err.detail
    assert peak < 1 << 20


def test_streams_are_read_only_from_regular_files(tmp_path):
    from posekit.io.tum import read_tum

    with pytest.raises(FormatError, match="not a regular file"):
        read_tum("/dev/zero")
    os.mkfifo(tmp_path / "pipe.tum")
    with pytest.raises(FormatError, match="not a regular file"):
        read_tum(tmp_path / "pipe.tum")



def test_line_numbers_stay_exact_across_skipped_blank_runs(tmp_path):
    from posekit.io.relations import read_relations

    path = tmp_path / "gaps.relations"
    path.write_bytes(b"1 2 0 0 0 0 0 0\n" + b"\n \r\n\t\n" * 50 + b"   \n" * 30 + b"2 3 0 0 0 0 0 0\n"
                     + b"\n" * 100 + b"3 4 0 0 0 zero 0 0\n")
    err = _error(read_relations, path)
    assert err.line == 1 + 150 + 30 + 1 + 100 + 1
