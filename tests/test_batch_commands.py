"""The batch commands (train, eval-slam, eval-recognition, sweep) on the local pool and on a real
local Ray cluster: identical results, failures reported with their input, resumable."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from posekit.cli.main import main
from posekit.recognition.database import _ARRAYS, load_database

TINY_TRAINING = "kind: faces\nlevel: 0\nwidth: 90\nheight: 90\nsurface_samples: 8000\nesf_samples: 3000\n"
TIME_KEYS = {"slam_wall_s", "slam_cpu_s", "time_s", "times_s"}


def _db_equal(a, b, *, same_source: bool = True) -> bool:
    def rec(db):
        return [{k: v for k, v in o.items() if same_source or k != "source"} for o in db.objects]

    return rec(a) == rec(b) and all(np.array_equal(getattr(a, n), getattr(b, n)) for n in _ARRAYS)


def _drop_times(x):
    if isinstance(x, dict):
        return {k: _drop_times(v) for k, v in x.items() if k not in TIME_KEYS and k != "total_slam_cpu_s"}
    if isinstance(x, list):
        return [_drop_times(v) for v in x]
    return x


@pytest.fixture(scope="module")
def lmo(tmp_path_factory):
    from conftest import data_path

    models = [data_path(f"objects/lmo/models/obj_0000{i:02d}.ply") for i in (1, 5)]
    tmp = tmp_path_factory.mktemp("train")
    cfg = tmp / "training.yaml"
    cfg.write_text(TINY_TRAINING)
    db = tmp / "local.npz"
    assert main(["-q", "train", *map(str, models), "--units", "mm", "--config", str(cfg), "-o", str(db),
                 "--views-per-task", "7", "--workers", "2"]) == 0
    return models, cfg, db


def test_train_batch_equals_single_process_training(lmo):
    from posekit.config import load_config
    from posekit.recognition.model_files import read_model
    from posekit.recognition.pipeline_config import TrainingConfig
    from posekit.recognition.train import train_database

    models, cfg, db = lmo
    ref = train_database([read_model(p, units="mm") for p in models], load_config(TrainingConfig, cfg))
    got = load_database(db)
    assert got.n_views == 40 and [o["name"] for o in got.objects] == ["obj_000001", "obj_000005"]
    assert _db_equal(got, ref)
    assert not Path(str(db) + ".parts").exists()  # the work folder goes once the database is written


def test_train_on_ray_is_identical(lmo, ray_cluster, tmp_path):
    models, cfg, db = lmo
    out = tmp_path / "ray.npz"
    assert main(["-q", "train", *map(str, models), "--units", "mm", "--config", str(cfg), "-o", str(out),
                 "--views-per-task", "7", "--executor", "ray"]) == 0
    assert _db_equal(load_database(out), load_database(db))


def test_train_missing_model_fails_alone_and_resumes(lmo, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "300")  # rich folds long paths at the default 80 columns
    models, cfg, db = lmo
    late = tmp_path / "obj_000005.ply"  # absent for now: the batch must finish the other model
    out = tmp_path / "db.npz"
    argv = ["-q", "train", str(models[0]), str(late), "--units", "mm", "--config", str(cfg), "-o", str(out),
            "--views-per-task", "7", "--workers", "2"]
    assert main(argv) == 1
    text = capsys.readouterr().out
    assert "model file not found" in text and str(late) in text and "--resume" in text
    assert not out.exists()
    parts = Path(str(out) + ".parts")
    kept = sorted(p.name for p in parts.glob("*.npz"))
    assert len(kept) == 4  # 3 view batches + the fused cloud of the model that worked
    shutil.copyfile(models[1], late)
    assert main(argv) == 1  # a second run without --resume refuses to overwrite the finished tasks
    assert main([*argv, "--resume"]) == 0
    assert "4 resumed" in capsys.readouterr().out
    assert _db_equal(load_database(out), load_database(db), same_source=False)  # the copy has another path


def test_eval_slam_local_and_ray_identical(shared_data, ray_cluster, tmp_path):
    intel = shared_data("laser/intel.clf.bz2")
    ref = shared_data("laser/radish_corrected/intel-corrected.log.gz")
    fhw = shared_data("laser/radish_corrected/fhw-corrected.log.gz")
    common = [f"{intel}={ref}", str(fhw), "--limit", "300"]
    assert main(["-q", "eval-slam", *common, "--out", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert main(["-q", "eval-slam", *common, "--out", str(tmp_path / "b"), "--executor", "ray"]) == 0
    a = json.loads((tmp_path / "a/eval-slam/latest/summary.json").read_text())
    b = json.loads((tmp_path / "b/eval-slam/latest/summary.json").read_text())
    assert a["executor"] == "local x2" and b["executor"] == "ray x2"
    assert _drop_times(a["logs"]) == _drop_times(b["logs"])
    rows = {Path(r["log"]).name: r for r in a["logs"]}
    assert rows["intel.clf.bz2"]["scans"] == 300 and rows["fhw-corrected.log.gz"]["scans"] == 300
    assert 0 < rows["intel.clf.bz2"]["trans_mean"] < 0.2  # scored against the corrected log
    assert "trans_mean" not in rows["fhw-corrected.log.gz"]
    assert (tmp_path / "a/eval-slam/latest/intel.clf.bz2.tum").read_text() == \
        (tmp_path / "b/eval-slam/latest/intel.clf.bz2.tum").read_text()
    seconds = json.loads((tmp_path / "a/eval-slam/task-seconds.json").read_text())
    assert len(seconds) == 2 and all(v > 0 for v in seconds.values())  # next run: longest first


def test_eval_slam_bad_log_reported_with_its_input(shared_data, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "300")
    fhw = shared_data("laser/radish_corrected/fhw-corrected.log.gz")
    bad = tmp_path / "broken.clf"
    bad.write_text("FLASER 3 1.0 2.0\n")
    rc = main(["eval-slam", str(fhw), str(bad), str(tmp_path / "none.clf"), "--limit", "60",
               "--out", str(tmp_path / "o"), "--workers", "2"])
    assert rc == 1
    text = capsys.readouterr().out
    assert "2 of 3 log(s) failed" in text and "none.clf: log file not found" in text and "broken.clf" in text
    assert not (tmp_path / "o/eval-slam/latest").exists()
    kept = list((tmp_path / "o/eval-slam").glob(".tasks-*/log-0000-*.npz"))
    assert len(kept) == 1  # the good log is kept for --resume


def test_eval_recognition_local_and_ray_identical(lmo, ray_cluster, tmp_path):
    models, _, db = lmo
    common = ["eval-recognition", *map(str, models), "--units", "mm", "--db", str(db), "--tilts", "-15", "--repeats", "2"]
    assert main(["-q", *common, "--out", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert main(["-q", *common, "--out", str(tmp_path / "b"), "--executor", "ray"]) == 0
    a = json.loads((tmp_path / "a/eval-recognition/latest/evaluation.json").read_text())
    b = json.loads((tmp_path / "b/eval-recognition/latest/evaluation.json").read_text())
    assert a["scenes"] == 2 and a["objects_scored"] == 4
    assert _drop_times(a) == _drop_times(b)


def _sweep_file(tmp_path: Path, log: Path, params: str) -> Path:
    spec = tmp_path / "sweep.yaml"
    spec.write_text(f"command: eval-slam\nargs: [{log}, --limit, '120']\nmetric: summary.json:mean.keyframes\n"
                    f"goal: maximize\nsearch: grid\nparameters:\n{params}")
    return spec


def test_sweep_ranks_trials_identically_on_local_and_ray(shared_data, ray_cluster, tmp_path):
    log = shared_data("laser/mines_hokuyo/exp1.dat")
    spec = _sweep_file(tmp_path, log, "  loop.min_score: [0.6, 0.7]\n  --first: [0, 150]\n")
    assert main(["-q", "sweep", str(spec), "--out", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert main(["-q", "sweep", str(spec), "--out", str(tmp_path / "b"), "--executor", "ray"]) == 0
    a = json.loads((tmp_path / "a/sweep/latest/sweep.json").read_text())
    b = json.loads((tmp_path / "b/sweep/latest/sweep.json").read_text())
    assert a["trials"] == 4 and not a["failed"]
    assert [(t["trial"], t["metric"]) for t in a["ranked"]] == [(t["trial"], t["metric"]) for t in b["ranked"]]
    metrics = [t["metric"] for t in a["ranked"]]
    assert metrics == sorted(metrics, reverse=True) and metrics[0] > 0
    best = tmp_path / "a/sweep/latest/trials" / a["best"]["results"] / "summary.json"
    assert json.loads(best.read_text())["mean"]["keyframes"] == a["best"]["metric"]


def test_sweep_unknown_parameter_fails_before_any_trial(shared_data, tmp_path, capsys):
    log = shared_data("laser/mines_hokuyo/exp1.dat")
    spec = _sweep_file(tmp_path, log, "  loop.min_scor: [0.6]\n")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 1
    assert f"{spec}:7: parameter loop.min_scor: unknown setting" in capsys.readouterr().err
    spec = _sweep_file(tmp_path, log, "  --frist: [1]\n")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 1
    assert "--frist: `posekit eval-slam` has no such option" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing ran, nothing written


def test_unreachable_ray_address_from_the_command_line(shared_data, tmp_path):
    pytest.importorskip("ray", reason="the Ray executor needs the [ray] extra")
    log = shared_data("laser/mines_hokuyo/exp1.dat")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.run([sys.executable, "-m", "posekit.cli.main", "eval-slam", str(log), "--executor", "ray",
                           "--address", f"127.0.0.1:{port}", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 1
    assert f"cannot reach the Ray cluster at 127.0.0.1:{port}" in proc.stderr


def test_eval_recognition_on_a_recorded_scene(shared_data, tmp_path):
    model = shared_data("clouds/pcl_test/milk.pcd")
    scene = shared_data("clouds/pcl_test/milk_cartoon_all_small_clorox.pcd")
    cfg = tmp_path / "training.yaml"
    cfg.write_text("kind: faces\nlevel: 0\n")
    db = tmp_path / "milk.npz"
    assert main(["-q", "train", str(model), "--config", str(cfg), "-o", str(db), "--workers", "2"]) == 0
    truth = tmp_path / "truth.yaml"  # the model was cut out of this very scene: identity
    truth.write_text("milk: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n")
    assert main(["-q", "eval-recognition", str(model), "--db", str(db), "--scene", f"{scene}={truth}",
                 "--out", str(tmp_path / "o"), "--workers", "1"]) == 0
    ev = json.loads((tmp_path / "o/eval-recognition/latest/evaluation.json").read_text())
    assert ev["scenes"] == 1 and ev["correct"] == 1 and ev["confusion"] == {"milk": {"milk": 1}}
    assert ev["add_m"]["milk"][0] < 1e-3  # ADD below a millimetre on the real Kinect scene
    bad = tmp_path / "bad.yaml"
    bad.write_text("milk: [[1, 0, 0], [0, 1, 0]]\n")
    assert main(["eval-recognition", str(model), "--db", str(db), "--scene", f"{scene}={bad}",
                 "--out", str(tmp_path / "o2")]) == 1
    assert not (tmp_path / "o2").exists()


def test_model_lists_and_folders(tmp_path):
    from posekit.batch.train_tasks import collect_models
    from posekit.errors import DataError

    (tmp_path / "m").mkdir()
    for n in ("b.ply", "a.obj", "notes.md"):
        (tmp_path / "m" / n).write_text("x")
    lst = tmp_path / "models.txt"
    lst.write_text("# the batch\nm/b.ply\n\nelsewhere/c.pcd  # not there yet\n")
    got = collect_models([tmp_path / "m", lst])
    assert got == [tmp_path / "m/a.obj", tmp_path / "m/b.ply", tmp_path / "m/b.ply", tmp_path / "elsewhere/c.pcd"]
    lst.write_text("m/b.ply\nreadme.md\n")
    with pytest.raises(DataError, match=r"models.txt:2: 'readme.md' is not a model file"):
        collect_models([lst])
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="holds no model files"):
        collect_models([tmp_path / "empty"])


def test_random_search_draws_are_seeded_and_in_range(tmp_path, shared_data):
    from posekit.batch.sweep import load_sweep, rank_trials, trial_parameters

    log = shared_data("laser/mines_hokuyo/exp1.dat")
    spec_path = tmp_path / "r.yaml"
    spec_path.write_text(f"command: slam\nargs: [{log}]\nmetric: metrics.json:keyframes\nsearch: random\n"
                         "samples: 50\nseed: 3\nparameters:\n  loop.min_score: {low: 0.5, high: 0.8}\n"
                         "  loop.search_radius: {low: 1, high: 100, log: true}\n  --limit: [100, 200]\n")
    spec = load_sweep(spec_path)
    a, b = trial_parameters(spec), trial_parameters(spec)
    assert a == b and len(a) == 50
    s = np.array([t["loop.min_score"] for t in a])
    r = np.array([t["loop.search_radius"] for t in a])
    assert s.min() >= 0.5 and s.max() <= 0.8 and s.std() > 0.05
    assert r.min() >= 1 and r.max() <= 100 and np.median(r) < 30  # log-uniform: median near 10
    assert {t["--limit"] for t in a} == {100, 200}
    ranked = rank_trials([{"trial": 0, "metric": 2.0}, {"trial": 1, "metric": 1.0}, {"trial": 2, "metric": 1.0}],
                         "minimize")
    assert [t["trial"] for t in ranked] == [1, 2, 0]
