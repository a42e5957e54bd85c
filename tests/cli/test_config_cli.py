"""``posekit config COMMAND``: the commented default settings, a valid ``--config``."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from posekit.batch.jobs import JOBS
from posekit.cli.main import main
from posekit.config import commented_config, field_docs, load_config


@pytest.mark.parametrize("command", sorted(JOBS))
def test_the_printed_defaults_load_back_as_the_defaults(command, capsys, tmp_path):
    _, settings = JOBS[command].resolve()
    assert main(["-q", "config", command]) == 0  # printed under -q too: it is the product
    text = capsys.readouterr().out
    assert text.startswith(f"# posekit {command}: default settings")
    path = tmp_path / "c.yml"
    path.write_text(text)
    assert load_config(settings, path) == settings()


def test_each_setting_is_under_its_documented_meaning():
    @dataclasses.dataclass(frozen=True)
    class Inner:
        """Inner settings.

        Attributes
        ----------
        radius
            Search radius (m). Larger finds more.
        """

        radius: float = 0.5

    @dataclasses.dataclass(frozen=True)
    class Outer:
        """Outer settings.

        Attributes
        ----------
        iterations
            At most this many steps.
        inner
            The search.
        names
            Not in the fields: ignored.
        """

        iterations: int = 30
        inner: Inner = dataclasses.field(default_factory=Inner)
        names: tuple[str, ...] = ("a", "b")

    assert field_docs(Outer) == {"iterations": "At most this many steps", "inner": "The search",
                                 "names": "Not in the fields: ignored"}
    text = commented_config(Outer())
    assert text.splitlines()[:5] == ["# At most this many steps", "iterations: 30", "# The search", "inner:",
                                     "  # Search radius (m)"]
    assert yaml.safe_load(text) == {"iterations": 30, "inner": {"radius": 0.5}, "names": ["a", "b"]}


def test_a_field_without_a_docstring_line_takes_its_source_comment():
    @dataclasses.dataclass(frozen=True)
    class Plain:
        voxel: float = 0.05  # m, map resolution.
        iterations: int = 30  #: at most this many steps
        label: str = "a # not a comment"
        bare: int = 1

    assert field_docs(Plain) == {"voxel": "m, map resolution", "iterations": "at most this many steps"}


def test_the_slam_defaults_carry_their_meanings(capsys):
    assert main(["config", "slam"]) == 0
    lines = capsys.readouterr().out.splitlines()
    comments = [line for line in lines if line.lstrip().startswith("#")]
    assert len(comments) > 50  # the settings are explained, not only listed
