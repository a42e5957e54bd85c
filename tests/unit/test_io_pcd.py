"""PCD reading/writing on PCL's real clouds, round trips, LZF codec and malformed input."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from posekit.errors import FormatError
from posekit.io import lzf as lzf_module
from posekit.io._lzf_deflate import decompress_via_deflate
from posekit.io.lzf import lzf_compress_python, lzf_decompress, lzf_decompress_python
from posekit.io.pcd import read_pcd, read_pcd_fields, read_pcd_header, write_pcd
from posekit.types.cloud import PointCloud, Viewpoint

SCENE = "clouds/pcl_test/milk_cartoon_all_small_clorox.pcd"
ENCODINGS = ["ascii", "binary", "binary_compressed"]


# ------------------------------------------------------------------------------- real data
def test_milk_scene_is_organized_640x480_with_241407_finite_points(shared_data):
    # counts from ../shared/data/SOURCES.md (PCL's own test expectations)
    cloud = read_pcd(shared_data(SCENE))
    assert (cloud.width, cloud.height) == (640, 480) and cloud.is_organized
    assert len(cloud) == 307200 and cloud.num_finite == 241407
    assert cloud.colors.shape == (307200, 4) and cloud.colors.dtype == np.uint8
    assert cloud.viewpoint.is_identity
    # a NaN pixel keeps its place: the grid is intact
    grid = cloud.grid()
    assert grid.shape == (480, 640, 3) and np.isnan(grid).any()


def test_milk_model_is_an_exact_subset_of_the_scene(shared_data):
    milk = read_pcd(shared_data("clouds/pcl_test/milk.pcd"))
    assert len(milk) == 13704 and not milk.is_organized and milk.num_finite == 13704
    scene = read_pcd(shared_data(SCENE)).finite()
    scene_keys = set(map(bytes, scene.xyz.astype(np.float32)))
    found = sum(bytes(p) in scene_keys for p in milk.xyz.astype(np.float32))
    assert found == 13704  # SOURCES.md: ground-truth pose of milk in the scene is the identity


def test_table_scene_mug_has_209280_finite_points_and_a_rotated_viewpoint(shared_data):
    cloud = read_pcd(shared_data("clouds/pcl_test/table_scene_mug_stereo_textured.pcd"))
    assert (cloud.width, cloud.height) == (640, 480) and cloud.num_finite == 209280
    # header: VIEWPOINT 0 0 0 0 1 0 0  -> 180 deg about x, stored as (w, x, y, z)
    np.testing.assert_array_equal(cloud.viewpoint.quat_wxyz, [0, 1, 0, 0])


def test_mosd_scene_reads_its_label_field(shared_data):
    cloud = read_pcd(shared_data("clouds/mosd/test/test0.pcd"))
    assert (cloud.width, cloud.height) == (640, 480)
    assert cloud.labels is not None and cloud.labels.dtype == np.int64
    finite = cloud.finite_mask()
    # README_mOSD: label 0 = NaN point, 1-9 table, 20-29 object 1, 30-39 object 2, ...
    assert np.all(cloud.labels[~finite] == 0)
    object_labels = np.unique(cloud.labels[finite])
    assert np.any((object_labels >= 1) & (object_labels <= 9))
    assert np.any(object_labels >= 20)


def test_ascii_cloud_with_normals_and_curvature(shared_data):
    cloud = read_pcd(shared_data("clouds/pcl_test/bun0.pcd"))
    assert len(cloud) == 397 and cloud.normals is not None
    # first data line of bun0.pcd
    np.testing.assert_allclose(cloud.xyz[0], [0.0054215998, 0.11349, 0.040748999], rtol=1e-7)
    np.testing.assert_allclose(cloud.normals[0], [-0.16884723, -0.45159745, -0.87609947], rtol=1e-7)
    np.testing.assert_allclose(cloud.fields["curvature"][0], 0.0030943851, rtol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(cloud.normals, axis=1), 1.0, atol=1e-5)


def test_binary_cloud_with_packed_rgb_and_padding_fields(shared_data):
    cloud = read_pcd(shared_data("clouds/pcl_test/colored_cloud.pcd"))
    assert read_pcd_header(shared_data("clouds/pcl_test/colored_cloud.pcd")).data == "binary"
    assert len(cloud) == 1000 and cloud.colors.shape == (1000, 3)
    assert cloud.colors.std() > 0
    template = read_pcd(shared_data("clouds/pcl_tutorials/template_alignment/object_template_0.pcd"))
    assert len(template) == 1397 and list(template.fields) == []  # '_' padding (U1 x 4) skipped


def test_rgba_only_pcd_is_refused_as_cloud_but_fields_are_readable(shared_data):
    path = shared_data("clouds/pcl_test/stereo_left.pcd")
    with pytest.raises(FormatError, match="no x y z"):
        read_pcd(path)
    header, columns = read_pcd_fields(path)
    assert header.field_names == ["rgba"] and columns[0].shape == (307200, 1)


# ------------------------------------------------------------------------------- round trips
def _full_cloud(rng: np.random.Generator, organized: bool = True) -> PointCloud:
    w, h = (5, 4) if organized else (20, 1)
    xyz = rng.normal(size=(20, 3)).astype(np.float32).astype(np.float64)
    xyz[[0, 7]] = np.nan
    return PointCloud(
        xyz=xyz, normals=rng.normal(size=(20, 3)).astype(np.float32),
        colors=rng.integers(0, 256, (20, 4), dtype=np.uint8), labels=rng.integers(0, 40, 20),
        intensities=rng.random(20).astype(np.float32),
        fields={"curvature": rng.random(20).astype(np.float32), "ring": rng.integers(0, 64, 20).astype(np.uint16),
                "hist": rng.normal(size=(20, 3)), "t_ns": rng.integers(-2**62, 2**62, 20)},
        width=w, height=h, viewpoint=Viewpoint(origin=[0.5, -1.0, 2.0], quat_wxyz=[0.5, 0.5, 0.5, 0.5]))


@pytest.mark.parametrize("encoding", ENCODINGS)
@pytest.mark.parametrize("organized", [True, False])
def test_round_trip_every_encoding(tmp_path, rng, encoding, organized):
    cloud = _full_cloud(rng, organized)
    path = tmp_path / f"c_{encoding}.pcd"
    write_pcd(cloud, path, encoding=encoding)
    back = read_pcd(path)
    assert back.allclose(cloud)  # exact: float32 data, 64-bit ints parsed exactly even in ascii
    assert back.fields["ring"].dtype == np.uint16 and back.fields["t_ns"].dtype == np.int64
    assert back.fields["hist"].shape == (20, 3)


def test_round_trip_float64_precision_and_real_scene(tmp_path, rng, shared_data):
    cloud = PointCloud(xyz=rng.normal(size=(50, 3)))
    write_pcd(cloud, tmp_path / "d.pcd", encoding="ascii", precision="float64")
    assert read_pcd(tmp_path / "d.pcd").allclose(cloud)
    scene = read_pcd(shared_data(SCENE))
    for encoding in ENCODINGS:
        write_pcd(scene, tmp_path / f"s_{encoding}.pcd", encoding=encoding)
        assert read_pcd(tmp_path / f"s_{encoding}.pcd").allclose(scene), encoding


_DTYPES = ["i1", "u1", "i2", "u2", "i4", "u4", "i8", "u8", "f4", "f8"]


@st.composite
def _random_clouds(draw):
    n = draw(st.integers(0, 12))
    seed = draw(st.integers(0, 2**32 - 1))
    gen = np.random.default_rng(seed)
    specs = draw(st.lists(st.tuples(st.sampled_from(_DTYPES), st.integers(1, 3)), min_size=0, max_size=5))
    fields = {}
    for k, (code, count) in enumerate(specs):
        dtype = np.dtype(code)
        shape = (n,) if count == 1 else (n, count)
        if dtype.kind == "f":
            values = gen.normal(size=shape).astype(dtype)
            if values.size and draw(st.booleans()):
                values.flat[0] = np.nan
        else:
            info = np.iinfo(dtype)
            values = gen.integers(info.min, info.max, size=shape, dtype=dtype, endpoint=True)
        fields[f"f{k}_{code}"] = values
    xyz = gen.normal(size=(n, 3)).astype(np.float32).astype(np.float64)
    organized = n >= 4 and n % 2 == 0 and draw(st.booleans())
    return PointCloud(xyz=xyz, fields=fields, width=n // 2 if organized else n, height=2 if organized else 1)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cloud=_random_clouds(), encoding=st.sampled_from(ENCODINGS))
def test_round_trip_random_field_sets(tmp_path, cloud, encoding):
    path = tmp_path / "h.pcd"
    write_pcd(cloud, path, encoding=encoding)
    back = read_pcd(path)
    assert back.allclose(cloud)
    for name, values in cloud.fields.items():
        assert back.fields[name].dtype == values.dtype
        np.testing.assert_array_equal(back.fields[name], values)  # exact for every type, NaN included


# ------------------------------------------------------------------------------- LZF codec
def _scene_block(path: Path) -> tuple[bytes, int]:
    blob = path.read_bytes()
    start = read_pcd_header(path).data_offset
    compressed, uncompressed = struct.unpack_from("<II", blob, start)
    return blob[start + 8:start + 8 + compressed], uncompressed


def test_lzf_decoders_agree_on_the_real_scene(shared_data):
    data, size = _scene_block(shared_data(SCENE))
    pure = lzf_decompress_python(data, size)
    assert len(pure) == size == 640 * 480 * 16
    assert decompress_via_deflate(data, size) == pure  # numpy + zlib path
    # the points decode to the known finite count through every decoder
    for mode in ("python", "numpy", "auto"):
        previous = lzf_module.set_decoder(mode)
        try:
            assert read_pcd(shared_data(SCENE)).num_finite == 241407, mode
        finally:
            lzf_module.set_decoder(previous)


def test_lzf_pure_codecs_agree_with_the_c_binding(shared_data):
    if lzf_module.accelerated_backend() is None:
        pytest.skip("python-lzf (optional accelerator) not installed: nothing to compare against")
    data, size = _scene_block(shared_data(SCENE))
    pure = lzf_decompress_python(data, size)
    assert lzf_decompress(data, size) == pure
    # each codec reads the other's output
    assert lzf_decompress_python(lzf_module.lzf_compress(pure), size) == pure
    assert lzf_decompress(lzf_compress_python(pure[:400_000]), 400_000) == pure[:400_000]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.binary(min_size=1, max_size=300), st.integers(1, 200)), min_size=1, max_size=12))
def test_vectorised_decoder_matches_the_reference(chunks):
    data = b"".join(chunk * reps for chunk, reps in chunks)
    packed = lzf_compress_python(data)
    assert decompress_via_deflate(packed, len(data)) == data
    # a lie about the size or a cut stream is refused (None), never decoded wrongly
    assert decompress_via_deflate(packed, len(data) + 1) is None
    assert decompress_via_deflate(packed[:-1], len(data)) is None or len(data) == 0


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.binary(min_size=1, max_size=40), st.integers(1, 30)), max_size=20))
def test_lzf_round_trip_on_repetitive_bytes(chunks):
    data = b"".join(chunk * reps for chunk, reps in chunks)
    packed = lzf_compress_python(data)
    assert lzf_decompress_python(packed, len(data)) == data
    assert lzf_decompress(packed, len(data)) == data
    if len(data) > 200 and len(chunks) == 1 and chunks[0][1] > 10:
        assert len(packed) < len(data)  # repetition is actually compressed


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.binary(min_size=1, max_size=40), st.integers(1, 30)), max_size=20))
def test_compiled_lzf_compressor_round_trips_and_matches_its_python_source(chunks):
    data = b"".join(chunk * reps for chunk, reps in chunks)
    packed = lzf_module.lzf_compress(data)  # the numba kernel (python-lzf absent)
    assert lzf_decompress_python(packed, len(data)) == data
    if data:  # the kernel run as plain Python writes the same stream
        src = np.frombuffer(data, dtype=np.uint8)
        out = np.empty(len(src) + len(src) // 32 + 16, dtype=np.uint8)
        used = lzf_module.hash_compress_kernel(src, out, np.full(1 << 16, -1, dtype=np.int64))
        assert out[:used].tobytes() == packed or lzf_module.accelerated_backend() is not None


def test_compressors_agree_on_ratio_and_segments_join_into_one_stream():
    rng = np.random.default_rng(4)
    data = (np.round(rng.normal(size=150_000), 2).astype(np.float32).tobytes() + bytes(60_000)) * 2
    reference = lzf_compress_python(data)  # 1.3 MB: two segments (1 MiB and the rest) joined
    fast = lzf_module.lzf_compress(data)
    assert lzf_decompress(reference, len(data)) == data and lzf_decompress(fast, len(data)) == data
    assert abs(len(fast) - len(reference)) < 0.05 * len(reference)


def test_lzf_compresses_long_runs_and_references_far_back():
    rng = np.random.default_rng(1)
    block = rng.integers(0, 256, 5000, dtype=np.uint8).tobytes()
    data = block + bytes(3000) + block  # second copy is 8000 bytes back: inside the 8 KiB window
    packed = lzf_compress_python(data)
    assert len(packed) < 5500 + 400
    assert lzf_decompress_python(packed, len(data)) == data


def test_corrupt_lzf_back_reference_names_its_offset():
    # literal run of 2 bytes, then a back-reference 100 bytes back: before the start of the output
    stream = bytes([1, 65, 66, (1 << 5) | 0, 99])
    with pytest.raises(FormatError, match=r"distance 100 reaches before the start.*only 2 bytes") as info:
        lzf_decompress_python(stream, 10, path="x.pcd", base_offset=1000)
    assert info.value.offset == 1003 and "x.pcd (byte 1003)" in str(info.value)
    for mode in ("auto", "numpy", "python"):  # every decoder path reports the reference's error
        previous = lzf_module.set_decoder(mode)
        try:
            with pytest.raises(FormatError, match="reaches before the start"):
                lzf_decompress(stream + bytes(70000), 80000, path="x.pcd")
        finally:
            lzf_module.set_decoder(previous)


def test_truncated_lzf_literal_and_size_mismatch():
    with pytest.raises(FormatError, match="literal run of 5 bytes.*runs past the end") as info:
        lzf_decompress_python(bytes([4, 1, 2]), 5, base_offset=10)
    assert info.value.offset == 10
    with pytest.raises(FormatError, match="expand to 3 bytes, but the header declares 9"):
        lzf_decompress_python(bytes([2, 1, 2, 3]), 9)
    with pytest.raises(FormatError, match="beyond the declared uncompressed size 2"):
        lzf_decompress_python(bytes([2, 1, 2, 3]), 2)


# ------------------------------------------------------------------------------- bad input
_HEADER = ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {w}\nHEIGHT {h}\n"
           "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n")


def _write(tmp_path: Path, text: str | bytes, name: str = "bad.pcd") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def test_unknown_field_type(tmp_path):
    path = _write(tmp_path, _HEADER.replace("TYPE F F F", "TYPE F F Q").format(w=1, h=1, n=1, data="ascii") + "1 2 3\n")
    with pytest.raises(FormatError, match=r"bad\.pcd:4: field 'z' has unknown TYPE 'Q' \(expected F, I or U\)"):
        read_pcd(path)


def test_points_disagreeing_with_width_times_height(tmp_path):
    path = _write(tmp_path, _HEADER.format(w=3, h=2, n=5, data="ascii"))
    with pytest.raises(FormatError, match=r":9: POINTS 5 disagrees with WIDTH x HEIGHT = 3 x 2 = 6"):
        read_pcd(path)


@pytest.mark.parametrize("old, new, key, line", [
    ("SIZE 4 4 4", "SIZE 4 4", "SIZE has 2 entries but FIELDS names 3", 3),
    ("TYPE F F F", "TYPE F F F F", "TYPE has 4 entries but FIELDS names 3", 4),
    ("COUNT 1 1 1", "COUNT 1", "COUNT has 1 entries but FIELDS names 3", 5),
    ("SIZE 4 4 4", "SIZE 4 4 3", "field 'z': TYPE F cannot have SIZE 3", 3),
])
def test_size_type_count_mismatch(tmp_path, old, new, key, line):
    path = _write(tmp_path, _HEADER.replace(old, new).format(w=1, h=1, n=1, data="ascii") + "1 2 3\n")
    with pytest.raises(FormatError, match=rf"bad\.pcd:{line}: {key}"):
        read_pcd(path)


def test_truncated_binary_data_names_the_byte_offset(tmp_path):
    header = _HEADER.format(w=4, h=1, n=4, data="binary").encode()
    path = _write(tmp_path, header + np.zeros(4 * 3 - 1, dtype=np.float32).tobytes())
    with pytest.raises(FormatError, match=rf"truncated: 4 points x 12 bytes = 48 bytes expected from byte "
                                          rf"{len(header)}, but the file ends at byte {len(header) + 44}") as info:
        read_pcd(path)
    assert info.value.offset == len(header) + 44


def _compressed_file(tmp_path: Path, n: int = 64) -> tuple[Path, bytes, int]:
    cloud = PointCloud(xyz=np.tile(np.arange(3, dtype=np.float64), (n, 1)))
    path = tmp_path / "good.pcd"
    write_pcd(cloud, path, encoding="binary_compressed")
    blob = path.read_bytes()
    return path, blob, read_pcd_header(path).data_offset


def test_binary_compressed_block_whose_uncompressed_size_lies(tmp_path):
    _, blob, start = _compressed_file(tmp_path)
    bad = bytearray(blob)
    struct.pack_into("<I", bad, start + 4, 999)
    with pytest.raises(FormatError, match=r"declares 999 uncompressed bytes, but 64 points x 12 bytes = 768") as info:
        read_pcd(_write(tmp_path, bytes(bad)))
    assert info.value.offset == start + 4


def test_binary_compressed_block_whose_compressed_size_lies(tmp_path):
    _, blob, start = _compressed_file(tmp_path)
    compressed = struct.unpack_from("<I", blob, start)[0]
    too_big = bytearray(blob)
    struct.pack_into("<I", too_big, start, compressed + 50)
    with pytest.raises(FormatError, match=rf"declares {compressed + 50} compressed bytes.*file ends"):
        read_pcd(_write(tmp_path, bytes(too_big)))
    too_small = bytearray(blob)
    struct.pack_into("<I", too_small, start, compressed - 2)
    with pytest.raises(FormatError, match="LZF") as info:
        read_pcd(_write(tmp_path, bytes(too_small), "small.pcd"))
    assert info.value.offset is not None and info.value.offset >= start + 8


def test_corrupted_back_reference_inside_a_pcd(tmp_path):
    header = _HEADER.format(w=1, h=1, n=1, data="binary_compressed").encode()
    stream = bytes([1, 0, 0, (1 << 5) | 31, 255]) + bytes([6] + [0] * 7)  # reference 8192 back at byte 3
    path = _write(tmp_path, header + struct.pack("<II", len(stream), 12) + stream)
    with pytest.raises(FormatError, match="corrupt LZF back-reference: distance 8192") as info:
        read_pcd(path)
    assert info.value.offset == len(header) + 8 + 3


@pytest.mark.parametrize("body, message, line", [
    ("1 2 3\n4 5\n", "expected 3 values \\(x y z\\), got 2", 12),
    ("1 2 3\n4 five 6\n", "expected a number, got 'five'", 12),
    ("1 2 3\n", "file ends after 1 of 2 points", 12),  # line where point 2 should be
    ("1 2 3\n4 5 6\n7 8 9\n", "more data lines than POINTS 2", 13),
])
def test_malformed_ascii_data(tmp_path, body, message, line):
    path = _write(tmp_path, _HEADER.format(w=2, h=1, n=2, data="ascii") + body)
    with pytest.raises(FormatError, match=rf"bad\.pcd:{line}: {message}"):
        read_pcd(path)


def test_empty_file_and_header_without_data(tmp_path):
    with pytest.raises(FormatError, match=r"empty\.pcd:1: file is empty"):
        read_pcd(_write(tmp_path, b"", "empty.pcd"))
    with pytest.raises(FormatError, match="without a DATA line"):
        read_pcd(_write(tmp_path, "VERSION 0.7\nFIELDS x y z\n"))


def test_writer_leaves_no_partial_file(tmp_path, rng, monkeypatch):
    path = tmp_path / "out.pcd"
    path.write_text("previous content")
    cloud = PointCloud(xyz=rng.normal(size=(10, 3)), fields={"rgb": np.zeros(10)})
    with pytest.raises(ValueError, match="reserved"):
        write_pcd(cloud, path)
    import posekit.io.pcd_write as pcd_module

    def broken(_data):
        raise RuntimeError("disk full")

    monkeypatch.setattr(pcd_module, "lzf_compress", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        write_pcd(PointCloud(xyz=rng.normal(size=(10, 3))), path)
    assert path.read_text() == "previous content"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.pcd"]


# ------------------------------------------------------------------------------- CLI
@pytest.mark.slow
def test_cli_info_and_convert_pcd_ply_and_back(tmp_path, shared_data, capsys):
    from posekit.cli.main import main

    src = shared_data(SCENE)
    assert main(["info", str(src), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"finite points": 241407' in out and '"organized": "640 x 480"' in out
    ply = tmp_path / "scene.ply"
    back = tmp_path / "scene.pcd"
    assert main(["convert", str(src), str(ply)]) == 0
    assert main(["convert", str(ply), str(back)]) == 0
    assert read_pcd(back).allclose(read_pcd(src))
    assert main(["info", str(tmp_path / "missing.pcd")]) == 1


@pytest.mark.parametrize("encoding", ["ascii", "binary"])
def test_packed_float_rgb_is_unpacked_bit_exactly(tmp_path, encoding):
    # PCL's PointXYZRGB stores 0x00RRGGBB in the bits of a float32 ('rgb' TYPE F); small colours are
    # denormal floats, so ascii files must be parsed to the exact bits
    colors = np.array([[255, 0, 0], [1, 2, 3], [0, 0, 0], [12, 200, 77]], dtype=np.uint8)
    packed = (colors[:, 0].astype(np.uint32) << 16) | (colors[:, 1].astype(np.uint32) << 8) | colors[:, 2]
    as_float = packed.view(np.float32)
    xyz = np.arange(12, dtype=np.float32).reshape(4, 3)
    header = ("VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 4\nHEIGHT 1\n"
              f"POINTS 4\nDATA {encoding}\n").encode()
    if encoding == "ascii":
        body = "".join(f"{p[0]:.9g} {p[1]:.9g} {p[2]:.9g} {c:.9g}\n"
                       for p, c in zip(xyz.tolist(), as_float.tolist())).encode()
    else:
        body = np.column_stack([xyz, as_float]).astype(np.float32).tobytes()
    cloud = read_pcd(_write(tmp_path, header + body, "rgb.pcd"))
    np.testing.assert_array_equal(cloud.colors, colors)
    np.testing.assert_array_equal(cloud.xyz, xyz)


def test_office_scene_packed_float_rgb(shared_data):
    cloud = read_pcd(shared_data("clouds/pcl_test/office1.pcd"))  # 'rgb' TYPE F, organized 640x480
    # 254,456 finite points, the points and colours identical to Open3D 0.20's reader
    # (o3d.io.read_point_cloud(path, remove_nan_points=False): same xyz, colours * 255 equal)
    assert cloud.colors.shape == (307200, 3) and cloud.num_finite == 254456
    finite_colors = cloud.colors[cloud.finite_mask()].astype(float)
    assert 20 < finite_colors.mean() < 235 and finite_colors.std() > 10  # a real image, not zeros/garbage
