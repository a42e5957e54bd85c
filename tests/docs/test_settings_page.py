"""docs/settings.md is what docs/gen_settings.py writes from the settings dataclasses today, and it
documents every settings class of every command."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs"


def _generator():
    spec = importlib.util.spec_from_file_location("gen_settings", DOCS / "gen_settings.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_settings_page_is_up_to_date():
    text = _generator().settings_page()
    committed = (DOCS / "settings.md").read_text(encoding="utf-8")
    assert committed == text, ("docs/settings.md is out of date with the settings classes: "
                               "run .venv/bin/python docs/gen_settings.py")


def test_every_settings_class_and_field_is_on_the_page():
    from posekit.batch.jobs import JOBS
    from posekit.config import load_config

    gen = _generator()
    committed = (DOCS / "settings.md").read_text(encoding="utf-8")
    for command, spec in JOBS.items():
        _, cls = spec.resolve()
        assert f"`{command}`" in committed
        for _key, nested in gen._classes(cls):
            assert f"{{#{gen._anchor(nested)}}}" in committed, nested
            for f in dataclasses.fields(nested):
                assert f"| `{f.name}` |" in committed, (nested, f.name)
    # the YAML of a section is a valid --config of its command: it loads back to the defaults
    import yaml

    block = committed.split("## `slam` / `eval-slam`", 1)[1].split("```yaml\n", 1)[1].split("```", 1)[0]
    _, slam_cls = JOBS["slam"].resolve()
    assert load_config(slam_cls, yaml.safe_load(block)) == slam_cls()
