"""``posekit places``: which job (whole-image VPR or FAB-MAP loop closure) each command line runs."""

import shlex

import pytest

from posekit.cli import cmd_places
from posekit.cli.main import build_parser

PARSER = build_parser()


def _examples():
    """Each example of ``posekit places -h`` as (argv, the job its comment names or None)."""
    text = cmd_places.EXAMPLES.replace("\\\n", " ")
    for line in text.splitlines():
        command, _, comment = line.partition("#")
        job = "fabmap" if "FAB-MAP" in comment else "vpr" if "whole-image" in comment else None
        yield shlex.split(command)[1:], job


@pytest.mark.parametrize(("argv", "job"), list(_examples()))
def test_every_help_example_parses_into_the_job_it_names(argv, job):
    args = PARSER.parse_args(argv)
    fabmap = cmd_places._uses_fabmap_job(args)
    if job is not None:
        assert fabmap == (job == "fabmap"), argv


@pytest.mark.parametrize(("extra", "fabmap"), [
    ([], False),
    (["--method", "tfidf"], True),
    (["--method", "tfidf", "--sequence", "5"], False),
    (["--train-first", "10"], True),
    (["--threshold", "0.9"], True),
    (["--vocabulary", "words.npz"], True),
    (["--set", "pipeline.fabmap.exclude_recent=20"], True),
    (["--set", "method=naive_bayes"], True),
    (["--set", "pipeline.exclude_recent=20"], False),
    (["--query", "Q", "--train-first", "10"], False),
])
def test_fabmap_options_and_keys_choose_the_fabmap_job(extra, fabmap):
    assert cmd_places._uses_fabmap_job(PARSER.parse_args(["places", "IMAGES", *extra])) == fabmap


def test_a_config_file_of_the_fabmap_job_chooses_it(tmp_path):
    fab = tmp_path / "fab.yml"
    fab.write_text("pipeline:\n  geometric:\n    min_inliers: 15\n")
    vpr = tmp_path / "vpr.yml"
    vpr.write_text("tolerance: 3\npipeline:\n  exclude_recent: 5\n")
    assert cmd_places._uses_fabmap_job(PARSER.parse_args(["places", "IMAGES", "--config", str(fab)]))
    assert not cmd_places._uses_fabmap_job(PARSER.parse_args(["places", "IMAGES", "--config", str(vpr)]))
