"""OpenCV FileStorage YAML/XML: real calibration files, round trips through cv2.FileStorage."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from posekit.errors import FormatError
from posekit.io.opencv_calibration import (
    CameraCalibration,
    read_camera_calibration,
    read_stereo_calibration,
    write_camera_calibration,
    write_stereo_calibration,
)
from posekit.io.opencv_yaml import read_opencv_storage, write_opencv_storage
from posekit.io.registry import detect
from posekit.types.camera import CameraIntrinsics, StereoCalibration

STEREO = "images/opencv_stereo"


def _cv_read(path, names):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    out = {}
    for name in names:
        node = fs.getNode(name)
        if node.isString():
            out[name] = node.string()
        elif node.isInt() or node.isReal():
            out[name] = node.real()
        else:
            out[name] = node.mat()
    fs.release()
    return out


# ------------------------------------------------------------------------------ real files


def test_left_intrinsics_file(shared_data):
    path = shared_data(f"{STEREO}/left_intrinsics.yml")
    storage = read_opencv_storage(path)
    assert storage["nframes"] == 13 and storage["image_width"] == 640 and storage["flags"] == 2
    assert storage["per_view_reprojection_errors"].dtype == np.float32  # dt: f
    cal = read_camera_calibration(path)
    intr = cal.intrinsics
    # values verbatim from the file
    assert intr.fx == intr.fy == 5.3591573396163199e+02
    assert (intr.cx, intr.cy) == (3.4228315473308373e+02, 2.3557082909788173e+02)
    assert (intr.width, intr.height) == (640, 480)
    np.testing.assert_array_equal(intr.distortion_coeffs, [-2.6637260909660682e-01, -3.8588898922304653e-02,
                                                           1.7831947042852964e-03, -2.8122100441115472e-04,
                                                           2.3839153080878486e-01])
    assert cal.reprojection_error == pytest.approx(0.39259, abs=1e-5)  # SOURCES.md: 0.393 px
    assert cal.per_view_errors.shape == (13,)
    # per-view extrinsics -> board poses in the camera frame; view 0 is rvec/tvec of the first row
    assert cal.T_camera_board.shape == (13, 4, 4)
    R0, _ = cv2.Rodrigues(np.array([1.6866673097722978e-01, 2.7567195383689680e-01, 1.3463666677617407e-02]))
    np.testing.assert_allclose(cal.T_camera_board[0, :3, :3], R0, atol=1e-12)
    np.testing.assert_array_equal(cal.T_camera_board[0, :3, 3], [-7.5217911266918208e-02,
                                                                 -1.0895943925991841e-01, 3.9970206949907272e-01])
    # the board (8 x 5 inner squares of 2.5 cm) lies in front of the camera in every view
    assert np.all(cal.T_camera_board[:, 2, 3] > 0.25) and np.all(cal.T_camera_board[:, 2, 3] < 0.45)
    # every matrix equals what cv2.FileStorage reads
    ref = _cv_read(path, ["camera_matrix", "distortion_coefficients", "extrinsic_parameters",
                          "per_view_reprojection_errors", "avg_reprojection_error", "square_size"])
    for key in ("camera_matrix", "distortion_coefficients", "extrinsic_parameters", "per_view_reprojection_errors"):
        np.testing.assert_array_equal(storage[key], ref[key])
    assert storage["avg_reprojection_error"] == ref["avg_reprojection_error"]
    assert storage["square_size"] == ref["square_size"]


CHESSBOARD_VIEWS = ["left01", "left02", "left03", "left04", "left05", "left06", "left07", "left08", "left09",
                    "left11", "left12", "left13", "left14"]  # the 13 frames of left_intrinsics.yml, in order


def test_calibration_reprojects_the_real_chessboards(shared_data):
    """Board corners found in the real images, reprojected with the file's intrinsics and per-view
    poses through CameraIntrinsics.project, give back OpenCV's per-view RMS reprojection errors."""
    cal = read_camera_calibration(shared_data(f"{STEREO}/left_intrinsics.yml"))
    from posekit.geometry.se3 import transform_points

    # object points as in OpenCV's calibration sample: (j * square, i * square, 0), 9 x 6 inner corners
    board = np.array([[j * 0.025, i * 0.025, 0.0] for i in range(6) for j in range(9)])
    for k, name in enumerate(CHESSBOARD_VIEWS):
        image = cv2.imread(str(shared_data(f"images/opencv_chessboard_calib/{name}.jpg")), cv2.IMREAD_GRAYSCALE)
        found, corners = cv2.findChessboardCorners(image, (9, 6))
        assert found, name
        corners = cv2.cornerSubPix(image, corners, (11, 11), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.1)).reshape(-1, 2)
        projected = cal.intrinsics.project(transform_points(cal.T_camera_board[k], board))
        rms = np.sqrt(np.mean(np.sum((projected - corners) ** 2, axis=1)))
        # measured: 0.1930 vs 0.19297 (left01) ... 1.1834 vs 1.1820 (left02); corner refinement differs slightly
        assert rms == pytest.approx(cal.per_view_errors[k], abs=5e-3), name
        # without the distortion model the same poses miss by pixels
        ideal = cal.intrinsics.project(transform_points(cal.T_camera_board[k], board), distort=False)
        assert np.sqrt(np.mean(np.sum((ideal - corners) ** 2, axis=1))) > 1.0


REAL_STORAGE_FILES = [f"{STEREO}/left_intrinsics.yml", f"{STEREO}/intrinsics.yml", f"{STEREO}/calibration.yml",
                      "images/opencv_chessboard_calib/tutorial_out_camera_data.yml",
                      "images/opencv_chessboard_calib/stereo_calib.xml", "images/opencv_features/H1to3p.xml",
                      "images/opencv_real_time_pose_box/cookies_ORB.yml"]


@pytest.mark.parametrize("relative", REAL_STORAGE_FILES)
def test_every_real_storage_file_reads_as_opencv_does(shared_data, relative):
    path = shared_data(relative)
    data = read_opencv_storage(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        assert sorted(data) == sorted(fs.root().keys())
        for key, value in data.items():
            node = fs.getNode(key)
            if isinstance(value, np.ndarray):
                mat = node.mat()
                assert value.dtype == mat.dtype, key
                np.testing.assert_array_equal(value, mat.reshape(value.shape), err_msg=key)
            elif isinstance(value, list):
                assert node.size() == len(value)
                picks = range(0, len(value), max(1, len(value) // 300))  # cv2 node access is slow
                assert [node.at(i).string() if isinstance(value[i], str) else node.at(i).real()
                        for i in picks] == [value[i] for i in picks]
            elif isinstance(value, str):
                assert node.string() == value
            else:
                assert node.real() == value, key
    finally:
        fs.release()
    if relative.endswith("cookies_ORB.yml"):
        assert data["points_3d"].shape == (5914, 1, 3)  # SOURCES.md: 5,914 3-D points (dt "3f")


def test_stereo_intrinsics_file(shared_data):
    path = shared_data(f"{STEREO}/intrinsics.yml")
    stereo = read_stereo_calibration(path, image_size=(640, 480))
    assert stereo.left.fx == 5.3480326845051309e+02 and stereo.left.cx == 3.3568643204394891e+02
    assert stereo.right.cx == 3.3455744527912015e+02 and stereo.right.cy == 2.4205324573376600e+02
    assert (stereo.left.k1, stereo.left.k2) == (2.9589439552724328e-01, -1.0354662043042675e+00)
    assert stereo.right.k1 == -1.6916358306948096e-01 and stereo.right.k3 == 0.0
    assert stereo.T_right_left is None
    assert stereo.left.width == 640


def test_detect_and_summarise(shared_data):
    path = shared_data(f"{STEREO}/left_intrinsics.yml")
    spec = detect(path)
    assert spec.name == "opencv-yaml"
    summary = spec.summarize(path, None)
    assert summary["camera fx fy cx cy"][0] == pytest.approx(535.9157, abs=1e-4)
    assert summary["extrinsic_parameters"] == "matrix 13 x 6 float64"
    assert detect(shared_data(f"{STEREO}/calibration.yml")).name == "opencv-yaml"


# ------------------------------------------------------------------- cv2 compatibility


SAMPLE = {
    "count": 13,
    "ratio": 1.0,
    "tiny": 1e-5,
    "huge": -3.5e+300,
    "name": "left camera: no. 1",
    "no": "no",  # would be a YAML 1.1 boolean for PyYAML; OpenCV has strings
    "K": np.array([[535.9, 0.0, 342.3], [0.0, 535.9, 235.6], [0.0, 0.0, 1.0]]),
    "dist": np.array([[-0.266, -0.0386, 0.00178, -0.00028, 0.238]]),
    "errors": np.arange(7, dtype=np.float32).reshape(7, 1) / 3,
    "ids": np.array([[1, -2, 300000]], dtype=np.int32),
    "mask": np.array([[0, 255], [7, 9]], dtype=np.uint8),
    "images": ["left01.jpg", "left02.jpg"],
}


@pytest.mark.parametrize("suffix", [".yml", ".xml"])
def test_written_by_posekit_read_by_opencv(tmp_path, suffix):
    path = tmp_path / f"calib{suffix}"
    write_opencv_storage(path, SAMPLE)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    assert fs.getNode("count").isInt() and int(fs.getNode("count").real()) == 13
    assert fs.getNode("ratio").isReal() and fs.getNode("ratio").real() == 1.0
    assert fs.getNode("tiny").real() == 1e-5 and fs.getNode("huge").real() == -3.5e+300
    assert fs.getNode("name").string() == "left camera: no. 1"
    assert fs.getNode("no").string() == "no"
    for key in ("K", "dist", "errors", "ids", "mask"):
        mat = fs.getNode(key).mat()
        assert mat.dtype == SAMPLE[key].dtype, key
        np.testing.assert_array_equal(mat, SAMPLE[key])
    images = fs.getNode("images")
    assert images.isSeq() and [images.at(i).string() for i in range(images.size())] == SAMPLE["images"]
    fs.release()
    # and posekit reads its own file back identically
    back = read_opencv_storage(path)
    for key, value in SAMPLE.items():
        if isinstance(value, np.ndarray):
            assert back[key].dtype == value.dtype
            np.testing.assert_array_equal(back[key], value)
        else:
            assert back[key] == value, key


@pytest.mark.parametrize("suffix", [".yml", ".xml"])
def test_written_by_opencv_read_by_posekit(tmp_path, suffix):
    path = tmp_path / f"cv{suffix}"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("width", 640)
    fs.write("scale", 0.025)
    fs.write("label", "stereo rig")
    fs.write("M1", SAMPLE["K"])
    fs.write("errors", SAMPLE["errors"])
    fs.write("mask", SAMPLE["mask"])
    fs.write("rgb", np.arange(12, dtype=np.float64).reshape(2, 2, 3))  # 3 channels: dt 3d
    fs.startWriteStruct("files", cv2.FILE_NODE_SEQ)
    for name in ("a.png", "b.png"):
        fs.write("", name)
    fs.endWriteStruct()
    fs.startWriteStruct("board", cv2.FILE_NODE_MAP)
    fs.write("rows", 6)
    fs.write("square", 0.025)
    fs.endWriteStruct()
    fs.release()
    data = read_opencv_storage(path)
    assert data["width"] == 640 and data["scale"] == 0.025 and data["label"] == "stereo rig"
    np.testing.assert_array_equal(data["M1"], SAMPLE["K"])
    assert data["errors"].dtype == np.float32
    np.testing.assert_array_equal(data["errors"], SAMPLE["errors"])
    assert data["mask"].dtype == np.uint8
    np.testing.assert_array_equal(data["rgb"], np.arange(12.0).reshape(2, 2, 3))
    assert data["files"] == ["a.png", "b.png"]
    assert data["board"] == {"rows": 6, "square": 0.025}


def test_opencv_sample_image_list_xml(tmp_path):
    # the layout of OpenCV's samples/data/stereo_calib.xml (a list of quoted file names)
    path = tmp_path / "stereo_calib.xml"
    path.write_text('<?xml version="1.0"?>\n<opencv_storage>\n<imagelist>\n"left01.jpg"\n"right01.jpg"\n'
                    '"left02.jpg"\n"right02.jpg"</imagelist>\n</opencv_storage>\n')
    assert detect(path).name == "opencv-xml"
    assert read_opencv_storage(path) == {"imagelist": ["left01.jpg", "right01.jpg", "left02.jpg", "right02.jpg"]}
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    node = fs.getNode("imagelist")
    assert [node.at(i).string() for i in range(node.size())] == read_opencv_storage(path)["imagelist"]
    fs.release()


def test_calibration_round_trip(tmp_path, shared_data):
    cal = read_camera_calibration(shared_data(f"{STEREO}/left_intrinsics.yml"))
    out = tmp_path / "cal.yml"
    write_camera_calibration(out, cal)
    back = read_camera_calibration(out)
    assert back.intrinsics == cal.intrinsics
    np.testing.assert_allclose(back.T_camera_board, cal.T_camera_board, atol=1e-14)
    np.testing.assert_array_equal(back.per_view_errors, cal.per_view_errors.astype(np.float64))
    # OpenCV reads the same camera matrix
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), cal.intrinsics.K)
    fs.release()
    cam = CameraIntrinsics(fx=500, fy=501, cx=320, cy=240, k1=0.1)
    T = np.eye(4)
    T[:3, 3] = [-0.12, 0.001, 0.0]
    stereo = StereoCalibration(cam, cam, T)
    write_stereo_calibration(tmp_path / "stereo.xml", stereo)
    again = read_stereo_calibration(tmp_path / "stereo.xml")
    assert again.left == cam and again.baseline == pytest.approx(np.linalg.norm([-0.12, 0.001]))
    np.testing.assert_array_equal(again.T_right_left, T)
    assert isinstance(CameraCalibration(cam, np.zeros((0, 4, 4))).T_camera_board, np.ndarray)


# ----------------------------------------------------------------------------- bad input


GOOD_MATRIX = """%YAML:1.0
---
good: 1
K: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]
"""
BAD_MATRIX = GOOD_MATRIX.replace("0., 0., 1. ]", "0., 0. ]")


def test_matrix_size_mismatch_names_the_line(tmp_path):
    path = tmp_path / "bad.yml"
    path.write_text(BAD_MATRIX)
    with pytest.raises(FormatError, match="matrix is 3 x 3 = 9 values but data holds 8") as info:
        read_opencv_storage(path)
    assert info.value.line == 4 and "bad.yml:4" in str(info.value)


@pytest.mark.parametrize("text, message, line", [
    (GOOD_MATRIX.replace("dt: d", "dt: q"), "unknown matrix element type", 4),
    (GOOD_MATRIX.replace("   rows: 3\n", ""), "lacks rows", 4),
    (GOOD_MATRIX.replace("0., 0., 1. ]", "0., x, 1. ]"), "must be numbers", 4),
    (GOOD_MATRIX.replace("dt: d", "dt: u").replace("data: [ 1.,", "data: [ 1.5,"), "non-integer", 4),
    (GOOD_MATRIX.replace("dt: d", "dt: u").replace("data: [ 1.,", "data: [ 256.,"), "do not fit", 4),
    ("%YAML:1.0\n---\na: 1\n  b: [1, 2\n", "not valid OpenCV YAML", 4),
    ("%YAML:1.0\n---\n- 1\n- 2\n", "top level must be a mapping", None),
])
def test_malformed_yaml(tmp_path, text, message, line):
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(FormatError, match=message) as info:
        read_opencv_storage(path)
    if line is not None:
        assert info.value.line == line


def test_empty_and_incomplete_files(tmp_path):
    empty = tmp_path / "empty.yml"
    empty.write_text("%YAML:1.0\n")
    with pytest.raises(FormatError, match="no OpenCV storage mapping"):
        read_opencv_storage(empty)
    blank = tmp_path / "blank.yml"
    blank.write_text("")
    with pytest.raises(FormatError, match="file is empty"):
        read_opencv_storage(blank)
    partial = tmp_path / "partial.yml"
    write_opencv_storage(partial, {"image_width": 640})
    with pytest.raises(FormatError, match="lacks 'camera_matrix'"):
        read_camera_calibration(partial)
    xml = tmp_path / "bad.xml"
    xml.write_text('<?xml version="1.0"?>\n<opencv_storage>\n<a>1</b>\n')
    with pytest.raises(FormatError, match="not valid XML") as info:
        read_opencv_storage(xml)
    assert info.value.line == 3


def test_writer_rejects_bad_names_and_leaves_no_file(tmp_path):
    with pytest.raises(ValueError, match="names must be"):
        write_opencv_storage(tmp_path / "x.yml", {"bad name": 1})
    with pytest.raises(TypeError, match="cannot hold dtype"):
        write_opencv_storage(tmp_path / "y.yml", {"ok": 1, "c": np.zeros(3, dtype=np.complex128)})
    assert list(tmp_path.iterdir()) == []


_SPECIAL = [0.0, -0.0, 5e-324, 1e-300, 1.7976931348623157e308, -2.5e-17, np.inf, -np.inf, np.nan, 1.0, 123456789.0]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(1, 6), st.integers(1, 6))
def test_float_matrices_round_trip_exactly_both_ways(tmp_path_factory, seed, rows, cols):
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(rows, cols)) * 10.0 ** rng.integers(-30, 30, size=(rows, cols))
    mask = rng.random((rows, cols)) < 0.3
    values[mask] = rng.choice(_SPECIAL, size=int(mask.sum()))
    with np.errstate(over="ignore"):
        single = values.astype(np.float32)  # large values become +-inf: still a valid matrix
    path = tmp_path_factory.mktemp("prop") / "m.yml"
    write_opencv_storage(path, {"m": values, "f": single})
    back = read_opencv_storage(path)
    np.testing.assert_array_equal(back["m"], values)
    np.testing.assert_array_equal(back["f"], single)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("m").mat(), values)
    np.testing.assert_array_equal(fs.getNode("f").mat(), single)
    fs.release()


def test_fast_numeric_pass_keeps_lines_and_yaml_meaning(tmp_path):
    text = ('%YAML:1.0\n---\nM: !!opencv-matrix\n   rows: 2\n   cols: 3\n   dt: d\n   data: [ 1., 2.,\n'
            '       3., .Inf,\n       -.Inf, .NaN ]\nlabel: "a: [1, 2]"\nints: [ 1, -2, 3 ]\n'
            'mixed: [ 1, x ]\nempty: []\nbad: [ 1., 2.\n')
    path = tmp_path / "f.yml"
    path.write_text(text)
    with pytest.raises(FormatError, match="not valid OpenCV YAML") as info:
        read_opencv_storage(path)
    assert info.value.line in (14, 15)  # the unclosed sequence starts on line 14
    path.write_text(text.replace("bad: [ 1., 2.\n", ""))
    data = read_opencv_storage(path)
    np.testing.assert_array_equal(data["M"], [[1, 2, 3], [np.inf, -np.inf, np.nan]])
    assert data["label"] == "a: [1, 2]"
    assert data["ints"] == [1, -2, 3] and all(isinstance(v, int) for v in data["ints"])
    assert data["mixed"] == [1, "x"] and data["empty"] == []
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("M").mat(), data["M"])
    fs.release()
