"""``posekit train MODELS... --write DB``: render training views of object models into a database;
the job is :func:`posekit.batch.train.run_train`."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from posekit.cli.batch_options import (
    BatchProgress,
    add_executor_arguments,
    executor_from_args,
    print_failures,
)
from posekit.cli.common import (
    add_allow_outside_argument,
    add_settings_arguments,
    add_subcommand,
    add_write_argument,
    console,
    load_settings,
    positive_int,
)
from posekit.errors import ConfigError

EXAMPLES = """\
  posekit train milk.pcd --write milk.db.npz
  posekit train obj_000001.ply obj_000005.ply --units mm --write lmo.db.npz --views faces:1
  posekit train *.ply --write db.npz --views vertices:2 --drop-nadir      # the design's 161 views
  posekit train models/ --units mm --write db.npz --executor ray --address auto  # on a Ray cluster
  posekit train milk.pcd --write milk.db.npz --config training.yaml --set esf_samples=5000
Each model's views are rendered in batches (--views-per-task) as independent tasks on a process
pool (default) or a Ray cluster; finished tasks are kept in DB.parts/ until the database is
written, so an interrupted or partly failed run continues with --resume.
"""


def register(subparsers) -> None:
    """Add ``posekit train`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "train", help="train the recognition database from meshes / point models",
        description="Render partial views of each model (PLY/OBJ/STL mesh or PCD point model) by a virtual "
                    "depth camera on a subdivided icosahedron, compute VFH, ESF and CRH per view and write a "
                    "versioned .npz database (no pickle).",
        examples=EXAMPLES,
    )
    parser.add_argument("models", nargs="+", type=Path, metavar="MODEL|FOLDER",
                        help="model files (.ply .obj .stl .off .pcd), folders of them, or .txt lists of them")
    add_write_argument(parser, what="the database", required=True,
                       help="write the database to FILE (.npz; required: it is what train makes)")
    parser.add_argument("--units", choices=["auto", "m", "cm", "mm"], default=None,
                        help="model units (default: from the file, else auto: mm when larger than 5 units)")
    parser.add_argument("--views", default=None, metavar="KIND:LEVEL",
                        help="viewpoints, e.g. faces:1 (80, default) or vertices:2 (162)")
    parser.add_argument("--drop-nadir", action="store_const", const=True, default=None,
                        help="drop the view from straight below")
    add_settings_arguments(parser, config_help="TrainingConfig settings (YAML)", set_example="level=2")
    add_allow_outside_argument(parser, what="a .txt model list")
    parser.add_argument("--views-per-task", type=positive_int, default=20, metavar="N", help="views per task (default 20)")
    add_executor_arguments(parser)
    parser.set_defaults(func=run)


def _views(text: str | None) -> dict[str, Any]:
    """``--views KIND:LEVEL`` as the settings ``kind`` and ``level`` (none when not given)."""
    if text is None:
        return {}
    kind, _, level = text.partition(":")
    if kind not in ("faces", "vertices") or not level.isdigit():
        raise ConfigError(f"--views expects faces:L or vertices:L, got {text!r}")
    return {"kind": kind, "level": int(level)}


def run(args: argparse.Namespace) -> int:
    """Train and write the database; print each model's views and where the tasks ran."""
    from posekit.batch import train as app

    settings = load_settings(app.TrainingConfig, args, {"units": args.units, **_views(args.views),
                                                        "drop_nadir": args.drop_nadir})
    out = console()
    try:
        with executor_from_args(args) as executor, BatchProgress(args) as bar:
            s = app.run_train(settings, models=args.models, write=args.write, views_per_task=args.views_per_task,
                              executor=executor, retries=args.retries, resume=args.resume, on_update=bar,
                              allow_outside=args.allow_outside)
    except app.TrainFailed as exc:
        print_failures(out, exc.failures, exc.work,
                       f"{len(exc.failed_models)} of {exc.models} model(s) failed; {args.write} not written")
        return 1
    for o in s.database.objects:
        out.print(f"{o['name']}: {o['n_views']} views, units {o['units']}, diameter {o['diameter_m']:.3f} m")
    out.print(f"wrote {s.results} ({s.database.n_views} views of {len(s.database.objects)} models, "
              f"{s.tasks} tasks on {s.executor}{f', {s.resumed} resumed' if s.resumed else ''}, {s.seconds:.1f} s)")
    return 0
