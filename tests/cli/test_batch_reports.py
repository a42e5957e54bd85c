"""The batch commands' summaries and reports: the printed tables of eval-slam and
eval-recognition fit 80 columns with short unique names; their run folders, and a sweep's, hold
report.md / report.html with the tables (a sweep's ranking links every trial's own report)."""

from __future__ import annotations

import json

import pytest

from posekit.cli.main import main
from posekit.cli.table_fit import TERMINAL_COLUMNS, short_names

TINY_TRAINING = "kind: faces\nlevel: 0\nwidth: 90\nheight: 90\nsurface_samples: 8000\nesf_samples: 3000\n"
LMO_OBJECTS = (1, 5, 6, 8, 9, 10, 11, 12)


def test_short_names_are_unique_and_keep_what_differs():
    logs = ["a/freiburg-079-corrected.log.gz", "b/freiburg-101-corrected.log.gz", "freiburg-campus-corrected.log.gz"]
    assert short_names(logs, 20) == ["freiburg-079", "freiburg-101", "freiburg-campus"]
    assert short_names(logs, 8) == ["079", "101", "campus"]
    assert short_names([f"obj_0000{i:02d}.ply" for i in LMO_OBJECTS], 5) == \
        ["01", "05", "06", "08", "09", "10", "11", "12"]
    assert short_names(["intel.clf.bz2", "fr079.clf.bz2", "mit-csail.clf.bz2"], 20) == ["intel", "fr079", "mit-csail"]
    assert short_names(["abcdefghijklmnopqrstuvwxyz1", "abcdefghijklmnopqrstuvwxyz2"], 6) == ["abc…z1", "abc…z2"]
    assert short_names(["x/intel.clf", "y/intel.clf"], 20) == ["#1 intel.clf", "#2 intel.clf"]


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


@pytest.mark.slow
def test_eval_slam_summary_fits_80_columns(shared_data, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", str(TERMINAL_COLUMNS))
    logs = [shared_data(f"laser/radish_corrected/freiburg-{n}-corrected.log.gz") for n in ("079", "101", "campus")]
    truth = [str(logs[0]), str(logs[1]), "none"]
    argv = ["eval-slam", *map(str, logs), *[a for t in truth for a in ("--truth", t)], "--limit", "80",
            "--workers", "1", "-o", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    lines = _lines(out)
    assert max(len(line) for line in lines) <= TERMINAL_COLUMNS, out
    rows = {line.split()[0]: line.split() for line in lines if line.split()[0] in ("freiburg-079", "freiburg-101",
                                                                                     "freiburg-campus", "mean")}
    assert set(rows) == {"freiburg-079", "freiburg-101", "freiburg-campus", "mean"}, out  # names whole, unique
    assert "…" not in out.split("results in")[0]
    summary = json.loads((tmp_path / "eval-slam/latest/summary.json").read_text())
    err = summary["logs"][0]["trans_mean"]
    assert 0 < err < 0.2  # 80 scans against GMapping's poses of the same log
    report = (tmp_path / "eval-slam/latest/report.md").read_text()
    assert "| log | scans |" in report and "| error (m) |" in report
    assert "| freiburg-079-corrected.log.gz | 80 |" in report
    assert (tmp_path / "eval-slam/latest/report.html").is_file()


@pytest.mark.slow
def test_eval_recognition_summary_fits_80_columns(shared_data, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", str(TERMINAL_COLUMNS))
    models = [str(shared_data(f"objects/lmo/models/obj_0000{i:02d}.ply")) for i in LMO_OBJECTS]
    cfg = tmp_path / "training.yaml"
    cfg.write_text(TINY_TRAINING)
    db = tmp_path / "db.npz"
    assert main(["-q", "train", *models, "--units", "mm", "--config", str(cfg), "--write", str(db),
                 "--views-per-task", "7", "--workers", "1"]) == 0
    assert main(["eval-recognition", *models, "--units", "mm", "--db", str(db), "--tilts", "-15", "--workers", "1",
                 "-o", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    lines = _lines(out)
    assert max(len(line) for line in lines) <= TERMINAL_COLUMNS, out
    header = next(line for line in lines if line.split()[:1] == ["truth"]).split()
    assert header == ["truth", "01", "05", "06", "08", "09", "10", "11", "12", "missed"], out
    ev = json.loads((tmp_path / "o/eval-recognition/latest/evaluation.json").read_text())
    diagonal = sum(ev["confusion"][f"obj_0000{i:02d}"].get(f"obj_0000{i:02d}", 0) for i in LMO_OBJECTS)
    assert diagonal == ev["correct"] >= 6  # the synthetic tilt scene: (nearly) every object recognised
    report = (tmp_path / "o/eval-recognition/latest/report.md").read_text()
    assert "| truth | obj_000001 | obj_000005 |" in report and "| object | correct | ADD mean (mm) |" in report


def test_sweep_report_ranks_the_trials_and_links_their_reports(shared_data, tmp_path):
    folder = shared_data("images/slambook2_trajectories")
    spec = tmp_path / "sweep.yaml"
    spec.write_text(f"command: traj\ninputs: {{truth: {folder / 'groundtruth.txt'}, "
                    f"estimates: [{folder / 'estimated.txt'}], plot: false}}\n"
                    "metric: metrics.json:estimates.estimated.rmse\ngoal: minimize\nsearch: grid\n"
                    "parameters:\n  align: [none, se3]\n  max_diff: [0.02]\n")
    assert main(["-q", "sweep", str(spec), "-o", str(tmp_path / "o"), "--workers", "1"]) == 0
    run = (tmp_path / "o/sweep/latest").resolve()
    text = (run / "report.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith(("| 1 |", "| 2 |"))]
    assert len(rows) == 2
    # the APE of evo_ape (tests/cli/test_batch_commands.py): SE(3)-aligned first
    assert rows[0].startswith("| 1 | 1 | se3 | 0.02 | 0.02309 | [report](trials/trial-0001/traj/")
    assert rows[1].startswith("| 2 | 0 | none | 0.02 | 0.0231 | [report](trials/trial-0000/traj/")
    for row in rows:
        target = row.split("](", 1)[1].split(")", 1)[0]
        assert (run / target).is_file(), target  # each trial's own report.html
    assert "trials/trial-0000" not in text.split("## Files", 1)[1]  # the trials are not listed file by file
