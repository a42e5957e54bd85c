"""Helpers shared by subcommands: progress bars and output formatting."""

from __future__ import annotations

import argparse
import sys

from posekit.util.progress import RichProgress

__all__ = ["add_subcommand", "console", "load_settings", "progress_bar", "read_laser_inputs"]


def progress_bar(args: argparse.Namespace, description: str, unit: str = "") -> RichProgress:
    """A progress bar that respects ``--quiet`` and is hidden when stderr is not a terminal."""
    enabled = (not getattr(args, "quiet", False)) and sys.stderr.isatty()
    return RichProgress(description, enabled=enabled, unit=unit)


def add_subcommand(subparsers, name: str, *, help: str, description: str, examples: str) -> argparse.ArgumentParser:
    """Add a subparser with the house layout: one-line help, description, examples epilog."""
    return subparsers.add_parser(
        name,
        help=help,
        description=description,
        epilog="examples:\n" + examples,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def console():
    """A rich console on stdout for tables and summaries."""
    from rich.console import Console

    return Console()


def add_log_arguments(parser: argparse.ArgumentParser, *, odometry_help: str) -> None:
    """``--odometry``, ``--from``, ``--first``, ``--limit``: what :func:`read_laser_inputs` reads."""
    parser.add_argument("--odometry", choices=["auto", "odom", "ticks", "scan", "none"], default="auto",
                        help=odometry_help)
    parser.add_argument("--from", dest="fmt", metavar="FORMAT", help="skip detection: read LOG as FORMAT")
    parser.add_argument("--first", type=int, default=0, metavar="N", help="skip the first N scans")
    parser.add_argument("--limit", type=int, default=None, metavar="N", help="process at most N scans")


def add_settings_arguments(parser: argparse.ArgumentParser, *, config_help: str, set_example: str) -> None:
    """``--config YAML`` and repeatable ``--set KEY=VALUE``: what :func:`load_settings` reads."""
    from pathlib import Path

    parser.add_argument("--config", type=Path, metavar="YAML", help=config_help)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help=f"override one setting, e.g. {set_example} (repeatable)")


def read_laser_inputs(args: argparse.Namespace):
    """Read ``args.log`` (any laser-log format, or ``args.fmt``) into odometry inputs with a
    progress bar, cut to ``args.first`` / ``args.limit`` (``posekit odometry``, ``posekit slam``);
    see :func:`posekit.odometry.log_inputs.read_odometry_inputs`."""
    from posekit.odometry.log_inputs import read_odometry_inputs

    with progress_bar(args, f"reading {args.log.name}", unit="B") as bar:
        return read_odometry_inputs(args.log, fmt=args.fmt, odometry=args.odometry, first=args.first,
                                    limit=args.limit, progress=bar)


def load_settings(cls, args: argparse.Namespace, dotted: dict | None = None):
    """The command's settings: defaults of ``cls``, then ``--config`` (``args.config``), then the
    command's own options (``dotted``), then each ``--set KEY=VALUE`` (YAML value)."""
    import yaml

    from posekit.config import load_config, override
    from posekit.errors import ConfigError

    cfg = load_config(cls, args.config)
    dotted = dict(dotted or {})
    for item in getattr(args, "set", []):
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
        dotted[key.strip()] = yaml.safe_load(value)
    return override(cfg, dotted) if dotted else cfg
