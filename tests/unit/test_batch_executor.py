"""Executors (local process pool, Ray, inline), the retry loop, worker deaths, task stores."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from posekit.batch import LocalExecutor, Task, TaskStore, make_executor, run_batch
from posekit.batch.executor import ExecutorError, InlineExecutor
from posekit.batch.history import TaskHistory
from posekit.batch.store import decode_value, encode_value, fingerprint
from posekit.errors import ConfigError, DataError

FN = "batch_task_fns"


def _moment_tasks(n: int) -> list[Task]:
    return [Task(f"m{i}", f"{FN}:moments", {"seed": i}, label=f"seed {i}") for i in range(n)]


def _strip(values: dict) -> dict:
    return {k: {kk: vv for kk, vv in v.items() if kk != "pid"} for k, v in values.items()}


def _same(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    for k, va in a.items():
        if va.keys() != b[k].keys():
            return False
        for f, x in va.items():
            y = b[k][f]
            if not (np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y):
                return False
    return True


def _kill_when_held(marker: Path, timeout: float = 60.0) -> threading.Thread:
    def killer():
        t0 = time.monotonic()
        while not (marker / "pid").exists():
            if time.monotonic() - t0 > timeout:
                return
            time.sleep(0.05)
        os.kill(int((marker / "pid").read_text()), signal.SIGKILL)

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    return th


@pytest.fixture(scope="module")
def local2():
    with LocalExecutor(2) as ex:
        yield ex


def test_store_round_trip_keeps_arrays_and_json(tmp_path):
    v = {"a": np.arange(6, dtype=np.int32).reshape(2, 3), "name": "x", "n": 3, "nested": {"f": 0.25, "l": [1, 2]}}
    back = decode_value(encode_value(v))
    assert back["a"].dtype == np.int32 and np.array_equal(back["a"], v["a"])
    assert back["name"] == "x" and back["n"] == 3 and back["nested"] == {"f": 0.25, "l": [1, 2]}
    with pytest.raises(DataError, match="without pickle"):
        encode_value({"o": np.array([{}], dtype=object)})
    store = TaskStore(tmp_path / "s", command="c", fingerprint="f1")
    store.save("k", v)
    assert store.has("k") and np.array_equal(store.load("k")["a"], v["a"])
    with pytest.raises(ConfigError, match="--resume"):
        TaskStore(tmp_path / "s", command="c", fingerprint="f1")
    with pytest.raises(ConfigError, match="mix"):
        TaskStore(tmp_path / "s", command="c", fingerprint="f2", resume=True)
    assert TaskStore(tmp_path / "s", command="c", fingerprint="f1", resume=True).has("k")
    assert fingerprint({"a": 1, "b": [1, 2]}) == fingerprint({"b": [1, 2], "a": 1}) != fingerprint({"a": 2})


def test_task_keys_and_functions_are_checked():
    with pytest.raises(ConfigError, match="file name"):
        Task("a/b", f"{FN}:moments")
    with pytest.raises(ConfigError, match="module:function"):
        Task("a", "moments")
    with pytest.raises(ConfigError, match="unique"):
        list(InlineExecutor().run([Task("a", f"{FN}:moments", {"seed": 1})] * 2))
    with pytest.raises(ConfigError, match="choose local, ray or inline"):
        make_executor("dask")


def test_local_pool_matches_inline_and_runs_in_other_processes(local2):
    tasks = _moment_tasks(6)
    local = run_batch(local2, tasks)
    inline = run_batch(InlineExecutor(), tasks)
    assert local.complete and list(local.values) == [t.key for t in tasks]
    assert _same(_strip(local.values), _strip(inline.values))
    assert {v["pid"] for v in local.values.values()} - {os.getpid()}  # really ran elsewhere
    x = np.random.default_rng(3).normal(size=(2000, 4))
    expected = np.linalg.eigh(x.T @ x / 2000)[0]
    np.testing.assert_allclose(local.values["m3"]["eigenvalues"], expected, rtol=1e-12)


def test_transient_failures_are_retried_and_bounded(local2, tmp_path):
    tasks = [Task("ok", f"{FN}:fail_until", {"marker_dir": str(tmp_path), "key": "ok", "failures": 2}),
             Task("never", f"{FN}:fail_until", {"marker_dir": str(tmp_path), "key": "never", "failures": 99}),
             Task("input", f"{FN}:bad_input", {"path": "missing.ply"}, label="missing.ply")]
    rep = run_batch(local2, tasks, retries=2)
    assert rep.values["ok"] == {"calls": 3}
    fails = {f.task.key: f for f in rep.failures}
    assert set(fails) == {"never", "input"}
    assert fails["never"].attempts == 3 and "transient failure 3" in fails["never"].error
    assert len(list(tmp_path.glob("never.*"))) == 3
    assert fails["input"].attempts == 1 and "missing.ply: model file not found" in fails["input"].error
    assert rep.failure_records()[0]["input"] in ("", "missing.ply")


def test_killed_local_worker_is_retried_and_batch_identical(local2, tmp_path):
    tasks = _moment_tasks(4) + [Task("held", f"{FN}:hold_once", {"marker_dir": str(tmp_path), "seed": 7})]
    killer = _kill_when_held(tmp_path)
    rep = run_batch(local2, tasks, retries=2)
    killer.join(5)
    assert rep.complete, rep.failure_records()
    held = next(o for o in rep.outcomes if o.task.key == "held")
    assert held.attempts == 2
    ref = run_batch(InlineExecutor(), _moment_tasks(4) + [Task("held", f"{FN}:moments", {"seed": 7})])
    assert _same(_strip(rep.values), _strip(ref.values))


def test_resume_skips_finished_tasks(local2, tmp_path):
    tasks = _moment_tasks(3)
    store = TaskStore(tmp_path / "w", command="t", fingerprint="x")
    first = run_batch(local2, tasks[:2], store=store)
    store = TaskStore(tmp_path / "w", command="t", fingerprint="x", resume=True)
    second = run_batch(local2, tasks, store=store)
    assert second.resumed == 2 and len(second.outcomes) == 1
    assert _same(_strip({k: second.values[k] for k in first.values}), _strip(first.values))


def test_ray_matches_local_and_survives_a_killed_worker(ray_cluster, local2, tmp_path):
    from posekit.batch.ray_executor import RayExecutor

    tasks = _moment_tasks(4) + [Task("held", f"{FN}:hold_once", {"marker_dir": str(tmp_path), "seed": 7})]
    with RayExecutor() as ex:
        assert ex.workers == 2
        killer = _kill_when_held(tmp_path)
        rep = run_batch(ex, tasks, retries=2)
        killer.join(5)
        shared = ex.put(np.arange(5))
        probe = run_batch(ex, [Task("fail", f"{FN}:bad_input", {"path": "gone.ply"})])
    assert rep.complete, rep.failure_records()
    assert next(o for o in rep.outcomes if o.task.key == "held").attempts == 2
    ref = run_batch(local2, _moment_tasks(4) + [Task("held", f"{FN}:moments", {"seed": 7})])
    assert _same(_strip(rep.values), _strip(ref.values))
    assert type(shared).__name__ == "ObjectRef"
    assert probe.failures[0].attempts == 1 and "gone.ply" in probe.failures[0].error


def test_unreachable_ray_address_is_a_clear_error():
    pytest.importorskip("ray", reason="the Ray executor needs the [ray] extra")
    import socket

    from posekit.batch.ray_executor import check_reachable

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(ExecutorError, match=f"cannot reach the Ray cluster at 127.0.0.1:{port}"):
        check_reachable(f"127.0.0.1:{port}")
    assert time.monotonic() - t0 < 5
    with pytest.raises(ExecutorError, match="expected auto, HOST:PORT"):
        check_reachable("nonsense")


def test_known_costs_start_longest_first_and_history_round_trips(tmp_path):
    tasks = [Task(f"m{i}", f"{FN}:moments", {"seed": i}, cost=c) for i, c in enumerate([1.0, 5.0, None, 3.0])]
    order = [o.task.key for o in InlineExecutor().run(tasks)]
    assert order == ["m2", "m1", "m3", "m0"]  # unknown cost first, then longest first
    plain = [o.task.key for o in InlineExecutor().run([Task(t.key, t.fn, t.kwargs) for t in tasks])]
    assert plain == ["m0", "m1", "m2", "m3"]  # no costs: input order
    rep = run_batch(InlineExecutor(), [Task(t.key, t.fn, t.kwargs) for t in tasks])
    assert list(rep.values) == ["m0", "m1", "m2", "m3"]  # values always in task order
    hist = TaskHistory(tmp_path / "h" / "task-seconds.json", scope="s1")
    hist.record(rep.outcomes)
    again = TaskHistory(tmp_path / "h" / "task-seconds.json", scope="s1")
    costed = again.with_costs(tasks)
    assert all(c.cost == pytest.approx(o.seconds, abs=1e-4) for c, o in zip(costed, rep.outcomes))
    assert all(t.cost is None for t in TaskHistory(again.path, scope="other").with_costs(
        [Task(t.key, t.fn, t.kwargs) for t in tasks]))
    again.path.write_text("{not json")
    assert TaskHistory(again.path).seconds == {}  # a damaged history only loses the order


def test_store_without_a_finished_task_needs_no_resume(tmp_path):
    """A batch refused at its start (no cluster, a bad input) leaves a store with no finished task:
    the corrected rerun takes the folder over without --resume; one with a finished task does not."""
    TaskStore(tmp_path / "s", command="c", fingerprint="f1").write_failures(
        [{"key": "k", "input": "x", "function": "f", "attempts": 1, "error": "no cluster"}])
    store = TaskStore(tmp_path / "s", command="c", fingerprint="f2")  # other settings, nothing finished
    assert not store.has("k")
    store.save("k", {"a": np.zeros(2)})
    with pytest.raises(ConfigError, match="--resume"):
        TaskStore(tmp_path / "s", command="c", fingerprint="f2")


def test_store_never_takes_over_an_unrelated_folder(tmp_path):
    """A non-empty folder without a finished task is taken over only when it is a batch folder of
    the same command; its files are left untouched otherwise."""
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="no batch.json"):
        TaskStore(other, command="c", fingerprint="f1")
    (other / "batch.json").write_text('{"command": "sweep", "fingerprint": "z"}')
    with pytest.raises(ConfigError, match="not of `c`"):
        TaskStore(other, command="c", fingerprint="f1")
    assert (other / "batch.json").read_text() == '{"command": "sweep", "fingerprint": "z"}'
    (other / "batch.json").write_text("[1]")
    with pytest.raises(ConfigError, match="batch.json:1"):
        TaskStore(other, command="c", fingerprint="f1")
    TaskStore(tmp_path / "empty", command="c", fingerprint="f1")  # a new folder
    (tmp_path / "bare").mkdir()
    assert TaskStore(tmp_path / "bare", command="c", fingerprint="f1").root == tmp_path / "bare"


_PARENT = """
import sys
sys.path.insert(0, {tests!r})
from posekit.batch import LocalExecutor, Task
with LocalExecutor(1) as ex:
    list(ex.run([Task("h", "batch_task_fns:hold_once", {{"marker_dir": {marker!r}, "seed": 0, "seconds": 120.0}})]))
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as fh:  # a zombie has ended its work
        return fh.read().rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to tell a zombie from a worker")
def test_workers_ignore_ctrl_c_and_end_when_their_parent_is_killed(tmp_path):
    """Ctrl-C reaches the whole process group: a worker ignores it (the parent stops the pool, no
    worker traceback); SIGKILL of the parent (which can run no clean-up) still ends its workers."""
    import subprocess
    import sys

    marker = tmp_path / "m"
    code = _PARENT.format(tests=str(Path(__file__).resolve().parents[1]), marker=str(marker))
    parent = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (marker / "pid").exists():
            assert parent.poll() is None and time.monotonic() < deadline, parent.stderr.read() if parent.stderr else ""
            time.sleep(0.05)
        worker = int((marker / "pid").read_text())
        os.kill(worker, signal.SIGINT)
        time.sleep(1.0)
        assert _alive(worker), "a worker must ignore Ctrl-C (its parent ends it)"
        parent.kill()
        parent.wait(10)
        deadline = time.monotonic() + 10
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(worker), "the worker outlived its SIGKILLed parent"
    finally:
        if parent.poll() is None:
            parent.kill()
