"""Entry point of the ``posekit`` command.

Subcommands are discovered, not listed: every module ``posekit.cli.cmd_<name>`` defines
``register(subparsers)`` which adds its parser and sets ``func`` (a callable taking the parsed
arguments and returning an exit code).  Heavy imports belong inside ``func``, so ``posekit -h``
stays fast.

Exit codes: 0 success, 1 a posekit error (bad input, or an estimate that failed), 2 usage
error, 3 the run finished but its result failed the command's own check (a rejected object
pose, no valid obstacle point), 130 interrupted by Ctrl-C.

``-q/--quiet`` and ``-v/--verbose`` are accepted before or after the command name.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from collections.abc import Sequence

import posekit
import posekit.cli
from posekit.cli import common
from posekit.cli.common import add_verbosity_arguments
from posekit.errors import PosekitError, UsageError

log = logging.getLogger("posekit")

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_REJECTED = 3
EXIT_INTERRUPTED = 130

EPILOG = """\
examples:
  posekit demo                                   run the built-in scenario, no data needed
  posekit info ../shared/data/laser/intel.clf.bz2
  posekit convert intel.clf.bz2 odom.tum         odometry of a CARMEN log as a TUM trajectory
  posekit eval-slam logs/*.clf --executor ray    batch work on a process pool or a Ray cluster
  posekit <command> -h                           help and examples for one command
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="posekit",
        description="posekit: pose estimation, mapping and object pose for robots.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"posekit {posekit.__version__}")
    add_verbosity_arguments(parser, default=None)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_info in sorted(pkgutil.iter_modules(posekit.cli.__path__), key=lambda m: m.name):
        if module_info.name.startswith("cmd_"):
            module = importlib.import_module(f"posekit.cli.{module_info.name}")
            module.register(subparsers)
    return parser


def configure_logging(quiet: bool, verbose: int) -> None:
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    root = logging.getLogger("posekit")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    root = logging.getLogger("posekit")
    saved = (root.handlers[:], root.level, root.propagate)
    configure_logging(args.quiet, args.verbose)
    quiet_before, common.QUIET = common.QUIET, bool(args.quiet)
    try:
        if args.command is None:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        return int(args.func(args) or EXIT_OK)
    except UsageError as exc:
        log.error("%s", exc)
        return EXIT_USAGE
    except PosekitError as exc:
        log.error("%s", exc)
        return EXIT_ERROR
    except KeyboardInterrupt:
        log.error("interrupted")
        return EXIT_INTERRUPTED
    finally:  # called in-process (tests, notebooks): leave logging as it was
        root.handlers[:], root.level, root.propagate = saved
        common.QUIET = quiet_before


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
