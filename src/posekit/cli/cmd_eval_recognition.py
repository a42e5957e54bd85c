"""``posekit eval-recognition MODELS... --db DB``: the design's tilt experiment on synthetic scenes."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.batch_options import add_executor_arguments, print_failures, run_command_tasks, work_folder
from posekit.cli.common import add_subcommand, console

EXAMPLES = """\
  posekit eval-recognition obj_000001.ply obj_000005.ply --units mm --db lmo.db.npz
  posekit eval-recognition *.ply --units mm --db lmo.db.npz --config pipeline.yaml --tilts -45 0 15
  posekit eval-recognition *.ply --units mm --db lmo.db.npz --repeats 4 --executor ray --address auto
  posekit eval-recognition milk.pcd --db milk.db.npz --scene milk_cartoon_all_small_clorox.pcd=milk_truth.yaml
The models are placed on a table, rendered at each camera tilt with structured-light noise,
recognised, and scored: confusion matrix (rows truth, columns prediction) and ADD / MSE.
The scenes (tilts x repeats, each repeat with its own noise) are independent tasks on a process
pool (default) or a Ray cluster; --resume continues an interrupted evaluation.
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "eval-recognition", help="confusion matrix and pose errors on synthetic tilt scenes",
        description="Evaluate a trained database on generated table scenes at the design's camera tilts "
                    "(-45, -30, -15, 0, 15 deg): confusion matrix, ADD (correct below 0.1 x diameter), MSE.",
        examples=EXAMPLES,
    )
    parser.add_argument("models", nargs="+", type=Path, metavar="MODEL", help="the meshes the database was trained on")
    parser.add_argument("--db", type=Path, required=True, metavar="DB")
    parser.add_argument("--units", choices=["m", "cm", "mm"], default=None, help="model units (default from file)")
    parser.add_argument("--config", type=Path, metavar="YAML", help="RecognitionConfig settings")
    parser.add_argument("--tilts", type=float, nargs="+", default=None, metavar="DEG",
                        help="camera tilts of the generated scenes (default -45 -30 -15 0 15; none with --scene)")
    parser.add_argument("--scene", action="append", default=[], metavar="CLOUD=TRUTH.yaml",
                        help="a recorded scene (PCD/PLY) and its ground truth: YAML object name -> 4x4 "
                             "T_camera_object in metres (repeatable)")
    parser.add_argument("--repeats", type=int, default=1, metavar="N", help="scenes per tilt (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="noise seed of the scenes")
    parser.add_argument("--out", type=Path, default=Path("results"), metavar="DIR", help="results root")
    parser.add_argument("--quiet", action="store_true")
    add_executor_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import shutil

    import numpy as np
    from rich.table import Table

    from posekit.batch import Task
    from posekit.batch.recognition_tasks import load_eval_meshes, read_truth
    from posekit.batch.store import file_identity, fingerprint
    from posekit.config import config_to_dict, load_config
    from posekit.errors import DataError
    from posekit.recognition.database import load_database
    from posekit.recognition.evaluate import merge_scene_scores
    from posekit.recognition.pipeline_config import RecognitionConfig
    from posekit.results import ResultsDir

    cfg = load_config(RecognitionConfig, args.config)
    if args.repeats < 1:
        raise DataError(f"--repeats must be >= 1, got {args.repeats}")
    db = load_database(args.db)
    models = [str(p.absolute()) for p in args.models]  # absolute: workers may run elsewhere
    tilts = args.tilts if args.tilts is not None else ([] if args.scene else [-45, -30, -15, 0, 15])
    # fail fast on a bad model or truth file before any task runs
    meshes = load_eval_meshes(models, db, args.units, points_ok=not tilts)
    recorded = []
    for item in args.scene:
        cloud, sep, truth = item.partition("=")
        if not sep or not cloud or not truth:
            raise DataError(f"--scene {item!r}: expected CLOUD=TRUTH.yaml")
        read_truth(truth)
        recorded.append((Path(cloud).absolute(), Path(truth).absolute()))
    scenes = [t for t in tilts for _ in range(args.repeats)]
    settings = {"db": file_identity(args.db), "models": [file_identity(p) for p in args.models], "units": args.units,
                "config": config_to_dict(cfg), "seed": args.seed}
    fp = fingerprint(settings)
    work = work_folder(args, "eval-recognition", fp)
    tasks = [Task(f"scene-{k:04d}-tilt{tilt:+.1f}", "posekit.batch.recognition_tasks:eval_scene_task",
                  {"db": str(args.db.absolute()), "models": models, "units": args.units, "config": config_to_dict(cfg),
                   "tilt": float(tilt), "index": k, "seed": args.seed}, label=f"tilt {tilt:g} deg, scene {k}")
             for k, tilt in enumerate(scenes)]
    tasks += [Task(f"recorded-{k:04d}-{fingerprint([file_identity(c), file_identity(t)])[:8]}",
                   "posekit.batch.recognition_tasks:eval_recorded_scene_task",
                   {"db": str(args.db.absolute()), "models": models, "units": args.units,
                    "config": config_to_dict(cfg), "scene": str(c), "truth": str(t)}, label=str(c))
              for k, (c, t) in enumerate(recorded)]
    report, _ = run_command_tasks(args, "eval-recognition", tasks, fingerprint=fp, stage="scenes")
    out = console()
    if not report.complete:
        print_failures(out, report.failure_records(), work)
        out.print(f"[bold red]{len(report.failures)} of {len(tasks)} scene(s) failed; no evaluation written")
        return 1
    ev = merge_scene_scores(list(meshes), [report.values[t.key] for t in tasks])
    names = list(meshes)
    cols = [*names, "missed"]
    table = Table(title="confusion (rows: truth)")
    table.add_column("truth")
    for c in cols:
        table.add_column(c)
    for n in names:
        table.add_row(n, *[str(ev.confusion[n].get(c, 0)) for c in cols])
    out.print(table)
    pose = Table(title="pose errors of correct detections")
    for c in ("object", "correct", "ADD mean (mm)", "ADD<0.1d", "ADI mean (mm)", "ADI<0.1d", "MSE mean (m²)"):
        pose.add_column(c)
    for n in names:
        pose.add_row(n, str(ev.confusion[n].get(n, 0)),
                     f"{1e3 * np.mean(ev.add[n]):.2f}" if ev.add[n] else "-", str(ev.add_ok[n]),
                     f"{1e3 * np.mean(ev.adi[n]):.2f}" if ev.adi[n] else "-", str(ev.adi_ok[n]),
                     f"{np.mean(ev.mse[n]):.2e}" if ev.mse[n] else "-")
    out.print(pose)
    res = ResultsDir.create(args.out, "eval-recognition")
    res.write_config(cfg)
    res.write_json("evaluation.json", {"tilts": tilts, "recorded_scenes": [str(c) for c, _ in recorded], "repeats": args.repeats, "seed": args.seed,
                                       "scenes": len(tasks), "correct": ev.n_correct,
                                       "objects_scored": ev.n_scenes_objects,
                                       "correct_fraction": ev.n_correct / max(ev.n_scenes_objects, 1),
                                       "add_ok_fraction": ev.n_add_ok / max(ev.n_scenes_objects, 1), "confusion": ev.confusion, "add_m": ev.add,
                                       "mse_m2": ev.mse, "add_ok": ev.add_ok, "adi_m": ev.adi, "adi_ok": ev.adi_ok,
                                       "times_s": ev.times})
    res.finish()
    shutil.rmtree(work, ignore_errors=True)
    out.print(f"correct {ev.n_correct}/{ev.n_scenes_objects}, ADD-0.1d {ev.n_add_ok}/{ev.n_scenes_objects}, "
              f"ADI-0.1d {ev.n_adi_ok}/{ev.n_scenes_objects}; "
              f"results in {res.path}")
    return 0
