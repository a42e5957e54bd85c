"""Every ```python block of docs/quickstart.md and docs/index.md runs, in order, in one namespace,
in an empty folder beside ../shared/data (blocks marked ``<!-- needs: shared-data -->`` skip
when the data folder is absent).  The blocks assert their own results (known sizes, round trips,
error bounds), so a wrong example fails here."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
from doc_blocks import python_blocks, run_blocks

DOCS = Path(__file__).resolve().parents[2] / "docs"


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
