"""The one grammar of every ``posekit`` subcommand, and the helpers the commands share.

Every subcommand is made by :func:`add_subcommand` (help, description, examples; ``-q/-v`` accepted
after the command name as well as before it) and takes its options from the ``add_*_argument``
helpers here, so one option is spelled one way everywhere:

========================  ==========================================================================
``-o/--output DIR``       the results root (default ``results``); the run goes to ``DIR/<command>/<time>``
``--write FILE``          the one file a command also writes where the user wants it
``--config YAML``         the command's settings file (the ``config.yml`` of an earlier run)
``--set KEY=VALUE``       one setting, repeatable, applied after ``--config``
``--no-plot``             skip the figures
``--truth FILE``          ground truth (repeatable on batch commands: the k-th belongs to the k-th input)
``--from FORMAT``         skip format detection; FORMAT is a name of ``posekit info --formats``
========================  ==========================================================================
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from pathlib import Path
from typing import Any, TypeVar

import yaml

from posekit.config import load_config, override
from posekit.errors import ConfigError
from posekit.util.progress import Progress, RichProgress

__all__ = [
    "add_allow_outside_argument",
    "add_from_argument",
    "add_log_arguments",
    "add_output_argument",
    "add_plot_argument",
    "add_rerun_arguments",
    "add_settings_arguments",
    "add_subcommand",
    "add_truth_argument",
    "add_write_argument",
    "bars",
    "console",
    "finite_float",
    "load_settings",
    "non_negative_float",
    "non_negative_int",
    "positive_float",
    "positive_int",
    "probability",
    "progress_bar",
    "show_in_rerun",
]

C = TypeVar("C")


# ---------------------------------------------------------------------------------------------
# argparse ``type=`` functions: a number out of its range (NaN, a negative count, a zero size) is a
# usage error (exit 2) naming the option, not a run that fails later or "succeeds" on nonsense.
def _echo(text: str) -> str:
    """The user's text as quoted in a message: at most 40 characters of it."""
    return repr(text if len(text) <= 40 else text[:40] + "…")


def finite_float(text: str) -> float:
    """A finite real number (``nan``, ``inf`` refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {_echo(text)}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {_echo(text)}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (a size, a distance, a duration, a scale)."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {_echo(text)}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (a weight, a tolerance)."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {_echo(text)}")
    return value


def probability(text: str) -> float:
    """A probability: a number in [0, 1]."""
    value = finite_float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {_echo(text)}")
    return value


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {_echo(text)}") from None


def non_negative_int(text: str) -> int:
    """A whole number >= 0 (scans to skip, retries, a seed)."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {_echo(text)}")
    return value


def positive_int(text: str) -> int:
    """A whole number >= 1 (a limit, a count of workers, of words, of views)."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {_echo(text)}")
    return value


def progress_bar(args: argparse.Namespace, description: str, unit: str = "") -> RichProgress:
    """A progress bar that respects ``--quiet`` and is hidden when stderr is not a terminal."""
    enabled = (not getattr(args, "quiet", False)) and sys.stderr.isatty()
    return RichProgress(description, enabled=enabled, unit=unit)


def bars(args: argparse.Namespace):
    """The progress factory a job takes (:class:`posekit.apps.run_folder.ProgressFactory`)."""

    def factory(description: str, unit: str = "") -> contextlib.AbstractContextManager[Progress]:
        return progress_bar(args, description, unit)

    return factory


def add_verbosity_arguments(parser: argparse.ArgumentParser, *, default: Any = argparse.SUPPRESS) -> None:
    """``-q/--quiet`` and ``-v/--verbose``.  On a subcommand the defaults are suppressed, so the
    global value (given before the command name) is kept unless the flag is given again after it."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-q", "--quiet", action="store_true",
                       default=False if default is not argparse.SUPPRESS else default,
                       help="only errors; no progress bars")
    group.add_argument("-v", "--verbose", action="count",
                       default=0 if default is not argparse.SUPPRESS else default,
                       help="more log output (-vv: debug)")


def add_subcommand(subparsers, name: str, *, help: str, description: str, examples: str) -> argparse.ArgumentParser:
    """Add a subparser with the house layout: one-line help, description, examples epilog, -q/-v."""
    parser = subparsers.add_parser(
        name,
        help=help,
        description=description,
        epilog="examples:\n" + examples,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_verbosity_arguments(parser)
    return parser


def add_output_argument(parser: argparse.ArgumentParser) -> None:
    """``-o/--output DIR``: the results root."""
    parser.add_argument("-o", "--output", type=Path, default=Path("results"), metavar="DIR",
                        help="results root (default ./results); the run goes to DIR/<command>/<time>/")


def add_write_argument(parser: argparse.ArgumentParser, *, what: str, required: bool = False,
                       help: str | None = None) -> None:
    """``--write FILE``: the one file the command writes where the user wants it."""
    parser.add_argument("--write", type=Path, default=None, metavar="FILE", required=required,
                        help=help or f"also write {what} to FILE")


def add_plot_argument(parser: argparse.ArgumentParser, *, what: str = "the figures") -> None:
    """``--no-plot``: skip the figures (``args.plot`` is False)."""
    parser.add_argument("--no-plot", dest="plot", action="store_false", help=f"skip {what}")


def add_truth_argument(parser: argparse.ArgumentParser, *, help: str, repeatable: bool = False,
                       required: bool = False) -> None:
    """``--truth FILE``: ground truth; on a batch command repeatable, paired in order with the inputs;
    ``required``: the command refuses to run without one."""
    if repeatable:
        parser.add_argument("--truth", type=Path, action="append", default=[], metavar="FILE", required=required,
                            help=help + " (repeatable: the k-th --truth belongs to the k-th input)")
    else:
        parser.add_argument("--truth", type=Path, default=None, metavar="FILE", required=required, help=help)


def add_from_argument(parser: argparse.ArgumentParser, *, what: str = "the input") -> None:
    """``--from FORMAT``: skip format detection."""
    parser.add_argument("--from", dest="fmt", metavar="FORMAT", default=None,
                        help=f"skip format detection: read {what} as FORMAT (names: posekit info --formats)")


def add_allow_outside_argument(parser: argparse.ArgumentParser, *, what: str) -> None:
    """``--allow-outside``: paths in ``what`` may leave its folder (``../``; refused by default)."""
    parser.add_argument("--allow-outside", action="store_true",
                        help=f"accept paths in {what} that leave its folder (../, absolute, symlinks out); "
                             "by default they are refused")


#: Set by ``posekit.cli.main`` from ``-q``: summaries are not printed either.
QUIET = False


def console(*, product: bool = False):
    """A rich console on stdout for tables and summaries: silent under ``-q``, unless what it
    prints is the command's product (``posekit info``)."""
    from rich.console import Console

    return Console(quiet=QUIET and not product)


def add_log_arguments(parser: argparse.ArgumentParser, *, odometry_help: str) -> None:
    """``--odometry``, ``--from``, ``--first``, ``--limit``: what a laser-log job reads."""
    parser.add_argument("--odometry", choices=["auto", "odom", "ticks", "scan", "none"], default="auto",
                        help=odometry_help)
    add_from_argument(parser, what="LOG")
    parser.add_argument("--first", type=non_negative_int, default=0, metavar="N", help="skip the first N scans")
    parser.add_argument("--limit", type=positive_int, default=None, metavar="N", help="process at most N scans")


def add_settings_arguments(parser: argparse.ArgumentParser, *, config_help: str = "settings file (the config.yml "
                           "of an earlier run)", set_example: str) -> None:
    """``--config YAML`` and repeatable ``--set KEY=VALUE``: what :func:`load_settings` reads."""
    parser.add_argument("--config", type=Path, metavar="YAML", help=config_help)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help=f"override one setting, e.g. {set_example} (repeatable)")


def parse_set_items(items: list[str]) -> dict[str, Any]:
    """``["a.b=1", "c=x"]`` as ``{"a.b": 1, "c": "x"}`` (values read as YAML)."""
    dotted: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
        dotted[key.strip()] = yaml.safe_load(value)
    return dotted


def load_settings(cls: type[C], args: argparse.Namespace, dotted: dict | None = None) -> C:
    """The command's settings: defaults of ``cls``, then ``--config`` (``args.config``), then the
    command's own options (``dotted``, None values skipped), then each ``--set KEY=VALUE``."""
    cfg = load_config(cls, getattr(args, "config", None))
    merged = {k: v for k, v in (dotted or {}).items() if v is not None}
    merged.update(parse_set_items(getattr(args, "set", [])))
    return override(cfg, merged) if merged else cfg


def add_rerun_arguments(parser: argparse.ArgumentParser, *, view: bool = False) -> None:
    """``--rerun``, ``--rerun-save FILE``, ``--rerun-connect URL``: show the run's results folder in the
    rerun viewer after the job (:func:`show_in_rerun`; extra ``viz``).

    Call it after ``parser.set_defaults(func=run)``: the command then checks that rerun is installed
    before its job starts, so a long run does not end in "install posekit[viz]".  ``view``: the
    options of ``posekit view`` itself (the recording is the product; no check wrapped around it).
    """
    group = parser.add_argument_group("rerun viewer (extra viz: pip install 'posekit[viz]')")
    what = "the results folder" if view else "the run's results folder, after the run,"
    group.add_argument("--rerun", action="store_true",
                       help=f"stream {what} to a rerun viewer: one spawned here, or the one at --rerun-connect "
                            "/ $POSEKIT_RERUN_URL")
    group.add_argument("--rerun-save", type=Path, default=None, metavar="FILE",
                       help=f"write {what} as a rerun recording FILE (.rrd; open it with: rerun FILE)")
    group.add_argument("--rerun-connect", default=None, metavar="URL",
                       help="stream to the rerun viewer at this gRPC URL (e.g. rerun+http://127.0.0.1:9876/relay)")
    if view:
        return
    func = parser.get_default("func")
    if func is None:
        raise RuntimeError(f"{parser.prog}: call add_rerun_arguments after parser.set_defaults(func=...)")

    def checked(args: argparse.Namespace) -> int:
        if _rerun_requested(args):
            from posekit.apps.rerun_entities import import_rerun

            import_rerun()  # DependencyError (exit 1) before the job, not after it
        return func(args)

    parser.set_defaults(func=checked)


def _rerun_requested(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "rerun", False) or getattr(args, "rerun_save", None)
                or getattr(args, "rerun_connect", None))


def show_in_rerun(args: argparse.Namespace, results: Path | str | None) -> None:
    """After a job: send its results folder to what ``--rerun`` / ``--rerun-save`` /
    ``--rerun-connect`` asked for (nothing when none was given); prints where it went."""
    if results is None or not _rerun_requested(args):
        return
    from posekit.apps.view import run_view

    shown = run_view(results, save=args.rerun_save, spawn=bool(args.rerun), connect=args.rerun_connect)
    console().print(f"rerun: {len(shown.rows)} entities to {', '.join(shown.sinks)}")
