"""The documentation site builds with ``mkdocs build --strict`` (no broken link or anchor, every
``::: module`` of the API pages resolved, no docstring that breaks the renderer)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NEEDED = ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python")


def _missing() -> list[str]:
    missing = []
    for name in NEEDED:
        try:
            found = importlib.util.find_spec(name) is not None
        except ModuleNotFoundError:
            found = False
        if not found:
            missing.append(name)
    return missing


@pytest.mark.slow
def test_mkdocs_build_strict(tmp_path):
    missing = _missing()
    if missing:
        pytest.skip(f"the docs extra is not installed (no {', '.join(missing)}): pip install -e '.[docs]'")
    site = tmp_path / "site"
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1", OMP_NUM_THREADS="1")
    command = [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"), "-d", str(site)]
    proc = subprocess.run(command, check=False, cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=500)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    # the pages the nav promises, with the content generated from the code
    api_io = (site / "api" / "io" / "index.html").read_text(encoding="utf-8")
    assert 'id="posekit.io.read_any.read"' in api_io and 'id="posekit.io.read_tum"' in api_io
    assert ":func:<code>" not in api_io and ":class:<code>" not in api_io  # docs/hooks.py: roles as code
    api_graph = (site / "api" / "graph" / "index.html").read_text(encoding="utf-8")
    assert 'id="posekit.graph.optimize"' in api_graph
    settings = (site / "settings" / "index.html").read_text(encoding="utf-8")
    assert "SlamConfig" in settings and "IcpConfig" in settings
    quickstart = (site / "quickstart" / "index.html").read_text(encoding="utf-8")
    assert "io.read" in quickstart
    # offline-friendly: no web fonts, no analytics
    for page in site.rglob("*.html"):
        text = page.read_text(encoding="utf-8")
        assert "fonts.googleapis" not in text and "googletagmanager" not in text, page
