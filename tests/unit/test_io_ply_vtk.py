"""PLY and legacy VTK: real meshes and clouds, round trips in every encoding, malformed input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from posekit.errors import FormatError
from posekit.io.ply import read_ply, read_ply_cloud, read_ply_mesh, write_ply
from posekit.io.registry import detect
from posekit.io.vtk import read_vtk, read_vtk_cloud, write_vtk
from posekit.types.cloud import PointCloud, TriangleMesh, Viewpoint

PLY_ENCODINGS = ["ascii", "binary_little_endian", "binary_big_endian"]


# ------------------------------------------------------------------------------- real data
def test_stanford_bunny_mesh_counts_and_bounds(shared_data):
    mesh = read_ply_mesh(shared_data("clouds/stanford_bunny/reconstruction/bun_zipper.ply"))
    # SOURCES.md: 35,947 vertices, 69,451 faces, metres
    assert mesh.num_vertices == 35947 and mesh.num_faces == 69451
    assert sorted(mesh.vertex_fields) == ["confidence", "intensity"]
    lo, hi = mesh.bounds()
    assert np.all(hi - lo < 0.2) and np.all(hi - lo > 0.1)  # a ~15 cm bunny
    # independent reader: trimesh (a core dependency) loads the same file
    import trimesh

    reference = trimesh.load(shared_data("clouds/stanford_bunny/reconstruction/bun_zipper.ply"), process=False)
    np.testing.assert_array_equal(mesh.vertices, np.asarray(reference.vertices, dtype=np.float32))
    np.testing.assert_array_equal(mesh.faces, reference.faces)


def test_small_gicp_lidar_scan(shared_data):
    cloud = read_ply_cloud(shared_data("lidar3d/pair_small_gicp/source.ply"))
    assert len(cloud) == 69792 and cloud.intensities is not None  # CloudCompare's scalar_intensity
    target = read_ply_cloud(shared_data("lidar3d/pair_small_gicp/target.ply"))
    assert len(target) == 69088
    ranges = np.linalg.norm(cloud.xyz, axis=1)
    assert 20 < ranges.max() < 100  # outdoor scan, ~50 m range


def test_lmo_mesh_with_normals_and_colours(shared_data):
    mesh = read_ply_mesh(shared_data("objects/lmo/models/obj_000001.ply"), units="mm")
    assert mesh.num_vertices == 5841 and mesh.num_faces == 11678 and mesh.units == "mm"
    assert mesh.vertex_colors.shape == (5841, 4) and mesh.vertex_colors.dtype == np.uint8
    np.testing.assert_allclose(np.linalg.norm(mesh.vertex_normals, axis=1), 1.0, atol=1e-3)


def test_ascii_ply_with_float32_type_names(shared_data):
    mesh = read_ply_mesh(shared_data("images/opencv_real_time_pose_box/box.ply"))
    assert mesh.num_vertices == 8 and mesh.num_faces == 12
    lo, hi = mesh.bounds()
    # SOURCES.md: an 18.9 x 25.8 x 7.5 cm cuboid (axis order as in the file)
    np.testing.assert_allclose(sorted(hi - lo), sorted([18.9, 25.8, 7.5]), atol=0.05)


def test_tum_rabbit_vtk(shared_data):
    path = shared_data("clouds/pcl_test/tum_rabbit.vtk")
    mesh = read_vtk(path)
    assert mesh.num_vertices == 10429
    assert mesh.num_faces == 20715  # POLYGONS 20715 82860: all triangles
    assert mesh.lines.shape == (31143, 2)  # LINES 31143 93429: 2-point polylines
    np.testing.assert_allclose(np.linalg.norm(mesh.vertex_normals, axis=1), 1.0, atol=1e-4)
    np.testing.assert_allclose(mesh.vertices[0], [14.1896, 80.1066, 104.018])
    assert len(read_vtk_cloud(path)) == 10429
    assert detect(path).name == "vtk"


# ------------------------------------------------------------------------------- round trips
def _cloud(rng: np.random.Generator) -> PointCloud:
    xyz = rng.normal(size=(12, 3)).astype(np.float32).astype(np.float64)
    xyz[3] = np.nan
    return PointCloud(xyz=xyz, normals=rng.normal(size=(12, 3)).astype(np.float32),
                      colors=rng.integers(0, 256, (12, 3), dtype=np.uint8), labels=rng.integers(0, 9, 12),
                      intensities=rng.random(12).astype(np.float32),
                      fields={"ring": rng.integers(0, 32, 12).astype(np.uint16), "t": rng.random(12)},
                      width=4, height=3, viewpoint=Viewpoint(origin=[1, 2, 3], quat_wxyz=[0, 1, 0, 0]))


def _mesh(rng: np.random.Generator, units: str = "mm") -> TriangleMesh:
    vertices = rng.normal(size=(10, 3)).astype(np.float32).astype(np.float64)
    faces = rng.integers(0, 10, (15, 3))
    return TriangleMesh(vertices=vertices, faces=faces, vertex_normals=rng.normal(size=(10, 3)).astype(np.float32),
                        vertex_colors=rng.integers(0, 256, (10, 4), dtype=np.uint8),
                        vertex_fields={"quality": rng.random(10).astype(np.float32)},
                        lines=rng.integers(0, 10, (4, 2)), units=units)


@pytest.mark.parametrize("encoding", PLY_ENCODINGS)
def test_ply_cloud_and_mesh_round_trip(tmp_path, rng, encoding):
    cloud = _cloud(rng)
    write_ply(cloud, tmp_path / "c.ply", encoding=encoding)
    back = read_ply_cloud(tmp_path / "c.ply")
    assert back.allclose(cloud)  # organized grid and viewpoint restored from the header comments
    mesh = _mesh(rng)
    write_ply(mesh, tmp_path / "m.ply", encoding=encoding)
    back_mesh = read_ply_mesh(tmp_path / "m.ply")
    assert back_mesh.allclose(mesh) and back_mesh.units == "mm"
    assert read_ply(tmp_path / "m.ply").encoding == encoding


@pytest.mark.parametrize("encoding", ["ascii", "binary"])
def test_vtk_cloud_and_mesh_round_trip(tmp_path, rng, encoding):
    cloud = _cloud(rng)
    write_vtk(cloud, tmp_path / "c.vtk", encoding=encoding)
    assert read_vtk_cloud(tmp_path / "c.vtk").allclose(cloud, atol=1e-6)
    mesh = _mesh(rng, units="m")
    write_vtk(mesh, tmp_path / "m.vtk", encoding=encoding, precision="float64")
    back = read_vtk(tmp_path / "m.vtk")
    assert back.allclose(mesh, atol=1e-6)


def test_real_meshes_survive_ply_and_vtk(tmp_path, shared_data):
    bunny = read_ply_mesh(shared_data("clouds/stanford_bunny/reconstruction/bun_zipper_res2.ply"))
    for encoding in PLY_ENCODINGS:
        write_ply(bunny, tmp_path / f"b_{encoding}.ply", encoding=encoding)
        assert read_ply_mesh(tmp_path / f"b_{encoding}.ply").allclose(bunny)
    rabbit = read_vtk(shared_data("clouds/pcl_test/tum_rabbit.vtk"))
    for encoding in ("ascii", "binary"):
        write_vtk(rabbit, tmp_path / f"r_{encoding}.vtk", encoding=encoding, precision="float64")
        assert read_vtk(tmp_path / f"r_{encoding}.vtk").allclose(rabbit, atol=1e-9)


def test_polygons_are_split_into_triangle_fans(tmp_path):
    text = ("ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
            "0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 2 0\n4 0 1 2 3\n3 1 4 2\n")
    (tmp_path / "q.ply").write_text(text)
    mesh = read_ply_mesh(tmp_path / "q.ply")
    np.testing.assert_array_equal(mesh.faces, [[1, 4, 2], [0, 1, 2], [0, 2, 3]])
    vtk = ("# vtk DataFile Version 3.0\nq\nASCII\nDATASET POLYDATA\nPOINTS 5 float\n"
           "0 0 0 1 0 0 1 1 0 0 1 0 2 2 0\nPOLYGONS 2 9\n4 0 1 2 3\n3 1 4 2\nTRIANGLE_STRIPS 1 5\n4 0 1 2 3\n")
    (tmp_path / "q.vtk").write_text(vtk)
    faces = read_vtk(tmp_path / "q.vtk").faces
    np.testing.assert_array_equal(faces, [[0, 1, 2], [0, 2, 3], [1, 4, 2], [0, 1, 2], [2, 1, 3]])


# ------------------------------------------------------------------------------- bad input
_PLY = ("ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
        "end_header\n")


def _file(tmp_path: Path, data: str | bytes, name: str = "bad.ply") -> Path:
    path = tmp_path / name
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def test_ply_vertex_count_larger_than_the_data(tmp_path):
    path = _file(tmp_path, _PLY.format(fmt="ascii", n=3) + "0 0 0\n1 1 1\n")
    with pytest.raises(FormatError, match=r"bad\.ply:10: file ends after 2 of 3 'vertex' lines "
                                          r"\(declared 'element vertex 3'\)"):
        read_ply_cloud(path)


def test_ply_vertex_count_smaller_than_the_data(tmp_path):
    path = _file(tmp_path, _PLY.format(fmt="ascii", n=1) + "0 0 0\n1 1 1\n")
    with pytest.raises(FormatError, match=r"bad\.ply:9: data continue after the last element"):
        read_ply_cloud(path)
    header = _PLY.format(fmt="binary_little_endian", n=2).encode()
    path = _file(tmp_path, header + np.zeros(9, dtype="<f4").tobytes(), "bin.ply")
    with pytest.raises(FormatError, match="12 bytes follow the last element") as info:
        read_ply_cloud(path)
    assert info.value.offset == len(header) + 24


def test_ply_truncated_binary_names_the_offset(tmp_path):
    header = _PLY.format(fmt="binary_big_endian", n=4).encode()
    path = _file(tmp_path, header + np.zeros(10, dtype=">f4").tobytes())
    with pytest.raises(FormatError, match=rf"truncated in element 'vertex': 4 x 12 bytes needed from byte "
                                          rf"{len(header)}, file ends at byte {len(header) + 40}"):
        read_ply_cloud(path)


@pytest.mark.parametrize("data, message", [
    ("", r"bad\.ply:1: file is empty"),
    ("plx\n", r"bad\.ply:1: expected 'ply' on the first line"),
    ("ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n", r":4: unknown property type 'quad'"),
    ("ply\nformat ascii 2.0\n", r"header has no 'end_header'"),
    (_PLY.format(fmt="ascii", n=2) + "0 0 0\n1 x 1\n", r":9: expected a number, got 'x'"),
    (_PLY.format(fmt="ascii", n=2) + "0 0 0\n1 1\n", r":9: expected 3 values for 'vertex' \(x y z\), got 2"),
])
def test_ply_malformed_headers_and_values(tmp_path, data, message):
    with pytest.raises(FormatError, match=message):
        read_ply_cloud(_file(tmp_path, data))


def test_ply_face_index_out_of_range(tmp_path):
    text = _PLY.format(fmt="ascii", n=3).replace("end_header", "element face 1\nproperty list uchar int "
                                                               "vertex_indices\nend_header")
    path = _file(tmp_path, text + "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
    with pytest.raises(FormatError, match=r"face indices range over \[0, 7\] but there are only 3 vertices"):
        read_ply_mesh(path)


def test_vtk_bad_input(tmp_path):
    head = "# vtk DataFile Version 3.0\nt\n{mode}\nDATASET POLYDATA\n"
    with pytest.raises(FormatError, match=r"bad\.vtk:1: file is empty"):
        read_vtk(_file(tmp_path, "", "bad.vtk"))
    with pytest.raises(FormatError, match=r"bad\.vtk:7: expected a number in POINTS, got 'oops'"):
        read_vtk(_file(tmp_path, head.format(mode="ASCII") + "POINTS 2 float\n0 0 0\n1 oops 1\n", "bad.vtk"))
    with pytest.raises(FormatError, match=r"file ends inside POINTS: expected 6 values, 4 left"):
        read_vtk(_file(tmp_path, head.format(mode="ASCII") + "POINTS 2 float\n0 0 0 1\n", "bad.vtk"))
    binary = (head.format(mode="BINARY") + "POINTS 2 float\n").encode()
    with pytest.raises(FormatError, match=rf"binary POINTS are truncated: 6 values of 24 bytes from byte "
                                          rf"{len(binary)}") as info:
        read_vtk(_file(tmp_path, binary + np.zeros(5, dtype=">f4").tobytes(), "bad.vtk"))
    assert info.value.offset == len(binary) + 20
    with pytest.raises(FormatError, match=r"only 'DATASET POLYDATA'"):
        read_vtk(_file(tmp_path, head.format(mode="ASCII").replace("POLYDATA", "STRUCTURED_GRID"), "bad.vtk"))
    with pytest.raises(FormatError, match=r"cell point indices range over \[0, 5\] but there are only 2 POINTS"):
        read_vtk(_file(tmp_path, head.format(mode="ASCII") + "POINTS 2 float\n0 0 0 1 1 1\nPOLYGONS 1 4\n3 0 1 5\n",
                       "bad.vtk"))


def test_failed_write_leaves_no_file(tmp_path, rng):
    cloud = PointCloud(xyz=rng.normal(size=(4, 3)), fields={"bad name": np.zeros(4)})
    with pytest.raises(ValueError):
        write_vtk(cloud, tmp_path / "x.vtk")
    dup = PointCloud(xyz=rng.normal(size=(4, 3)), intensities=np.zeros(4), fields={"intensity": np.zeros(4)})
    with pytest.raises(ValueError, match="duplicate"):
        write_ply(dup, tmp_path / "x.ply")
    assert list(tmp_path.iterdir()) == []


def test_cli_info_and_convert_mesh_through_vtk(tmp_path, shared_data, capsys):
    from posekit.cli.main import main

    src = shared_data("clouds/stanford_bunny/reconstruction/bun_zipper.ply")
    assert main(["info", str(src), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"vertices": 35947' in out and '"faces": 69451' in out
    vtk = tmp_path / "bunny.vtk"
    back = tmp_path / "bunny.ply"
    assert main(["convert", str(src), str(vtk)]) == 0  # a mesh stays a mesh
    assert main(["convert", str(vtk), str(back)]) == 0
    assert read_ply_mesh(back).allclose(read_ply_mesh(src))
    assert main(["info", str(shared_data("clouds/pcl_test/tum_rabbit.vtk")), "--json"]) == 0
    assert '"line segments": 31143' in capsys.readouterr().out


def test_vtk_point_data_vectors_texture_coordinates_and_scalars(tmp_path):
    text = ("# vtk DataFile Version 3.0\nt\nASCII\nDATASET POLYDATA\nPOINTS 2 float\n0 0 0 1 1 1\n"
            "POINT_DATA 2\nVECTORS vel float\n1 2 3 4 5 6\nTEXTURE_COORDINATES uv 2 float\n0.5 0.5 1 0\n"
            "SCALARS s int 1\nLOOKUP_TABLE default\n7 8\nFIELD FieldData 1\nt 1 2 double\n0.25 0.75\n")
    (tmp_path / "p.vtk").write_text(text)
    mesh = read_vtk(tmp_path / "p.vtk")
    np.testing.assert_array_equal(mesh.vertex_fields["vel"], [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(mesh.vertex_fields["uv"], [[0.5, 0.5], [1, 0]])
    np.testing.assert_array_equal(mesh.vertex_fields["s"], [7, 8])
    np.testing.assert_array_equal(mesh.vertex_fields["t"], [0.25, 0.75])
    # written back (SCALARS with 2-3 components) and read again
    write_vtk(mesh, tmp_path / "q.vtk", encoding="binary", precision="float64")
    assert read_vtk(tmp_path / "q.vtk").allclose(mesh)
