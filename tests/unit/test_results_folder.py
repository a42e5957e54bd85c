"""Results folders under hostile conditions: concurrent starts, outputs that cannot be written,
failed runs and ``latest``, messages that quote huge input."""

from __future__ import annotations

import json
import multiprocessing
import os
from pathlib import Path

import pytest

from posekit.apps.run_folder import recorded_run
from posekit.errors import DataError, OutputError, clip_message
from posekit.results import ResultsDir
from posekit.slam import SlamConfig


def _create(root: str, barrier, queue) -> None:
    barrier.wait()
    queue.put(str(ResultsDir.create(root, "race", stamp="same").path))


def test_two_processes_starting_at_once_get_two_folders(tmp_path):
    """20 trials of two processes creating a run folder with the same time stamp at the same moment."""
    ctx = multiprocessing.get_context("fork")
    for trial in range(20):
        root = tmp_path / f"t{trial}"
        barrier, queue = ctx.Barrier(2), ctx.Queue()
        procs = [ctx.Process(target=_create, args=(str(root), barrier, queue)) for _ in range(2)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(30)
        assert [p.exitcode for p in procs] == [0, 0], f"trial {trial}"
        paths = {queue.get(timeout=5) for _ in procs}
        assert paths == {str(root / "race" / "same"), str(root / "race" / "same-2")}
        for p in paths:
            assert json.loads((Path(p) / "status.json").read_text())["state"] == "running"


def test_a_folder_taken_between_check_and_mkdir_is_skipped(tmp_path, monkeypatch):
    """The race made deterministic: another process creates ``same`` after this one looked for it
    (``exists`` said no); the folder is claimed by ``mkdir`` alone, so this run takes ``same-2``."""
    (tmp_path / "race" / "same").mkdir(parents=True)
    real_exists = Path.exists
    monkeypatch.setattr(Path, "exists", lambda self, **kw: False if self.name == "same" else real_exists(self, **kw))
    assert ResultsDir.create(tmp_path, "race", stamp="same").path == tmp_path / "race" / "same-2"


def test_the_last_suffix_is_used_before_giving_up(tmp_path, monkeypatch):
    import posekit.results as results_module

    monkeypatch.setattr(results_module, "_MAX_SUFFIX", 3)
    made = [ResultsDir.create(tmp_path, "cmd", stamp="s").path.name for _ in range(3)]
    assert made == ["s", "s-2", "s-3"]
    with pytest.raises(OutputError, match="s and s-2 to s-3 already exist"):
        ResultsDir.create(tmp_path, "cmd", stamp="s")


def test_output_that_is_a_file_is_a_clear_error(tmp_path):
    a_file = tmp_path / "results.txt"
    a_file.write_text("not a folder")
    with pytest.raises(OutputError, match="results.txt: the results root must be a folder"):
        ResultsDir.create(a_file, "slam")
    with pytest.raises(OutputError, match="results.txt is a file"):
        ResultsDir.create(a_file / "sub", "slam")
    assert a_file.read_text() == "not a folder"


def _unwritable(tmp_path: Path) -> Path:
    """A folder this process cannot create anything in (a read-only one; as root, /sys)."""
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        return ro
    if not Path("/sys/kernel").is_dir():
        pytest.skip("running as root without /sys: no folder is read-only to this process")
    return Path("/sys")


def test_read_only_output_is_a_clear_error(tmp_path):
    root = _unwritable(tmp_path)
    with pytest.raises(OutputError, match="cannot create the results folder"):
        ResultsDir.create(root / "results", "slam")


def test_a_failed_run_is_marked_and_never_takes_over_latest(tmp_path):
    with recorded_run(tmp_path, "slam", SlamConfig()) as good:
        good.finish("complete")
    latest = tmp_path / "slam" / "latest"
    assert latest.resolve() == good.path.resolve()
    with pytest.raises(DataError), recorded_run(tmp_path, "slam", SlamConfig()) as bad:
        raise DataError("x" * 100_000)
    status = json.loads((bad.path / "status.json").read_text())
    assert status["state"] == "failed" and len(status["error"]) < 400  # the message, clipped
    assert latest.resolve() == good.path.resolve()
    with pytest.raises(KeyboardInterrupt), recorded_run(tmp_path, "slam", SlamConfig()) as stopped:
        raise KeyboardInterrupt
    assert json.loads((stopped.path / "status.json").read_text())["state"] == "interrupted"
    assert latest.resolve() == stopped.path.resolve()  # partial results of a stopped run are the latest
    with pytest.raises(ValueError, match="internal"), recorded_run(tmp_path, "slam", SlamConfig()) as crashed:
        raise ValueError("internal")
    assert json.loads((crashed.path / "status.json").read_text())["error"] == "ValueError: internal"
    assert latest.resolve() == stopped.path.resolve()


def test_clip_message_keeps_start_end_and_says_what_was_cut():
    text = "A" * 1000 + "END"
    clipped = clip_message(text, 300)
    assert len(clipped) < 360 and clipped.startswith("A" * 200) and clipped.endswith("END")
    assert "[703 characters left out]" in clipped  # 1003 - 225 - 75
    assert clip_message("short") == "short"


def test_finish_takes_the_known_states_only(tmp_path):
    from posekit.errors import ArgumentError
    from posekit.results import STATES

    run = ResultsDir.create(tmp_path, "sweep")
    with pytest.raises(ArgumentError, match="run state must be one of running, complete, incomplete"):
        run.finish("done")
    run.finish("incomplete", failed=2)  # a sweep whose ranking covers the trials that finished
    assert json.loads((run.path / "status.json").read_text())["failed"] == 2
    assert (tmp_path / "sweep" / "latest").resolve() == run.path.resolve()
    assert STATES == ("running", "complete", "incomplete", "interrupted", "failed")
