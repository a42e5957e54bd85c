"""A seeded mutation fuzzer for every posekit reader (the engine of ``tests/unit/test_fuzz_readers.py``).

Seeds are small synthetic files of every format, written by posekit's own writers or spelled out
here (no real data is copied); each mutant is one seed changed the way a hostile or broken input
would be: truncated, bit-flipped, a number replaced by NaN/inf/huge/negative/fractional values, a
header that lies about its sizes, invalid UTF-8, a nesting bomb, a compression bomb, a wrong JSON
type.  Every mutant goes through the format's ``summarize`` (``posekit info``) and every reader
(``posekit convert``).  The outcome must be a valid object or a :class:`~posekit.errors.PosekitError`
whose message names the file; anything else (another exception, a run over the per-mutant
deadline of 10 s CPU or 30 s wall, a :class:`MemoryError` under the address-space limit) is a
finding.

Run it directly for a longer campaign::

    python tests/fuzz_readers_engine.py --seed 7 --examples 2000 --save-findings /tmp/findings

It prints one JSON object: per format the number of mutants and the findings.
"""

from __future__ import annotations

import argparse
import bz2
import gzip
import json
import os
import random
import re
import resource
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

#: Address-space limit of the fuzzing process (bytes): a mutant that needs more is a finding.
MEMORY_LIMIT_BYTES = 2 << 30
#: CPU seconds one mutant may take (detection, info and every reader together) ...
DEADLINE_S = 10.0
#: ... and wall-clock seconds (a blocking read uses no CPU; the issue's bound for a hang).
WALL_DEADLINE_S = 30.0

NUMBER = re.compile(rb"(?<![A-Za-z_])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
HOSTILE_NUMBERS = [b"nan", b"inf", b"-inf", b"1e400", b"-1", b"0", b"1.5", b"-0.5", b"1e308", b"-1e308",
                   b"99999999999999999999999", b"4294967296", b"1099511627776", b"2147483648", b"1e-320",
                   b"NaN", b"0x10", b"1_0"]
WRONG_JSON = [b'"x"', b"null", b"true", b"[]", b"{}", b"[1, 2]", b'{"a": 1}', b"1.5", b"-7", b"1e999"]


# ----------------------------------------------------------------------------------------- seeds

def _text_seeds() -> dict[str, list[tuple[str, bytes]]]:
    ranges = " ".join(f"{1.0 + 0.1 * k:.2f}" for k in range(8))
    carmen = (b"# CARMEN log\nPARAM robot_front_laser_max 81.9 nohost 0.0\n"
              b"ODOM 0.0 0.0 0.0 0.0 0.0 0.0 1.0 host 1.0\n"
              + f"FLASER 8 {ranges} 0.1 0.0 0.0 0.1 0.0 0.0 1.1 host 1.1\n".encode()
              + b"ODOM 0.2 0.0 0.01 0.0 0.0 0.0 1.2 host 1.2\n"
              + f"FLASER 8 {ranges} 0.3 0.0 0.02 0.3 0.0 0.02 1.3 host 1.3\n".encode()
              + f"ROBOTLASER1 0 -1.57 3.14 0.39 81.9 0.01 0 8 {ranges} 0 0.3 0.0 0.02 0.3 0.0 0.02 "
                f"0 0 0 0 0 1.4 host 1.4\n".encode())
    g2o_2d = (b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0.1\nVERTEX_SE2 2 2 0.1 0.2\n"
              b"EDGE_SE2 0 1 1 0 0.1 500 0 0 500 0 5000\nEDGE_SE2 1 2 1 0.1 0.1 500 0 0 500 0 5000\n"
              b"EDGE_SE2 0 2 2 0.1 0.2 500 0 0 500 0 5000\n")
    g2o_3d = (b"VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0.0499792 0.9987503\n"
              b"EDGE_SE3:QUAT 0 1 1 0 0 0 0 0.0499792 0.9987503 100 0 0 0 0 0 100 0 0 0 0 100 0 0 0 "
              b"400 0 0 400 0 400\n")
    isam_2d = (b"ODOMETRY 0 1 1 0 0.1 10 0 0 10 0 30\nEDGE2 1 2 1 0 0.1 10 0 0 10 0 30\n"
               b"EDGE2 0 2 2 0.1 0.2 10 0 0 10 0 30\n")
    isam_3d = (b"EDGE3 0 1 1 0 0 0 0 0.1 " + b" ".join([b"10", b"0", b"0", b"0", b"0", b"0", b"10", b"0",
               b"0", b"0", b"0", b"10", b"0", b"0", b"0", b"20", b"0", b"0", b"20", b"0", b"20"]) + b"\n")
    tum = (b"# t x y z qx qy qz qw\n1.0 0 0 0 0 0 0 1\n1.1 0.1 0 0 0 0 0.0499792 0.9987503\n"
           b"1.2 0.2 0.01 0 0 0 0.0998334 0.9950042\n")
    kitti = (b"1 0 0 0 0 1 0 0 0 0 1 0\n0.99 -0.1 0 0.5 0.1 0.99 0 0 0 0 1 0.1\n"
             b"0.98 -0.2 0 1.0 0.2 0.98 0 0.1 0 0 1 0.2\n")
    relations = b"1.1 1.3 0.2 0.0 0 0 0 0.02\n1.3 1.4 0.05 0.0 0 0 0 0.0\n"
    dpslam = (b"Odometry 0 0 0\n" + b"Laser 181 " + b" ".join([b"2.5"] * 181) + b"\n"
              b"Odometry 0.1 0 0.01\n" + b"Laser 181 " + b" ".join([b"2.4"] * 181) + b"\n")
    mines_line = (b"1000000 0 10 12 " + b" ".join([b"0"] * 21) + b" " + b" ".join([b"1500"] * 682) + b"\n")
    mines = mines_line + mines_line.replace(b"1000000 0 10 12", b"1100000 0 20 25")
    yaml_cv = (b"%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
               b"   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\nimage_width: 640\n"
               b"distortion: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0.1, -0.2, 0, 0, 0 ]\n"
               b"names: [ a, b ]\nnested:\n   k: 1\n")
    xml_cv = (b'<?xml version="1.0"?>\n<opencv_storage>\n<image_width>640</image_width>\n'
              b'<camera_matrix type_id="opencv-matrix">\n  <rows>3</rows>\n  <cols>3</cols>\n  <dt>d</dt>\n'
              b"  <data>500. 0. 320. 0. 500. 240. 0. 0. 1.</data></camera_matrix>\n"
              b"<nested><k>1</k></nested>\n</opencv_storage>\n")
    scene_gt = (b'{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [10, 20, 500], "obj_id": 1}],'
                b' "1": [{"cam_R_m2c": [0, -1, 0, 1, 0, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 700], "obj_id": 5}]}')
    scene_camera = (b'{"0": {"cam_K": [572.4, 0, 325.3, 0, 573.6, 242.0, 0, 0, 1], "depth_scale": 0.1,'
                    b' "cam_R_w2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_w2c": [0, 0, 0]}}')
    models_info = (b'{"1": {"diameter": 102.1, "min_x": -37.9, "min_y": -38.8, "min_z": -45.9, "size_x": 75.9,'
                   b' "size_y": 77.6, "size_z": 91.8, "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1,'
                   b' 0, 0, 0, 0, 1]], "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}}')
    return {
        "carmen": [("log.clf", carmen), ("log.clf.gz", gzip.compress(carmen, mtime=0)),
                   ("log.clf.bz2", bz2.compress(carmen))],
        "g2o": [("graph.g2o", g2o_2d), ("graph3.g2o", g2o_3d), ("graph.g2o.gz", gzip.compress(g2o_2d, mtime=0))],
        "isam": [("graph.isam", isam_2d), ("graph3_isam.txt", isam_3d)],
        "tum": [("traj.tum", tum)],
        "kitti": [("poses.kitti", kitti)],
        "relations": [("log.relations", relations), ("log.relations.gz", gzip.compress(relations, mtime=0))],
        "dpslam": [("loop.log", dpslam)],
        "mines": [("exp.dat", mines)],
        "opencv-yaml": [("calib.yml", yaml_cv)],
        "opencv-xml": [("calib.xml", xml_cv)],
        "bop": [("scene_gt.json", scene_gt), ("scene_camera.json", scene_camera),
                ("models_info.json", models_info)],
    }


def _binary_seeds(work: Path) -> dict[str, list[tuple[str, bytes]]]:
    from posekit.io.pcd_write import write_pcd
    from posekit.io.ply_write import write_ply
    from posekit.io.vtk_write import write_vtk
    from posekit.types.cloud import PointCloud, TriangleMesh

    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(12, 3))
    rgb = rng.integers(0, 256, size=(12, 3)).astype(np.uint8)
    cloud = PointCloud(xyz=xyz, colors=rgb, normals=rng.normal(size=(12, 3)))
    organized = PointCloud(xyz=xyz, width=4, height=3)
    mesh = TriangleMesh(vertices=np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
                        faces=np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]))
    out: dict[str, list[tuple[str, bytes]]] = {"pcd": [], "ply": [], "vtk": []}
    for encoding in ("ascii", "binary", "binary_compressed"):
        write_pcd(cloud, work / f"c_{encoding}.pcd", encoding=encoding)
        out["pcd"].append((f"c_{encoding}.pcd", (work / f"c_{encoding}.pcd").read_bytes()))
    write_pcd(organized, work / "org.pcd", encoding="binary_compressed")
    out["pcd"].append(("org.pcd", (work / "org.pcd").read_bytes()))
    for enc in ("ascii", "binary_little_endian", "binary_big_endian"):
        for what, obj in (("m", mesh), ("c", cloud)):
            name = f"{what}_{enc}.ply"
            write_ply(obj, work / name, encoding=enc)  # type: ignore[arg-type]
            out["ply"].append((name, (work / name).read_bytes()))
    for vtk_enc in ("ascii", "binary"):
        for what, obj in (("m", mesh), ("c", cloud)):
            name = f"{what}_{vtk_enc}.vtk"
            write_vtk(obj, work / name, encoding=vtk_enc)  # type: ignore[arg-type]
            out["vtk"].append((name, (work / name).read_bytes()))
    return out


def _npy_bytes(arr: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def uavlog_seed() -> dict[str, bytes]:
    """The files of a tiny valid UAV log folder (name -> content)."""
    meta = (b"format: posekit-uavlog\nversion: 1\nlaser:\n  n_beams: 16\n  angle_min: -2.0\n  angle_max: 2.0\n"
            b"  max_range: 30.0\n  mirror_up: {first: 0, last: 1, direction: up, distance: 0.06}\n"
            b"  mirror_down: {first: 14, last: 15, direction: down, distance: 0.06}\n"
            b"  t_body_laser: [0.0, 0.0, 0.1]\nworld: office\nseed: 3\n")
    imu = b"# t wx wy wz ax ay az\n" + b"".join(
        f"{0.005 * k:.3f} 0.01 0 0 0.1 0 9.81\n".encode() for k in range(12))
    baro = b"# t pressure\n0.0 101325\n0.02 101324.5\n0.04 101324.9\n"
    times = np.array([0.0, 0.025, 0.05])
    ranges = np.full((3, 16), 2.0, dtype=np.float32)
    ranges[1, 3] = np.nan
    truth = b"0.0 0 0 1 0 0 0 1\n0.05 0.01 0 1 0 0 0 1\n"
    return {"meta.yaml": meta, "imu.txt": imu, "baro.txt": baro, "laser_times.npy": _npy_bytes(times),
            "laser_ranges.npy": _npy_bytes(ranges), "groundtruth.tum": truth}


# -------------------------------------------------------------------------------------- mutators

def _replace_number(data: bytes, rnd: random.Random, pool: list[bytes], head_only: bool = False) -> bytes:
    region = data[:512] if head_only else data
    spans = [m.span() for m in NUMBER.finditer(region)]
    if not spans:
        return data + rnd.choice(pool)
    for _ in range(rnd.randint(1, 3)):
        a, b = rnd.choice(spans)
        data = data[:a] + rnd.choice(pool) + data[b:]
        spans = [m.span() for m in NUMBER.finditer(data[:512] if head_only else data)]
        if not spans:
            break
    return data


def _bomb(name: str, rnd: random.Random) -> bytes:
    depth = rnd.choice([2000, 20000, 200000])
    if name.endswith(".json"):
        return b"[" * depth + b"]" * depth if rnd.random() < 0.5 else b'{"0": ' * depth + b"1" + b"}" * depth
    if name.endswith((".yml", ".yaml")):
        kind = rnd.randrange(3)
        if kind == 0:
            return b"%YAML:1.0\n---\nk: " + b"[" * depth + b"]" * depth + b"\n"
        if kind == 1:  # billion laughs with aliases
            lines = [b"%YAML:1.0", b"---", b"a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
            for k in range(1, 12):
                lines.append(f"a{k}: &a{k} [".encode() + b", ".join([f"*a{k - 1}".encode()] * 10) + b"]")
            return b"\n".join(lines) + b"\n"
        return b"%YAML:1.0\n---\n" + b"".join(b" " * k + b"k:\n" for k in range(min(depth, 3000))) + b"v: 1\n"
    if name.endswith(".xml"):
        return b'<?xml version="1.0"?>\n<opencv_storage>' + b"<a>" * depth + b"</a>" * depth + b"</opencv_storage>"
    return b"\n" * depth * 10


def _compress_like(name: str, data: bytes) -> bytes:
    if name.endswith(".gz"):
        return gzip.compress(data, compresslevel=1, mtime=0)
    if name.endswith(".bz2"):
        return bz2.compress(data, compresslevel=1)
    return data


def _plain(name: str, data: bytes) -> bytes:
    if name.endswith(".gz"):
        return gzip.decompress(data)
    if name.endswith(".bz2"):
        return bz2.decompress(data)
    return data


def mutate(name: str, data: bytes, rnd: random.Random) -> tuple[str, bytes]:
    """One mutant of ``data`` (the file ``name``); returns (mutation kind, bytes)."""
    compressed = name.endswith((".gz", ".bz2"))
    kinds = ["truncate", "bitflip", "number", "lying_header", "drop_line", "dup_line", "utf8", "bomb",
             "wrong_type", "splice", "blank_bomb" if compressed else "number"]
    if compressed:
        kinds += ["raw_bitflip", "raw_truncate", "gzip_bomb"]
    kind = rnd.choice(kinds)
    if kind == "raw_bitflip":
        raw = bytearray(data)
        for _ in range(rnd.randint(1, 4)):
            raw[rnd.randrange(len(raw))] ^= 1 << rnd.randrange(8)
        return kind, bytes(raw)
    if kind == "raw_truncate":
        return kind, data[: rnd.randrange(1, len(data))]
    if kind == "gzip_bomb":
        return kind, _compress_like(name, b"\n" * rnd.choice([1 << 20, 1 << 24, 1 << 26]))
    if kind == "blank_bomb":
        return kind, _compress_like(name, _plain(name, data) + b"\n" * (1 << 22))
    text = _plain(name, data)
    if kind == "truncate":
        text = text[: rnd.randrange(0, max(len(text), 1))]
    elif kind == "bitflip":
        raw = bytearray(text)
        for _ in range(rnd.randint(1, 8)):
            raw[rnd.randrange(len(raw))] ^= 1 << rnd.randrange(8)
        text = bytes(raw)
    elif kind == "number":
        text = _replace_number(text, rnd, HOSTILE_NUMBERS)
    elif kind == "lying_header":
        text = _replace_number(text, rnd, [b"4294967296", b"1000000000", b"99999999", b"-5", b"0", b"2147483647",
                                           b"65536", b"1099511627776"], head_only=True)
    elif kind in ("drop_line", "dup_line"):
        lines = text.split(b"\n")
        k = rnd.randrange(len(lines))
        lines = lines[:k] + lines[k + 1:] if kind == "drop_line" else lines[:k] + [lines[k]] * rnd.choice(
            [2, 50]) + lines[k:]
        text = b"\n".join(lines)
    elif kind == "utf8":
        k = rnd.randrange(len(text) + 1)
        text = text[:k] + rnd.choice([b"\xff\xfe", b"\xc3", b"\x00", b"\xed\xa0\x80", b"\r"]) + text[k:]
    elif kind == "bomb":
        text = _bomb(name, rnd)
    elif kind == "wrong_type":
        text = _replace_number(text, rnd, WRONG_JSON)
    elif kind == "splice":
        a, b = sorted(rnd.randrange(len(text) + 1) for _ in range(2))
        text = text[:a] + text[b:] + text[a:b]
    return kind, _compress_like(name, text)


# ----------------------------------------------------------------------------------------- runs

class Deadline(Exception):
    """The mutant ran past its deadline."""


def _alarm(_signum: int, _frame: Any) -> None:
    raise Deadline()


def _targets(spec: Any) -> list[tuple[str, Callable[[Path], Any]]]:
    from posekit.io.registry import detect

    targets: list[tuple[str, Callable[[Path], Any]]] = [("detect", detect), ("info", lambda p: spec.summarize(p, None))]
    for kind, reader in spec.readers.items():
        targets.append((f"read:{kind}", reader))
    return targets


def run_one(spec: Any, path: Path, must_name: str, deadline_s: float = DEADLINE_S) -> dict[str, Any] | None:
    """Read ``path`` with every target of ``spec``; a finding (dict) or None when all held."""
    from posekit.errors import PosekitError

    signal.signal(signal.SIGALRM, _alarm)
    signal.signal(signal.SIGPROF, _alarm)
    signal.setitimer(signal.ITIMER_REAL, max(WALL_DEADLINE_S, deadline_s))
    signal.setitimer(signal.ITIMER_PROF, deadline_s)
    start = time.process_time()
    try:
        for label, target in _targets(spec):
            try:
                target(path)
            except PosekitError as exc:
                if must_name not in str(exc):
                    return {"target": label, "error": "PosekitError without the file name", "message": str(exc)[:300]}
                if len(str(exc)) > 4000:
                    return {"target": label, "error": "message too long", "message": str(exc)[:300]}
    except Deadline:
        return {"target": "?", "error": "Deadline", "message": f"over {deadline_s} s CPU or {WALL_DEADLINE_S} s wall"}
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt):
            raise
        tb = traceback.extract_tb(exc.__traceback__)
        where = next((f"{Path(f.filename).name}:{f.lineno}" for f in reversed(tb) if "posekit" in f.filename), "?")
        return {"target": "?", "error": type(exc).__name__, "message": str(exc)[:300], "where": where}
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.setitimer(signal.ITIMER_PROF, 0)
    elapsed = time.process_time() - start
    if elapsed > deadline_s:
        return {"target": "?", "error": "Deadline", "message": f"{elapsed:.1f} s CPU"}
    return None


def _uavlog_mutant(folder: Path, rnd: random.Random) -> str:
    files = uavlog_seed()
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir()
    for fname, content in files.items():
        (folder / fname).write_bytes(content)
    special = rnd.random()
    if special < 0.08:
        target = rnd.choice(["imu.txt", "baro.txt", "meta.yaml", "laser_times.npy"])
        (folder / target).unlink()
        os.symlink(rnd.choice(["/dev/zero", "/etc/hostname", "../outside.txt"]), folder / target)
        return f"symlink {target}"
    if special < 0.12:
        target = rnd.choice(["meta.yaml", "imu.txt", "laser_ranges.npy"])
        (folder / target).unlink()
        (folder / target).mkdir()
        return f"folder {target}"
    if special < 0.18:
        big = rnd.choice(["(1099511627776,)", "(1048576, 1048576)", "(4294967296, 8)"])
        target = rnd.choice(["laser_times.npy", "laser_ranges.npy"])
        raw = (folder / target).read_bytes()
        raw = re.sub(rb"'shape': \([^)]*\)", f"'shape': {big}".encode(), raw, count=1)
        (folder / target).write_bytes(raw)
        return f"npy shape {target}"
    target = rnd.choice(sorted(files))
    kind, data = mutate(target, files[target], rnd)
    (folder / target).write_bytes(data)
    return f"{kind} {target}"


def fuzz(formats: list[str] | None, seed: int, examples: int, save: Path | None = None) -> dict[str, Any]:
    """Run ``examples`` mutants per format; returns {format: {"mutants": n, "findings": [...]}}."""
    from posekit.io.registry import get_format

    report: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="posekit-fuzz-") as tmp:
        work = Path(tmp)
        seeds = {**_text_seeds(), **_binary_seeds(work)}
        seeds["uavlog"] = []
        for fmt in formats or sorted(seeds):
            rnd = random.Random(f"{seed}:{fmt}")
            spec = get_format(fmt)
            findings: list[dict[str, Any]] = []
            case = work / fmt
            case.mkdir(exist_ok=True)
            for index in range(examples):
                if fmt == "uavlog":
                    path = case / "flight.uavlog"
                    kind = _uavlog_mutant(path, rnd)
                    must = "flight.uavlog"
                else:
                    name, data = seeds[fmt][index % len(seeds[fmt])]
                    kind, mutant = mutate(name, data, rnd)
                    path = case / name
                    path.write_bytes(mutant)
                    must = name
                found = run_one(spec, path, must)
                if found is not None:
                    found.update(index=index, mutation=kind, file=path.name)
                    findings.append(found)
                    if save is not None:
                        dest = save / fmt / f"{index:05d}_{path.name}"
                        dest.parent.mkdir(parents=True, exist_ok=True)
                        if path.is_dir():
                            shutil.copytree(path, dest, symlinks=True, dirs_exist_ok=True)
                        else:
                            shutil.copyfile(path, dest)
            report[fmt] = {"mutants": examples, "findings": findings}
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--examples", type=int, default=100, help="mutants per format")
    parser.add_argument("--format", action="append", dest="formats")
    parser.add_argument("--save-findings", type=Path)
    parser.add_argument("--memory-limit", type=int, default=MEMORY_LIMIT_BYTES)
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import logging
    import warnings

    logging.disable(logging.CRITICAL)
    warnings.simplefilter("ignore")
    # Import first, then cap the address space: the limit applies to what the readers allocate.
    from posekit.io import registry

    registry.all_formats()
    resource.setrlimit(resource.RLIMIT_AS, (args.memory_limit, args.memory_limit))
    t0, c0 = time.perf_counter(), time.process_time()
    result = fuzz(args.formats, args.seed, args.examples, args.save_findings)
    result["_timing"] = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    json.dump(result, sys.stdout, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
