"""Batch speed-up (issue 11): training 64 models and evaluating 12 logs on 1 vs 2 workers.

* ``train``: the 8 LM-O meshes, each also under 7 scaled copies (0.7 … 1.3), 64 models written
  as PLY files to ``bench/out/batch/models``; ``posekit.batch.train_tasks.train_batch`` with the
  default views per task (20) and ``--views`` (default ``faces:1``: 80 views per model, the
  training default; four view tasks and one fusion task per model);
* ``slam``: the 12 Radish corrected logs, the first ``--scans`` scans each, one task per log.

Each case runs on the local process pool with 1 and 2 workers and, when Ray is installed, on a
private 2-CPU Ray cluster; the batch results of all runs must be identical.  The table gives
wall times, speed-up over 1 worker, per-task time (mean / max) and the data each task reads and
returns (for docs/scale.md).  The machine has 2 cores: run it on an otherwise idle machine.

Run::

    .venv/bin/python -m bench.batch                 # both cases
    .venv/bin/python -m bench.batch slam --scans 300
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from bench.harness import OUT_DIR, BenchTable, data_file
from posekit.batch import LocalExecutor, Task, run_batch
from posekit.batch.store import encode_value
from posekit.batch.train_tasks import train_batch
from posekit.config import config_to_dict
from posekit.recognition.database import _ARRAYS
from posekit.recognition.pipeline_config import TrainingConfig
from posekit.slam import SlamConfig

LMO = ["obj_000001", "obj_000005", "obj_000006", "obj_000008", "obj_000009", "obj_000010", "obj_000011",
       "obj_000012"]
SCALES = [1.0, 0.7, 0.8, 0.9, 1.1, 1.2, 1.3, 0.75]
RADISH = ["acapulco", "belgioioso", "csail", "edmonton", "fhw", "freiburg-079", "freiburg-101", "freiburg-campus",
          "infinite-corridor", "intel", "orebro", "seattle"]


def scaled_models(folder: Path) -> list[Path]:
    """64 PLY meshes (mm): every LM-O mesh at every scale in ``SCALES``."""
    from posekit.io.ply import read_ply_mesh, write_ply

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name in LMO:
        mesh = read_ply_mesh(data_file(f"objects/lmo/models/{name}.ply"), units="mm")
        for s in SCALES:
            p = folder / f"{name}_x{round(100 * s):03d}.ply"
            if not p.exists():
                write_ply(dataclasses.replace(mesh, vertices=np.asarray(mesh.vertices) * s), p)
            out.append(p)
    return out


def _executors(workers_list: list[int]):
    for w in workers_list:
        yield f"local x{w}", (lambda w=w: LocalExecutor(w))
    try:
        import ray  # noqa: F401
    except ModuleNotFoundError:
        return
    from posekit.batch.ray_executor import RayExecutor

    yield "ray x2", (lambda: RayExecutor(workers=2))


def _task_stats(outcomes) -> dict:
    t = np.array([o.seconds for o in outcomes])
    out_bytes = np.array([len(encode_value(o.value)) for o in outcomes])
    return {"tasks": len(t), "task_mean_s": float(t.mean()), "task_max_s": float(t.max()),
            "task_sum_s": float(t.sum()), "result_mean_kib": float(out_bytes.mean() / 1024),
            "result_total_mib": float(out_bytes.sum() / 2**20)}


def bench_train(table: BenchTable, views: str) -> None:
    models = scaled_models(OUT_DIR / "batch" / "models")
    kind, _, level = views.partition(":")
    cfg = dataclasses.replace(TrainingConfig(), units="mm", kind=kind, level=int(level))
    in_kib = float(np.mean([p.stat().st_size for p in models]) / 1024)
    base, ref = None, None
    for name, make in _executors([1, 2]):
        with make() as ex:
            t0 = time.perf_counter()
            tb = train_batch(models, ex, cfg, units="mm")
            wall = time.perf_counter() - t0
        assert tb.database is not None, tb.failed_models
        db = tb.database
        same = ref is None or all(np.array_equal(getattr(db, n), getattr(ref, n)) for n in _ARRAYS)
        ref = ref or db
        base = base or wall
        stats = _task_stats(tb.views.outcomes + tb.fuse.outcomes)
        table.add(f"train 64 models ({views})", f"posekit {name}", {"median_s": wall, "runs": 1},
                  speedup_vs_1_worker=base / wall, identical_to_first=bool(same), views=db.n_views,
                  model_file_mean_kib=in_kib, database_mib=None, **stats)
        print(f"train {name}: {wall:.1f} s, speed-up {base / wall:.2f}, identical {same}", flush=True)


def bench_slam(table: BenchTable, scans: int) -> None:
    """Input order on 1 and 2 workers, then 2 workers longest-first by the durations the 1-worker
    run recorded (what :class:`posekit.batch.history.TaskHistory` does between runs)."""
    import dataclasses as dc

    cfg = config_to_dict(SlamConfig())
    logs = [data_file(f"laser/radish_corrected/{n}-corrected.log.gz") for n in RADISH]
    tasks = [Task(f"log-{i:02d}", "posekit.batch.slam_tasks:eval_slam_task",
                  {"log": str(p), "reference": None, "config": cfg, "limit": scans}, label=str(p))
             for i, p in enumerate(logs)]
    base, ref, history = None, None, {}
    runs = [(name, make, "input order") for name, make in _executors([1, 2])]
    runs += [(name, make, "longest first (1-worker run's durations)") for name, make in _executors([2])]
    for name, make, order in runs:
        batch = tasks if order == "input order" else [dc.replace(t, cost=history[t.key]) for t in tasks]
        with make() as ex:
            t0 = time.perf_counter()
            rep = run_batch(ex, batch)
            wall = time.perf_counter() - t0
        assert rep.complete, rep.failure_records()
        if not history:
            history = {o.task.key: o.seconds for o in rep.outcomes}
        traj = [rep.values[t.key]["poses_xytheta"] for t in tasks]
        same = ref is None or all(np.array_equal(a, b) for a, b in zip(traj, ref))
        ref = ref or traj
        base = base or wall
        table.add(f"eval-slam 12 logs x {scans} scans", f"posekit {name}, {order}", {"median_s": wall, "runs": 1},
                  speedup_vs_1_worker=base / wall, identical_to_first=bool(same),
                  log_file_mean_kib=float(np.mean([p.stat().st_size for p in logs]) / 1024),
                  task_seconds={RADISH[int(o.task.key[4:])]: round(o.seconds, 2) for o in rep.outcomes},
                  **_task_stats(rep.outcomes))
        print(f"slam {name} ({order}): {wall:.1f} s, speed-up {base / wall:.2f}, identical {same}", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("parts", nargs="*", metavar="train|slam", help="cases to run (default both)")
    parser.add_argument("--views", default="faces:1", help="training views per model (default faces:1 = 80, the training default)")
    parser.add_argument("--scans", type=int, default=400, help="scans per log (default 400)")
    args = parser.parse_args()
    bad = sorted(set(args.parts) - {"train", "slam"})
    if bad:
        parser.error(f"unknown case(s) {bad}; choose train and/or slam")
    parts = args.parts or ["train", "slam"]
    name = "batch" if sorted(parts) == ["slam", "train"] else f"batch_{'_'.join(parts)}"
    table = BenchTable(name, description="batch speed-up on 1 vs 2 workers (local pool, Ray)")
    load0 = os.getloadavg()[0]
    for part in parts:
        if part == "train":
            bench_train(table, args.views)
        else:
            bench_slam(table, args.scans)
    for row in table.rows:
        row["load_1min_before"] = load0
        row["load_1min_after"] = os.getloadavg()[0]
        if " x2" in row["impl"]:
            row["passed"] = bool(row["speedup_vs_1_worker"] >= 1.7)
    table.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
