"""Every ```python block of docs/quickstart.md and docs/index.md runs, in order, in one namespace,
in an empty folder beside ../shared/data (blocks marked ``<!-- needs: shared-data -->`` skip
when the data folder is absent).  The blocks assert their own results (known sizes, round trips,
error bounds), so a wrong example fails here."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest
from doc_blocks import python_blocks, run_blocks

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
DATA = Path(os.environ.get("POSEKIT_DATA", ROOT.parent / "shared" / "data"))  # as tests/conftest.py


# Not in a tests/docs/conftest.py: a second module named ``conftest`` would shadow tests/conftest.py
# for the tests that import helpers from it.
@pytest.fixture
def reader_folder(tmp_path: Path):
    """An empty current folder ``tmp/work`` whose ``../shared/data`` is the real data folder (a
    link), as it is for a user in a clone beside ``shared/``; yields whether the data is there."""
    work = tmp_path / "work"
    work.mkdir()
    have_data = DATA.is_dir()
    if have_data:
        (tmp_path / "shared").mkdir()
        (tmp_path / "shared" / "data").symlink_to(DATA.resolve(), target_is_directory=True)
    old = Path.cwd()
    os.chdir(work)
    try:
        yield have_data
    finally:
        os.chdir(old)


def test_blocks_are_found_and_marked():
    """The parser sees every fence of the page and the data marker above a fence."""
    blocks = python_blocks(DOCS / "quickstart.md")
    text = (DOCS / "quickstart.md").read_text(encoding="utf-8")
    assert len(blocks) == text.count("```python")
    assert sum(b.needs_data for b in blocks) == text.count("<!-- needs: shared-data -->")
    assert 0 < sum(b.needs_data for b in blocks) < len(blocks)  # some run without any data


def test_a_failing_block_names_its_page_line(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("intro\n\n```python\nx = 1\n```\n\n```python\nassert x == 2\n```\n", encoding="utf-8")
    blocks = python_blocks(page)
    assert [b.line for b in blocks] == [4, 8]
    with pytest.raises(AssertionError) as info:
        run_blocks(page, blocks, have_data=True)
    assert any(f"{page}:8" in str(entry.path) for entry in info.traceback)


@pytest.mark.slow
@pytest.mark.parametrize("page", ["index.md", "quickstart.md"])
def test_every_python_block_runs(page, reader_folder):
    have_data = reader_folder
    path = DOCS / page
    blocks = python_blocks(path)
    assert blocks, f"{path} has no python block"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # matplotlib's Agg notice and the like
        skipped = run_blocks(path, blocks, have_data=have_data)
    if skipped:
        pytest.skip(f"ran {len(blocks) - len(skipped)} blocks of {page}; skipped those at lines {skipped}: "
                    "../shared/data is not beside this checkout")
