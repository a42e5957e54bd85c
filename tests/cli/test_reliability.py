"""The command line under hostile use: one exception boundary, outputs that cannot be written,
Ctrl-C and SIGTERM in a long run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from posekit.cli.main import main
from posekit.io.tum import read_tum
from posekit.mapping.map_io import read_map_server

GRAPH = """\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1 0 0
VERTEX_SE2 2 2 0 0
EDGE_SE2 0 1 1 0 0 100 0 0 100 0 1000
EDGE_SE2 1 2 1 0 0 100 0 0 100 0 1000
"""


@pytest.fixture
def graph(tmp_path) -> Path:
    path = tmp_path / "line.g2o"
    path.write_text(GRAPH)
    return path


def test_a_bug_is_one_line_and_exit_1_and_v_adds_the_traceback(tmp_path, graph, monkeypatch, capsys):
    from posekit.apps import optimize

    def broken(*args, **kwargs):
        raise ValueError("operands could not be broadcast together " + "x" * 5000)

    monkeypatch.setattr(optimize, "run_optimize", broken)
    assert main(["optimize", str(graph), "-o", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert err.startswith("ERROR: internal error: ValueError: operands could not be broadcast")
    assert "rerun with -v for the traceback and report it" in err and len(err) < 500  # the 5,000 x clipped
    assert main(["optimize", str(graph), "-o", str(tmp_path / "r"), "-v"]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "in broken" in err


def test_output_naming_a_file_is_an_error_not_a_traceback(tmp_path, graph, capsys):
    a_file = tmp_path / "out.txt"
    a_file.write_text("keep me")
    assert main(["optimize", str(graph), "-o", str(a_file)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "out.txt: the results root must be a folder" in err
    assert a_file.read_text() == "keep me"


def test_a_failed_run_is_marked_failed_and_latest_stays(tmp_path, graph, capsys):
    out = tmp_path / "r"
    assert main(["optimize", str(graph), "-o", str(out), "--no-plot"]) == 0
    good = (out / "optimize" / "latest").resolve()
    folder = tmp_path / "a_folder"
    folder.mkdir()
    assert main(["optimize", str(graph), "-o", str(out), "--no-plot", "--write", str(folder)]) == 1  # not a file
    err = capsys.readouterr().err
    assert "Traceback" not in err and "a_folder" in err
    runs = sorted(p for p in (out / "optimize").iterdir() if p.name != "latest")
    states = {p.name: json.loads((p / "status.json").read_text())["state"] for p in runs}
    assert sorted(states.values()) == ["complete", "failed"]
    assert (out / "optimize" / "latest").resolve() == good and states[good.name] == "complete"
    assert folder.is_dir() and not list(folder.iterdir())


def _start_slam(tmp_path: Path, log: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    return subprocess.Popen([sys.executable, "-m", "posekit", "-q", "slam", str(log), "-o", str(tmp_path), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env)


def _wait_for_the_loop(tmp_path: Path, proc: subprocess.Popen, at_least: float) -> None:
    """Until the log is read (the run folder appears: on a loaded machine that can take long),
    then ``at_least`` more seconds or 2 s, whichever is longer, inside the SLAM loop."""
    deadline = time.monotonic() + 180
    while not list(tmp_path.glob("slam/*/config.yml")) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(max(at_least, 2.0))
    assert proc.poll() is None, "slam ended before the signal"


def _check_partial_run(tmp_path: Path, proc: subprocess.Popen, total: int) -> None:
    """Exit 130 without a traceback; the folder interrupted, with the trajectory and the map of
    the scans processed so far."""
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    out = tmp_path / "slam" / "latest"
    status = json.loads((out / "status.json").read_text())
    assert status["state"] == "interrupted" and 0 < status["scans_processed"] < total == status["scans_total"]
    traj = read_tum(out / "trajectory.tum")
    assert len(traj) == status["scans_processed"] and np.all(np.isfinite(traj.positions))
    grid = read_map_server(out / "map.yaml")
    assert (grid.data == 100).sum() > 50  # walls of the part of the lab seen so far
    assert json.loads((out / "metrics.json").read_text())["interrupted"] is True


@pytest.mark.slow
def test_ctrl_c_after_15_s_of_slam_on_intel(shared_data, tmp_path):
    """The hostile-input report's case: Ctrl-C 15 s into ``posekit slam intel.clf.bz2``."""
    t0 = time.monotonic()
    proc = _start_slam(tmp_path, shared_data("laser/intel.clf.bz2"))
    _wait_for_the_loop(tmp_path, proc, at_least=15.0 - (time.monotonic() - t0))
    proc.send_signal(signal.SIGINT)
    _check_partial_run(tmp_path, proc, 13631)


@pytest.mark.slow
def test_sigterm_is_handled_like_ctrl_c(shared_data, tmp_path):
    proc = _start_slam(tmp_path, shared_data("laser/intel.clf.bz2"), "--limit", "4000", "--no-plot")
    _wait_for_the_loop(tmp_path, proc, at_least=2.0)
    proc.send_signal(signal.SIGTERM)
    _check_partial_run(tmp_path, proc, 4000)


def test_five_copies_of_one_image_do_not_calibrate(shared_data, tmp_path, capsys):
    """Copies add no constraint: the board corners of each copy lie on the first's, so they are left
    out and the calibration, with one distinct view, is refused (exit 1) instead of "succeeding"."""
    image = shared_data("images/opencv_chessboard_calib/left01.jpg")
    copies = []
    for k in range(5):
        copy = tmp_path / f"copy{k}.jpg"
        copy.write_bytes(image.read_bytes())
        copies.append(str(copy))
    assert main(["calibrate", *copies, "-o", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    assert "needs >= 3 views" in err and "a copy of image 0" in err and "Traceback" not in err


@pytest.mark.slow
def test_ctrl_c_of_a_batch_reaches_its_workers_without_a_traceback(shared_data, tmp_path):
    """A terminal's Ctrl-C goes to the whole process group, workers included: the parent stops the
    pool, exits 130 and keeps the task store for --resume; no worker or thread prints a traceback."""
    logs = [str(shared_data("laser/intel.clf.bz2")), str(shared_data("laser/fr079.clf.bz2"))]
    env = dict(os.environ, OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    proc = subprocess.Popen([sys.executable, "-m", "posekit", "eval-slam", *logs, "--workers", "2", "-o", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob("eval-slam/.tasks-*/batch.json")) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(4.0)  # the workers are reading and mapping the logs
    assert proc.poll() is None
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert list(tmp_path.glob("eval-slam/.tasks-*/batch.json"))  # kept for --resume
    status = json.loads((tmp_path / "eval-slam" / "latest" / "status.json").read_text())
    assert status["state"] == "interrupted"


def test_odometry_stopped_by_ctrl_c_writes_the_scans_so_far(shared_data, tmp_path, monkeypatch):
    """The first Ctrl-C/SIGTERM only sets the stop request; the loop ends before the next scan and
    the folder holds the trajectory of the scans processed (here the request comes at scan 51)."""
    import itertools

    from posekit.util.interrupt import StopRequest

    asked = itertools.count()
    monkeypatch.setattr(StopRequest, "__call__", lambda self: next(asked) >= 50)
    rc = main(["odometry", str(shared_data("laser/loop5.log")), "--no-plot", "-o", str(tmp_path)])
    assert rc == 130
    out = tmp_path / "odometry" / "latest"
    status = json.loads((out / "status.json").read_text())
    assert status["state"] == "interrupted" and status["scans_processed"] == 51
    traj = read_tum(out / "trajectory.tum")
    assert len(traj) == 51 and np.all(np.isfinite(traj.positions))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scans"] == 51 and metrics["interrupted"] is True
