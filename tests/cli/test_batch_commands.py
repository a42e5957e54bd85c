"""The batch commands (train, eval-slam, eval-recognition, sweep) on the local pool and on a real
local Ray cluster: identical results, failures reported with their input, resumable."""

from __future__ import annotations

import json
import re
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
    assert main(["-q", "train", *map(str, models), "--units", "mm", "--config", str(cfg), "--write", str(db),
                 "--views-per-task", "7", "--workers", "2"]) == 0
    return models, cfg, db


@pytest.mark.slow
def test_train_batch_equals_single_process_training(lmo):
    from posekit.apps.model_files import read_model
    from posekit.config import load_config
    from posekit.recognition.pipeline_config import TrainingConfig
    from posekit.recognition.train import train_database

    models, cfg, db = lmo
    ref = train_database([read_model(p, units="mm") for p in models], load_config(TrainingConfig, cfg))
    got = load_database(db)
    assert got.n_views == 40 and [o["name"] for o in got.objects] == ["obj_000001", "obj_000005"]
    assert _db_equal(got, ref)
    assert not Path(str(db) + ".parts").exists()  # the work folder goes once the database is written


@pytest.mark.slow
def test_train_on_ray_is_identical(lmo, ray_cluster, tmp_path):
    models, cfg, db = lmo
    out = tmp_path / "ray.npz"
    assert main(["-q", "train", *map(str, models), "--units", "mm", "--config", str(cfg), "--write", str(out),
                 "--views-per-task", "7", "--executor", "ray"]) == 0
    assert _db_equal(load_database(out), load_database(db))


@pytest.mark.slow
def test_train_missing_model_fails_alone_and_resumes(lmo, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "300")  # rich folds long paths at the default 80 columns
    models, cfg, db = lmo
    late = tmp_path / "obj_000005.ply"  # absent for now: the batch must finish the other model
    out = tmp_path / "db.npz"
    argv = ["-q", "train", str(models[0]), str(late), "--units", "mm", "--config", str(cfg), "--write", str(out),
            "--views-per-task", "7", "--workers", "2"]
    assert main(argv) == 1
    text = capsys.readouterr().err  # failures are errors: on stderr, shown under -q too
    assert "model file not found" in text and str(late) in text and "--resume" in text
    assert not out.exists()
    parts = Path(str(out) + ".parts")
    kept = sorted(p.name for p in parts.glob("*.npz"))
    assert len(kept) == 4  # 3 view batches + the fused cloud of the model that worked
    shutil.copyfile(models[1], late)
    assert main(argv) == 1  # a second run without --resume refuses to overwrite the finished tasks
    assert main([*argv[1:], "--resume"]) == 0  # without -q: the summary line
    assert "4 resumed" in capsys.readouterr().out
    assert _db_equal(load_database(out), load_database(db), same_source=False)  # the copy has another path


@pytest.mark.slow
def test_eval_slam_local_and_ray_identical(shared_data, ray_cluster, tmp_path):
    intel = shared_data("laser/intel.clf.bz2")
    ref = shared_data("laser/radish_corrected/intel-corrected.log.gz")
    fr079 = shared_data("laser/fr079.clf.bz2")
    relations = shared_data("laser/relations/fr079.relations")
    # the k-th --truth belongs to the k-th LOG: a corrected log (diagnostic) and a .relations file (headline)
    common = [str(intel), str(fr079), "--truth", str(ref), "--truth", str(relations), "--limit", "300"]
    assert main(["-q", "eval-slam", *common, "-o", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert main(["-q", "eval-slam", *common, "-o", str(tmp_path / "b"), "--executor", "ray"]) == 0
    a = json.loads((tmp_path / "a/eval-slam/latest/summary.json").read_text())
    b = json.loads((tmp_path / "b/eval-slam/latest/summary.json").read_text())
    assert a["executor"] == "local x2" and b["executor"] == "ray x2"
    assert _drop_times(a["logs"]) == _drop_times(b["logs"])
    rows = {Path(r["log"]).name: r for r in a["logs"]}
    assert rows["intel.clf.bz2"]["scans"] == 300 and rows["fr079.clf.bz2"]["scans"] == 300
    assert 0 < rows["intel.clf.bz2"]["trans_mean"] < 0.2  # scored against the corrected log
    assert "closure_precision" in rows["intel.clf.bz2"] and "over_0_5_m" not in rows["intel.clf.bz2"]
    assert rows["fr079.clf.bz2"]["reference"] == str(relations) and rows["fr079.clf.bz2"]["over_0_5_m"] == 0
    for run in ("a", "b"):
        latest = tmp_path / run / "eval-slam/latest"
        assert (latest / "config.yml").exists() and json.loads((latest / "metrics.json").read_text())["logs"] == 2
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
               "-o", str(tmp_path / "o"), "--workers", "2"])
    assert rc == 1
    captured = capsys.readouterr()
    text = captured.out + captured.err  # the failed tasks' table is on stderr
    assert "2 of 3 log(s) failed" in text and "none.clf: log file not found" in text and "broken.clf" in text
    assert not (tmp_path / "o/eval-slam/latest").exists()
    kept = list((tmp_path / "o/eval-slam").glob(".tasks-*/log-0000-*.npz"))
    assert len(kept) == 1  # the good log is kept for --resume


def test_eval_slam_truth_pairs_with_logs_in_order(shared_data, tmp_path, capsys):
    fhw = shared_data("laser/radish_corrected/fhw-corrected.log.gz")
    loop5 = shared_data("laser/loop5.log")
    assert main(["eval-slam", str(fhw), str(loop5), "--truth", str(fhw), "-o", str(tmp_path / "o")]) == 2
    assert "--truth given 1 time(s) for 2 LOG(s)" in capsys.readouterr().err
    from posekit.batch.eval_slam import run_eval_slam
    from posekit.errors import ConfigError

    with pytest.raises(ConfigError, match="1 truth file"):
        run_eval_slam(logs=[fhw, loop5], truth=[fhw], output=tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_eval_slam_mixes_scored_and_unscored_logs(shared_data, tmp_path):
    """``--truth none`` leaves a log unscored while the others are scored on their files."""
    fhw_log = shared_data("laser/radish_corrected/fhw-corrected.log.gz")
    loop5 = shared_data("laser/loop5.log")
    assert main(["-q", "eval-slam", str(fhw_log), str(loop5), "--truth", str(fhw_log), "--truth", "none",
                 "--limit", "60", "-o", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "eval-slam/latest/summary.json").read_text())["logs"]
    scored, unscored = rows
    assert scored["reference"] == str(fhw_log) and 0 <= scored["trans_mean"] < 0.2  # scored on itself
    assert unscored.get("trans_mean") is None and unscored.get("reference") is None


def test_eval_slam_job_runs_inline(shared_data, tmp_path):
    """The job as a sweep trial calls it: by keyword, no executor (inline, in this process)."""
    from posekit.batch.eval_slam import run_eval_slam

    loop5 = shared_data("laser/loop5.log")
    s = run_eval_slam(logs=[loop5], limit=80, output=tmp_path)
    assert s.executor == "inline x1" and s.logs == 1 and s.resumed == 0
    assert s.summary["logs"][0]["scans"] == 80
    assert {p.name for p in s.results.iterdir()} >= {"summary.json", "summary.csv", "loop5.log.tum", "config.yml",
                                                      "metrics.json", "status.json"}
    assert not list((tmp_path / "eval-slam").glob(".tasks-*"))  # the work folder goes with the summary


@pytest.mark.slow
def test_eval_recognition_local_and_ray_identical(lmo, ray_cluster, tmp_path):
    models, _, db = lmo
    common = ["eval-recognition", *map(str, models), "--units", "mm", "--db", str(db), "--tilts", "-15", "--repeats", "2"]
    assert main(["-q", *common, "-o", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert main(["-q", *common, "-o", str(tmp_path / "b"), "--executor", "ray"]) == 0
    a = json.loads((tmp_path / "a/eval-recognition/latest/evaluation.json").read_text())
    b = json.loads((tmp_path / "b/eval-recognition/latest/evaluation.json").read_text())
    assert a["scenes"] == 2 and a["objects_scored"] == 4
    assert _drop_times(a) == _drop_times(b)


def _sweep_file(tmp_path: Path, log: Path, params: str) -> Path:
    spec = tmp_path / "sweep.yaml"
    spec.write_text(f"command: eval-slam\ninputs: {{logs: [{log}], limit: 120}}\nmetric: summary.json:mean.keyframes\n"
                    f"goal: maximize\nsearch: grid\nparameters:\n{params}")
    return spec


def test_sweep_ranks_trials_identically_on_local_and_ray(shared_data, ray_cluster, tmp_path):
    log = shared_data("laser/mines_hokuyo/exp1.dat")
    spec = _sweep_file(tmp_path, log, "  loop.min_score: [0.6, 0.7]\n  first: [0, 150]\n")
    assert main(["-q", "sweep", str(spec), "-o", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert main(["-q", "sweep", str(spec), "-o", str(tmp_path / "b"), "--executor", "ray"]) == 0
    a = json.loads((tmp_path / "a/sweep/latest/sweep.json").read_text())
    b = json.loads((tmp_path / "b/sweep/latest/sweep.json").read_text())
    assert a["trials"] == 4 and not a["failed"]
    assert [(t["trial"], t["metric"]) for t in a["ranked"]] == [(t["trial"], t["metric"]) for t in b["ranked"]]
    metrics = [t["metric"] for t in a["ranked"]]
    assert metrics == sorted(metrics, reverse=True) and metrics[0] > 0
    best = tmp_path / "a/sweep/latest/trials" / a["best"]["results"] / "summary.json"
    assert json.loads(best.read_text())["mean"]["keyframes"] == a["best"]["metric"]
    run = tmp_path / "a/sweep/latest"
    assert json.loads((run / "metrics.json").read_text())["best_metric"] == a["best"]["metric"]
    assert "command: eval-slam" in (run / "config.yml").read_text()


def test_sweep_unknown_parameter_fails_before_any_trial(shared_data, tmp_path, capsys):
    log = shared_data("laser/mines_hokuyo/exp1.dat")
    spec = _sweep_file(tmp_path, log, "  loop.min_scor: [0.6]\n")
    assert main(["sweep", str(spec), "-o", str(tmp_path / "o")]) == 1
    assert f"{spec}:7: parameter loop.min_scor: unknown setting" in capsys.readouterr().err
    spec = _sweep_file(tmp_path, log, "  frist: [1]\n")
    assert main(["sweep", str(spec), "-o", str(tmp_path / "o")]) == 1
    assert "parameter frist: unknown setting" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing ran, nothing written


def test_unreachable_ray_address_from_the_command_line(shared_data, tmp_path):
    pytest.importorskip("ray", reason="the Ray executor needs the [ray] extra")
    log = shared_data("laser/mines_hokuyo/exp1.dat")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.run([sys.executable, "-m", "posekit.cli.main", "eval-slam", str(log), "--executor", "ray",
                           "--address", f"127.0.0.1:{port}", "-o", str(tmp_path)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 1
    assert f"cannot reach the Ray cluster at 127.0.0.1:{port}" in proc.stderr


@pytest.mark.slow
def test_eval_recognition_on_a_recorded_scene(shared_data, tmp_path, capsys):
    model = shared_data("clouds/pcl_test/milk.pcd")
    scene = shared_data("clouds/pcl_test/milk_cartoon_all_small_clorox.pcd")
    cfg = tmp_path / "training.yaml"
    cfg.write_text("kind: faces\nlevel: 0\n")
    db = tmp_path / "milk.npz"
    assert main(["-q", "train", str(model), "--config", str(cfg), "--write", str(db), "--workers", "2"]) == 0
    truth = tmp_path / "truth.yaml"  # the model was cut out of this very scene: identity
    truth.write_text("milk: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n")
    assert main(["-q", "eval-recognition", str(model), "--db", str(db), "--scene", str(scene), "--truth", str(truth),
                 "-o", str(tmp_path / "o"), "--workers", "1"]) == 0
    run = tmp_path / "o/eval-recognition/latest"
    assert {"config.yml", "metrics.json", "evaluation.json"} <= {p.name for p in run.iterdir()}
    ev = json.loads((run / "evaluation.json").read_text())
    assert ev["scenes"] == 1 and ev["correct"] == 1 and ev["confusion"] == {"milk": {"milk": 1}}
    assert ev["add_m"]["milk"][0] < 1e-3  # ADD below a millimetre on the real Kinect scene
    # the sweep's way: the job by name, inline (no executor), the same evaluation
    from posekit.batch.jobs import job_spec

    job = job_spec("eval-recognition")
    fn, settings = job.resolve()
    assert {"models", "db", "scenes", "truth", "tilts", "repeats"} <= set(job.inputs())
    s = fn(settings=settings(), output=tmp_path / "job", models=[model], db=db, scenes=[scene], truth=[truth])
    assert s.executor == "inline x1" and s.scenes == 1
    again = json.loads((s.results / "evaluation.json").read_text())
    assert _drop_times(again) == _drop_times(ev)
    bad = tmp_path / "bad.yaml"
    bad.write_text("milk: [[1, 0, 0], [0, 1, 0]]\n")
    assert main(["eval-recognition", str(model), "--db", str(db), "--scene", str(scene), "--truth", str(bad),
                 "-o", str(tmp_path / "o2")]) == 1
    assert not (tmp_path / "o2").exists()
    # the k-th --truth belongs to the k-th --scene: a count mismatch is a usage error, nothing runs
    assert main(["eval-recognition", str(model), "--db", str(db), "--scene", str(scene), "--scene", str(scene),
                 "--truth", str(truth), "-o", str(tmp_path / "o3")]) == 2
    assert "the k-th --truth belongs to the k-th --scene" in capsys.readouterr().err
    assert not (tmp_path / "o3").exists()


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
    spec_path.write_text(f"command: slam\ninputs: {{log: {log}}}\nmetric: metrics.json:keyframes\nsearch: random\n"
                         "samples: 50\nseed: 3\nparameters:\n  loop.min_score: {low: 0.5, high: 0.8}\n"
                         "  loop.search_radius: {low: 1, high: 100, log: true}\n  limit: [100, 200]\n")
    spec = load_sweep(spec_path)
    a, b = trial_parameters(spec), trial_parameters(spec)
    assert a == b and len(a) == 50
    s = np.array([t["loop.min_score"] for t in a])
    r = np.array([t["loop.search_radius"] for t in a])
    assert s.min() >= 0.5 and s.max() <= 0.8 and s.std() > 0.05
    assert r.min() >= 1 and r.max() <= 100 and np.median(r) < 30  # log-uniform: median near 10
    assert {t["limit"] for t in a} == {100, 200}
    ranked = rank_trials([{"trial": 0, "metric": 2.0}, {"trial": 1, "metric": 1.0}, {"trial": 2, "metric": 1.0}],
                         "minimize")
    assert [t["trial"] for t in ranked] == [1, 2, 0]


def test_sweep_file_errors_name_what_is_wrong(tmp_path, shared_data):
    """A command line under ``args:``, an unknown input, a missing required input and a name that is
    both a setting and an input are refused when the file is read, before any trial runs."""
    from posekit.batch.sweep import load_sweep
    from posekit.errors import ConfigError

    log = shared_data("laser/loop5.log")
    spec = tmp_path / "s.yaml"
    cases = [
        (f"command: slam\nargs: [{log}]\nmetric: metrics.json:keyframes\nparameters:\n  loop.min_score: [0.6]\n",
         "'args' (a command line) is gone"),
        ((f"command: slam\ninputs: {{log: {log}, lgo: 1}}\nmetric: metrics.json:keyframes\n"
          "parameters:\n  loop.min_score: [0.6]\n"), "inputs ['lgo']: the slam job has no such input"),
        ("command: slam\ninputs: {limit: 10}\nmetric: metrics.json:keyframes\nparameters:\n  loop.min_score: [0.6]\n",
         "missing a required argument: 'log'"),
        (("command: eval-recognition\ninputs: {models: [a.ply], db: d.npz}\nmetric: evaluation.json:x\n"
          "parameters:\n  seed: [0, 1]\n"), "seed is both a setting and an input"),
        ("command: info\ninputs: {}\nmetric: m.json:x\nparameters:\n  x: [1]\n", "has no job to sweep"),
    ]
    for text, message in cases:
        spec.write_text(text)
        with pytest.raises(ConfigError, match=re.escape(message)):
            load_sweep(spec)


def test_sweep_runs_the_trajectory_job_over_alignments(shared_data, tmp_path):
    """``traj`` is a job a sweep can run: SE(3) alignment can only lower the APE of the
    unaligned estimate, and the ranking says so."""
    folder = shared_data("images/slambook2_trajectories")
    spec = tmp_path / "sweep.yaml"
    spec.write_text(f"command: traj\ninputs: {{truth: {folder / 'groundtruth.txt'}, "
                    f"estimates: [{folder / 'estimated.txt'}], plot: false}}\n"
                    "metric: metrics.json:estimates.estimated.rmse\ngoal: minimize\nsearch: grid\n"
                    "parameters:\n  align: [none, se3]\n  max_diff: [0.02]\n")
    assert main(["-q", "sweep", str(spec), "-o", str(tmp_path / "o"), "--workers", "1"]) == 0
    result = json.loads((tmp_path / "o/sweep/latest/sweep.json").read_text())
    assert result["trials"] == 2 and not result["failed"]
    ranked = [t["metric"] for t in result["ranked"]]
    assert ranked[0] == pytest.approx(0.0230900, abs=5e-7)  # SE(3)-aligned, as evo_ape -a
    assert ranked[1] == pytest.approx(0.0231005, abs=5e-7)  # unaligned
