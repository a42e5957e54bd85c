"""``posekit eval-recognition MODELS... --db DB``: the design's tilt experiment on synthetic scenes
and recorded scenes scored on their truth; the job is
:func:`posekit.batch.eval_recognition.run_eval_recognition`."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from posekit.cli.batch_options import (
    BatchProgress,
    add_executor_arguments,
    executor_from_args,
    print_failures,
)
from posekit.cli.common import (
    add_output_argument,
    add_settings_arguments,
    add_subcommand,
    add_truth_argument,
    console,
    finite_float,
    load_settings,
    non_negative_int,
    positive_int,
)
from posekit.cli.table_fit import short_names
from posekit.errors import UsageError

if TYPE_CHECKING:
    from rich.console import Console

    from posekit.recognition.evaluate import EvaluationResult

EXAMPLES = """\
  posekit eval-recognition obj_000001.ply obj_000005.ply --units mm --db lmo.db.npz
  posekit eval-recognition *.ply --units mm --db lmo.db.npz --config pipeline.yaml --tilts -45 0 15
  posekit eval-recognition *.ply --units mm --db lmo.db.npz --repeats 4 --executor ray --address auto
  posekit eval-recognition milk.pcd --db milk.db.npz --scene milk_cartoon_all_small_clorox.pcd --truth milk_truth.yaml
The models are placed on a table, rendered at each camera tilt with structured-light noise,
recognised, and scored: confusion matrix (rows truth, columns prediction) and ADD / MSE.
A recorded --scene is scored on its --truth (the k-th --truth belongs to the k-th --scene).
The scenes (tilts x repeats, each repeat with its own noise) are independent tasks on a process
pool (default) or a Ray cluster; --resume continues an interrupted evaluation.  The run folder
DIR/eval-recognition/<time>/ holds evaluation.json, config.yml and metrics.json.
"""


def register(subparsers) -> None:
    """Add ``posekit eval-recognition`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "eval-recognition", help="confusion matrix and pose errors on synthetic tilt scenes",
        description="Evaluate a trained database on generated table scenes at the design's camera tilts "
                    "(-45, -30, -15, 0, 15 deg): confusion matrix, ADD (correct below 0.1 x diameter), MSE.",
        examples=EXAMPLES,
    )
    parser.add_argument("models", nargs="+", type=Path, metavar="MODEL", help="the meshes the database was trained on")
    parser.add_argument("--db", type=Path, required=True, metavar="DB", help="database from 'posekit train'")
    parser.add_argument("--units", choices=["m", "cm", "mm"], default=None, help="model units (default from file)")
    add_settings_arguments(parser, config_help="RecognitionConfig settings (YAML; the config.yml of an earlier run)",
                           set_example="matching.descriptor=vfh")
    parser.add_argument("--tilts", type=finite_float, nargs="+", default=None, metavar="DEG",
                        help="camera tilts of the generated scenes (default -45 -30 -15 0 15; none with --scene)")
    parser.add_argument("--scene", type=Path, action="append", default=[], metavar="CLOUD",
                        help="a recorded scene (PCD/PLY, camera frame, m) to score on its --truth (repeatable)")
    add_truth_argument(parser, repeatable=True,
                       help="ground truth of a --scene: YAML object name -> 4x4 T_camera_object in metres")
    parser.add_argument("--repeats", type=positive_int, default=1, metavar="N", help="scenes per tilt (default 1)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="noise seed of the generated scenes")
    add_output_argument(parser)
    add_executor_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate, then print the confusion matrix, the pose errors and where the results are."""
    from posekit.batch import eval_recognition as app

    if len(args.truth) != len(args.scene):
        raise UsageError(f"--truth given {len(args.truth)} time(s) for {len(args.scene)} --scene(s): the k-th "
                         "--truth belongs to the k-th --scene, so give one per --scene")
    settings = load_settings(app.RecognitionConfig, args)
    out = console()
    try:
        with executor_from_args(args) as executor, BatchProgress(args) as bar:
            s = app.run_eval_recognition(settings, models=args.models, db=args.db, units=args.units,
                                         tilts=args.tilts, scenes=args.scene, truth=args.truth,
                                         repeats=args.repeats, seed=args.seed, output=args.output,
                                         executor=executor, retries=args.retries, resume=args.resume,
                                         on_update=lambda status: bar("scenes", status))
    except app.EvalRecognitionFailed as exc:
        print_failures(out, exc.failures, exc.work,
                       f"{len(exc.failures)} of {exc.tasks} scene(s) failed; no evaluation written")
        return 1
    _print_tables(out, s.names, s.evaluation)
    ev, n = s.evaluation, s.evaluation.n_scenes_objects
    out.print(f"correct {ev.n_correct}/{n}, ADD-0.1d {ev.n_add_ok}/{n}, ADI-0.1d {ev.n_adi_ok}/{n}; "
              f"results in {s.results}")
    return 0


def _print_tables(out: Console, names: list[str], ev: EvaluationResult) -> None:
    """The confusion matrix (rows: truth) and the pose errors of the correct detections."""
    import numpy as np
    from rich import box
    from rich.table import Table

    # short unique names (the common head and tail dropped, then head…tail) so that the matrix
    # fits the terminal (80 columns and up); the full names are in evaluation.json and report.md
    k = len(names)
    # columns: truth + k names + missed, 3 characters between two (SIMPLE_HEAD), 2 at the edges
    short = short_names(names, max(4, min(24, (out.width - 3 * (k + 1) - 2 - len("missed")) // (k + 1))))
    cols = [*names, "missed"]
    table = Table(title="confusion (rows: truth, columns: prediction)", box=box.SIMPLE_HEAD, padding=(0, 1),
                  pad_edge=False)
    table.add_column("truth", no_wrap=True, overflow="ellipsis")
    for c in [*short, "missed"]:
        table.add_column(c, justify="right", no_wrap=True)
    for n, s in zip(names, short):
        table.add_row(s, *[str(ev.confusion[n].get(c, 0)) for c in cols])
    out.print(table)
    if short != names:
        out.print("objects: " + ", ".join(f"{s} = {n}" for s, n in zip(short, names)))
    pose = Table(title="pose errors of correct detections (mean ADD, ADI in mm; MSE in m²)", box=box.SIMPLE_HEAD,
                 padding=(0, 1), pad_edge=False)
    pose.add_column("object", no_wrap=True, overflow="ellipsis")
    for c in ("correct", "ADD", "ADD<0.1d", "ADI", "ADI<0.1d", "MSE"):
        pose.add_column(c, justify="right", no_wrap=True)
    for n, s in zip(names, short):
        pose.add_row(s, str(ev.confusion[n].get(n, 0)),
                     f"{1e3 * np.mean(ev.add[n]):.2f}" if ev.add[n] else "-", str(ev.add_ok[n]),
                     f"{1e3 * np.mean(ev.adi[n]):.2f}" if ev.adi[n] else "-", str(ev.adi_ok[n]),
                     f"{np.mean(ev.mse[n]):.2e}" if ev.mse[n] else "-")
    out.print(pose)
