"""``posekit train MODELS... -o DB``: render training views of object models into a database."""

from __future__ import annotations

import argparse
from pathlib import Path

from posekit.cli.batch_options import (
    BatchProgress,
    add_executor_arguments,
    executor_from_args,
    print_failures,
)
from posekit.cli.common import add_subcommand, console

EXAMPLES = """\
  posekit train milk.pcd -o milk.db.npz
  posekit train obj_000001.ply obj_000005.ply --units mm -o lmo.db.npz --views faces:1
  posekit train *.ply -o db.npz --views vertices:2 --drop-nadir      # the design's 161 views
  posekit train models/ --units mm -o db.npz --executor ray --address auto  # on a Ray cluster
Each model's views are rendered in batches (--views-per-task) as independent tasks on a process
pool (default) or a Ray cluster; finished tasks are kept in DB.parts/ until the database is
written, so an interrupted or partly failed run continues with --resume.
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "train", help="train the recognition database from meshes / point models",
        description="Render partial views of each model (PLY/OBJ/STL mesh or PCD point model) by a virtual "
                    "depth camera on a subdivided icosahedron, compute VFH, ESF and CRH per view and write a "
                    "versioned .npz database (no pickle).",
        examples=EXAMPLES,
    )
    parser.add_argument("models", nargs="+", type=Path, metavar="MODEL|FOLDER",
                        help="model files (.ply .obj .stl .off .pcd), folders of them, or .txt lists of them")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="DB", help="database file (.npz)")
    parser.add_argument("--units", choices=["auto", "m", "cm", "mm"], default=None,
                        help="model units (default: from the file, else auto: mm when larger than 5 units)")
    parser.add_argument("--views", default=None, metavar="KIND:LEVEL",
                        help="viewpoints, e.g. faces:1 (80, default) or vertices:2 (162)")
    parser.add_argument("--drop-nadir", action="store_true", help="drop the view from straight below")
    parser.add_argument("--config", type=Path, metavar="YAML", help="TrainingConfig settings")
    parser.add_argument("--views-per-task", type=int, default=20, metavar="N", help="views per task (default 20)")
    parser.add_argument("--quiet", action="store_true")
    add_executor_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import shutil
    import time

    from posekit.batch.train_tasks import collect_models, train_batch
    from posekit.config import load_config
    from posekit.errors import ConfigError
    from posekit.recognition.database import save_database
    from posekit.recognition.pipeline_config import TrainingConfig

    cfg = load_config(TrainingConfig, args.config)
    if args.units:
        cfg = dataclasses.replace(cfg, units=args.units)
    if args.views:
        kind, _, level = args.views.partition(":")
        if kind not in ("faces", "vertices") or not level.isdigit():
            raise ConfigError(f"--views expects faces:L or vertices:L, got {args.views!r}")
        cfg = dataclasses.replace(cfg, kind=kind, level=int(level))
    if args.drop_nadir:
        cfg = dataclasses.replace(cfg, drop_nadir=True)
    explicit = None if cfg.units == "auto" else cfg.units
    models = collect_models(args.models)
    parts = args.output.with_name(args.output.name + ".parts")
    out = console()
    t0 = time.perf_counter()
    with executor_from_args(args) as executor, BatchProgress(args) as bar:
        tb = train_batch(models, executor, cfg, units=explicit, views_per_task=args.views_per_task,
                         store_root=parts, resume=args.resume, retries=args.retries, on_update=bar)
    if tb.database is None:
        print_failures(out, tb.views.failure_records() + tb.fuse.failure_records(), parts)
        out.print(f"[bold red]{len(tb.failed_models)} of {len(models)} model(s) failed; {args.output} not written")
        return 1
    save_database(tb.database, args.output)
    shutil.rmtree(parts, ignore_errors=True)
    db = tb.database
    for o in db.objects:
        out.print(f"{o['name']}: {o['n_views']} views, units {o['units']}, diameter {o['diameter_m']:.3f} m")
    resumed = tb.views.resumed + tb.fuse.resumed
    out.print(f"wrote {args.output} ({db.n_views} views of {len(db.objects)} models, "
              f"{len(tb.views.values) + len(tb.fuse.values)} tasks on {executor.name} x{executor.workers}"
              f"{f', {resumed} resumed' if resumed else ''}, {time.perf_counter() - t0:.1f} s)")
    return 0
