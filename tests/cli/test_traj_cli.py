"""``posekit traj`` end to end (evo's golden numbers on the shared TUM pair) and ``convert graph.g2o poses.tum``."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from posekit.cli.main import main
from posekit.io.kitti import write_kitti
from posekit.io.tum import read_tum

TRAJ = "images/slambook2_trajectories"


def _metrics(root) -> dict:
    folder = (root / "traj" / "latest").resolve()
    assert json.loads((folder / "status.json").read_text())["state"] == "complete"
    return json.loads((folder / "metrics.json").read_text())


def test_ape_of_two_estimates_in_two_formats(tmp_path, shared_data):
    gt, est = shared_data(f"{TRAJ}/groundtruth.txt"), shared_data(f"{TRAJ}/estimated.txt")
    kitti = tmp_path / "estimated.kitti"
    write_kitti(read_tum(est), kitti)  # + estimated.times.txt beside it
    argv = ["-q", "traj", str(est), str(kitti), "--truth", str(gt), "--align", "se3", "--max-diff", "0.02",
            "-o", str(tmp_path)]
    assert main(argv) == 0
    m = _metrics(tmp_path)
    assert (m["metric"], m["pose_relation"], m["unit"], m["align"]) == ("ape", "trans_part", "m", "se3")
    assert list(m["estimates"]) == ["estimated", "estimated_2"]
    for e in m["estimates"].values():  # evo 1.38.1: evo_ape tum gt est -a --t_max_diff 0.02
        assert e["compared"] == 612
        assert e["rmse"] == pytest.approx(0.023089992645133277, rel=1e-6)
    folder = (tmp_path / "traj" / "latest").resolve()
    rows = list(csv.DictReader((folder / "errors_estimated.csv").open()))
    assert len(rows) == 612 and set(rows[0]) == {"time_s", "trans_part_m"}
    errors = np.array([float(r["trans_part_m"]) for r in rows])
    assert np.sqrt(np.mean(errors**2)) == pytest.approx(m["estimates"]["estimated"]["rmse"], rel=1e-12)
    for png in ("trajectories.png", "errors.png"):
        assert (folder / png).read_bytes()[:4] == b"\x89PNG"
        assert f"({png})" in (folder / "report.md").read_text()


def test_rpe_in_metres_and_degrees(tmp_path, shared_data):
    gt, est = shared_data(f"{TRAJ}/groundtruth.txt"), shared_data(f"{TRAJ}/estimated.txt")
    assert main(["-q", "traj", str(est), "--truth", str(gt), "--metric", "rpe", "--delta", "1", "--delta-unit", "m",
                 "--max-diff", "0.02", "-o", str(tmp_path), "--no-plot"]) == 0
    m = _metrics(tmp_path)["estimates"]["estimated"]
    assert m["compared"] == 11 and m["rmse"] == pytest.approx(1.0732404535757754, rel=1e-6)
    assert main(["-q", "traj", str(est), "--truth", str(gt), "--metric", "rpe", "--pose-relation", "angle_deg",
                 "--max-diff", "0.02", "-o", str(tmp_path), "--no-plot"]) == 0
    m = _metrics(tmp_path)
    assert m["unit"] == "deg"
    assert m["estimates"]["estimated"]["rmse"] == pytest.approx(np.degrees(0.050631492767598346), rel=1e-6)


def test_graph_converts_to_a_trajectory_and_compares(tmp_path, shared_data, capsys):
    graph = shared_data("posegraph/sphere2500/sphere2500.g2o")
    tum = tmp_path / "sphere.tum"
    assert main(["convert", str(graph), str(tum)]) == 0
    assert "time = vertex id" in capsys.readouterr().out
    traj = read_tum(tum)
    assert len(traj) == 2500
    np.testing.assert_array_equal(traj.timestamps, np.arange(2500.0))
    assert main(["-q", "traj", str(graph), "--truth", str(tum), "-o", str(tmp_path), "--no-plot"]) == 0
    m = _metrics(tmp_path)["estimates"]["sphere2500"]
    assert m["compared"] == 2500 and m["max"] < 1e-5  # TUM keeps about 6 decimals


def test_usage_errors(tmp_path, shared_data):
    est = shared_data(f"{TRAJ}/estimated.txt")
    with pytest.raises(SystemExit) as exc:
        main(["traj", str(est), "-o", str(tmp_path)])
    assert exc.value.code == 2  # --truth is required
    assert main(["-q", "traj", str(est), "--truth", str(est), "--set", "align=affine", "-o", str(tmp_path)]) != 0


def test_metrics_record_absolute_input_paths(tmp_path, shared_data, monkeypatch):
    """Paths typed relative to the working folder are stored resolved, so the folder reads from anywhere."""
    data = tmp_path / "data"
    data.mkdir()
    for name in ("groundtruth.txt", "estimated.txt"):
        (data / name).write_bytes(shared_data(f"{TRAJ}/{name}").read_bytes())
    monkeypatch.chdir(tmp_path)
    assert main(["-q", "traj", "data/estimated.txt", "--truth", "data/groundtruth.txt", "--max-diff", "0.02",
                 "-o", "out", "--no-plot"]) == 0
    m = _metrics(tmp_path / "out")
    assert m["truth"] == str((data / "groundtruth.txt").resolve())
    assert m["estimates"]["estimated"]["file"] == str((data / "estimated.txt").resolve())
