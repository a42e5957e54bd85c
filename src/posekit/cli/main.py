"""Entry point of the ``posekit`` command.

Subcommands are discovered, not listed: every module ``posekit.cli.cmd_<name>`` defines
``register(subparsers)`` which adds its parser and sets ``func`` (a callable taking the parsed
arguments and returning an exit code).  Heavy imports belong inside ``func``, so ``posekit -h``
stays fast.

Exit codes: 0 success, 1 a posekit error (bad input, or an estimate that failed), 2 usage
error, 3 the run finished but its result failed the command's own check (a rejected object
pose, no valid obstacle point), 130 interrupted by Ctrl-C or SIGTERM (the run folder is marked
``interrupted``).  Any other exception is a bug: one line ("internal error: …") and exit 1;
``-v`` adds the traceback.

``-q/--quiet`` and ``-v/--verbose`` are accepted before or after the command name.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import pkgutil
import signal
import sys
import threading
import traceback
from collections.abc import Iterator, Sequence
from types import FrameType

import posekit
import posekit.cli
from posekit.cli import common
from posekit.cli.common import add_verbosity_arguments
from posekit.errors import PosekitError, UsageError, clip_message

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
        with terminate_as_interrupt():
            return int(args.func(args) or EXIT_OK)
    except UsageError as exc:
        log.error("%s", clip_message(str(exc)))
        return EXIT_USAGE
    except PosekitError as exc:
        log.error("%s", clip_message(str(exc)))
        _traceback_if_verbose(args)
        return EXIT_ERROR
    except KeyboardInterrupt:
        log.error("interrupted")
        return EXIT_INTERRUPTED
    except OSError as exc:  # a file the user named: missing, a folder, not readable, a full disk
        log.error("%s", clip_message(_os_message(exc)))
        _traceback_if_verbose(args)
        return EXIT_ERROR
    except Exception as exc:  # noqa: BLE001 - the one exception boundary: a bug, said in one line
        log.error("internal error: %s — rerun with -v for the traceback and report it",
                  clip_message(f"{type(exc).__name__}: {exc}"))
        _traceback_if_verbose(args)
        return EXIT_ERROR
    finally:  # called in-process (tests, notebooks): leave logging as it was
        root.handlers[:], root.level, root.propagate = saved
        common.QUIET = quiet_before


def _traceback_if_verbose(args: argparse.Namespace) -> None:
    """With ``-v`` the traceback of the exception being handled goes to stderr (for bug reports)."""
    if getattr(args, "verbose", 0):
        traceback.print_exc(file=sys.stderr)


def _os_message(exc: OSError) -> str:
    """``PATH: reason`` for an :class:`OSError` on a user's file."""
    names = [str(n) for n in (exc.filename, exc.filename2) if n is not None]
    reason = exc.strerror or str(exc) or type(exc).__name__
    return f"{' -> '.join(names)}: {reason}" if names else f"{type(exc).__name__}: {reason}"


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM (``kill``, a scheduler ending a job) raised as ``KeyboardInterrupt`` in the main
    thread, so it writes the partial results, marks the run interrupted and exits 130 like Ctrl-C.
    Off the main thread (where handlers cannot be set) nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
