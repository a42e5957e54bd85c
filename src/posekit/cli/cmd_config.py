"""``posekit config COMMAND``: print a command's default settings as commented YAML."""

from __future__ import annotations

import argparse

from posekit.cli.cmd_sweep import SWEEPABLE
from posekit.cli.common import add_subcommand, console
from posekit.errors import UsageError

EXAMPLES = """\
  posekit config slam                            every SLAM setting with its default and meaning
  posekit config slam > slam.yml                 edit it, then: posekit slam LOG --config slam.yml
  posekit config lidar-odometry
"""


def register(subparsers) -> None:
    parser = add_subcommand(
        subparsers, "config", help="print a command's default settings (commented YAML, a valid --config)",
        description="Print the default settings of COMMAND as YAML, each setting under a comment saying what it "
                    "does (from the settings' documentation). The text is a valid --config file of that command, "
                    "and a run's config.yml has the same keys.",
        examples=EXAMPLES,
    )
    parser.add_argument("name", metavar="COMMAND", help=f"a command with settings: {', '.join(SWEEPABLE)}")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.name not in SWEEPABLE:
        raise UsageError(f"posekit config: {args.name!r} is not a command with settings; those are: "
                         f"{', '.join(SWEEPABLE)}")
    from posekit.batch.jobs import default_settings_text

    console(product=True).out(default_settings_text(args.name), end="", highlight=False)
    return 0
