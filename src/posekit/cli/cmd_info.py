"""``posekit info FILE``: detect a file's format and summarise it."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from posekit.cli.common import add_from_argument, add_subcommand, console, progress_bar
from posekit.errors import UsageError

EXAMPLES = """\
  posekit info ../shared/data/laser/intel.clf.bz2
  posekit info ../shared/data/posegraph/manhattan_M3500/manhattanOlson3500_g2o.g2o
  posekit info scene.pcd --json
  posekit info --formats                         every format posekit reads or writes
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "info", help="detect a file's format and print a summary",
        description="Detect the format of FILE and print counts, fields, time span and bounds.",
        examples=EXAMPLES,
    )
    parser.add_argument("files", nargs="*", type=Path, metavar="FILE", help="files (or folders) to summarise")
    add_from_argument(parser, what="every FILE")
    parser.add_argument("--formats", action="store_true",
                        help="list the formats (the names --from and --to take) with what each reads and writes")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(func=run)


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.10g}" if abs(value) >= 1e5 else f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, dict):
        return ", ".join(f"{k}={_fmt(v)}" for k, v in value.items())
    return str(value)


def _print_formats(out, specs) -> None:
    from rich.table import Table

    table = Table(title="formats (--from / --to names)")
    for column in ("name", "reads", "writes", "description"):
        table.add_column(column)
    for spec in specs:
        table.add_row(spec.name, ", ".join(sorted(spec.readers)), ", ".join(sorted(spec.writers)), spec.description)
    out.print(table)


def run(args: argparse.Namespace) -> int:
    from rich.table import Table

    from posekit.apps import info as app

    out = console(product=True)  # the summary is what info makes: printed under -q too
    if args.formats:
        _print_formats(out, app.formats())
        return 0
    if not args.files:
        raise UsageError("posekit info: give FILE(s), or --formats")
    for path in args.files:
        with progress_bar(args, f"reading {path.name}", unit="B") as bar:
            s = app.summarize_file(path, args.fmt, bar)
        if args.json:
            out.print_json(json.dumps(s.to_jsonable()))
            continue
        table = Table(title=f"{path}  ({s.format.name}: {s.format.description})", show_header=False)
        table.add_column("field", style="bold")
        table.add_column("value")
        for key, value in s.summary.items():
            table.add_row(key, _fmt(value))
        out.print(table)
    return 0
