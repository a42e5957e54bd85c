"""The one grammar of the posekit command line, checked on every subcommand's parser.

The rules (README, "One grammar for every command"): global ``-q/-v`` before or after the command name; the
results root is ``-o/--output DIR``; one written file is positional or ``--write FILE``;
``--config`` comes with ``--set``; ``--no-plot`` wherever figures are drawn; ground truth is
``--truth``; ``--from FORMAT`` for format names; enum values spelled as in config.yml
(snake_case); help text on every option and positional.
"""

from __future__ import annotations

import argparse

import pytest

from posekit.cli.main import build_parser, main

PARSER = build_parser()
SUBCOMMANDS: dict[str, argparse.ArgumentParser] = next(
    a for a in PARSER._actions if isinstance(a, argparse._SubParsersAction)).choices

#: Commands that draw matplotlib figures into their results folder.
PLOTTING = {"slam", "odometry", "optimize", "places", "recognize", "objpose", "fly", "demo"}
#: Commands without settings: they read or write files and nothing is tuned.
NO_SETTINGS = {"info", "convert", "sweep", "config", "view"}
#: Spellings of ground truth that are gone.
OLD_TRUTH = {"--gt", "--reference", "--relations", "--ground-truth", "--scene-truth"}


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {o: a for a in parser._actions for o in a.option_strings}


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_every_option_and_positional_has_help(name):
    missing = [a.dest for a in SUBCOMMANDS[name]._actions if not a.help and not isinstance(a, argparse._HelpAction)]
    assert not missing, f"posekit {name}: no help text for {missing}"


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_quiet_and_verbose_come_from_the_global_options(name):
    opts = _options(SUBCOMMANDS[name])
    for flag in ("-q", "--quiet", "-v", "--verbose"):
        assert flag in opts, f"posekit {name}: no {flag} after the command name"
        assert opts[flag].default is argparse.SUPPRESS, f"posekit {name}: its own {flag} shadows the global one"


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_one_output_option(name):
    opts = _options(SUBCOMMANDS[name])
    assert "--out" not in opts, f"posekit {name}: the results root is -o/--output, not --out"
    if "-o" in opts or "--output" in opts:
        assert opts["-o"] is opts["--output"], f"posekit {name}: -o and --output must be one option"
        assert opts["-o"].metavar == "DIR", f"posekit {name}: -o/--output names a folder (DIR)"
    if "--write" in opts:
        assert opts["--write"].metavar == "FILE"


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_settings_options_come_together(name):
    opts = _options(SUBCOMMANDS[name])
    if name in NO_SETTINGS:
        assert "--config" not in opts
        return
    assert "--config" in opts and "--set" in opts, f"posekit {name}: a command with settings takes --config and --set"


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_plots_can_be_skipped(name):
    opts = _options(SUBCOMMANDS[name])
    if name in PLOTTING:
        assert "--no-plot" in opts, f"posekit {name} draws figures: it needs --no-plot"
        assert opts["--no-plot"].dest == "plot"
    assert "--plot" not in opts, f"posekit {name}: --plot is spelled --no-plot"


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_ground_truth_is_spelled_truth(name):
    opts = _options(SUBCOMMANDS[name])
    # ``places --reference DIR`` names the reference image folder (an input), not ground truth
    old = {o for o in OLD_TRUTH & set(opts) if not (o == "--reference" and opts[o].metavar == "DIR")}
    assert not old, f"posekit {name}: ground truth is --truth, not {sorted(old)}"
    for action in SUBCOMMANDS[name]._actions:
        assert "=" not in (action.metavar or "") or action.dest == "set", \
            f"posekit {name}: {action.metavar}: pairs like X=TRUTH are spelled with --truth"


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_enum_values_are_spelled_as_in_config_files(name):
    for action in SUBCOMMANDS[name]._actions:
        for value in action.choices or ():
            if isinstance(value, str):
                assert "-" not in value, f"posekit {name} {action.option_strings}: {value!r} is spelled snake_case"


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_formats_are_named_by_from(name):
    for action in SUBCOMMANDS[name]._actions:
        if action.metavar == "FORMAT":
            assert set(action.option_strings) <= {"--from", "--to"}, f"posekit {name}: {action.option_strings}"


@pytest.mark.parametrize("argv", [["-q", "info", "x"], ["info", "x", "-q"], ["info", "-q", "x"]])
def test_quiet_before_or_after_the_command(argv):
    assert PARSER.parse_args(argv).quiet is True


def test_verbose_counts_after_the_command():
    assert PARSER.parse_args(["info", "x", "-vv"]).verbose == 2
    assert PARSER.parse_args(["-v", "info", "x"]).verbose == 1
    assert PARSER.parse_args(["info", "x"]).verbose == 0


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["slam"])  # LOG missing
    assert exc.value.code == 2
    assert main(["info"]) == 2  # neither FILE nor --formats
    assert "give FILE" in capsys.readouterr().err


def test_the_sweep_help_names_every_job():
    from posekit.batch.jobs import JOBS
    from posekit.cli.cmd_sweep import SWEEPABLE

    assert set(SWEEPABLE) == set(JOBS)


def _numeric(action: argparse.Action) -> bool:
    """Options that take numbers (``type=`` a builtin or one of cli.common's range checks)."""
    from posekit.cli import common

    checks = {common.finite_float, common.positive_float, common.non_negative_float, common.probability,
              common.positive_int, common.non_negative_int}
    return action.option_strings != [] and (action.type in (int, float) or action.type in checks)


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_numeric_options_refuse_nan_and_counts_refuse_negatives(name):
    """A plain ``type=float`` takes ``nan`` and ``inf``, a plain ``type=int`` takes -5: every numeric
    option goes through a range check of cli.common, and each refuses nan (floats) and -5 (counts,
    sizes and seeds; only finite_float, for offsets and angles, takes a negative)."""
    from posekit.cli import common

    for action in SUBCOMMANDS[name]._actions:
        if not _numeric(action):
            continue
        flag = action.option_strings[-1]
        assert action.type not in (int, float), f"posekit {name} {flag}: type={action.type.__name__} takes " \
            "nan/negatives; use a range check of posekit.cli.common (positive_float, non_negative_int, …)"
        for bad in ("nan", "inf", "-5", "x"):
            if bad == "-5" and action.type is common.finite_float:
                continue
            with pytest.raises(argparse.ArgumentTypeError):
                action.type(bad)


@pytest.mark.parametrize("argv, words", [
    (["places", "imgs", "--threshold", "nan"], "--threshold: expected a finite number"),
    (["odometry", "log.clf", "--limit", "-5"], "--limit: expected a whole number >= 1"),
    (["calibrate", "imgs", "--square", "nan"], "--square: expected a finite number"),
    (["optimize", "g.g2o", "--robust", "switchable", "--robust-scale", "-1"], "--robust-scale: expected a number > 0"),
    (["optimize", "g.g2o", "--robust", "gnc", "--robust-scale", "0"], "--robust-scale: expected a number > 0"),
    (["eval-slam", "a.clf", "--workers", "0"], "--workers: expected a whole number >= 1"),
])
def test_out_of_range_numbers_are_usage_errors(argv, words, capsys):
    """The values of the hostile-input report: exit 2 before any file is read, the option named."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert words in capsys.readouterr().err
