"""The ```python blocks of a Markdown page, and running them the way a reader would."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

NEEDS_DATA = "<!-- needs: shared-data -->"
_FENCE = re.compile(r"^```python[^\n]*\n(.*?)^```", re.DOTALL | re.MULTILINE)


@dataclass(frozen=True)
class Block:
    """One code block: its source, the line of the page it starts on, and whether it reads
    ../shared/data (marked by ``<!-- needs: shared-data -->`` on the line above the fence)."""

    code: str
    line: int
    needs_data: bool


def python_blocks(page: Path) -> list[Block]:
    """Every ```python block of ``page``, in order."""
    text = page.read_text(encoding="utf-8")
    blocks = []
    for match in _FENCE.finditer(text):
        before = text[:match.start()].rstrip("\n").splitlines()
        marker = bool(before) and before[-1].strip() == NEEDS_DATA
        line = text.count("\n", 0, match.start()) + 2  # the first line of code, 1-based
        blocks.append(Block(code=match.group(1), line=line, needs_data=marker))
    return blocks


def run_blocks(page: Path, blocks: list[Block], *, have_data: bool) -> list[int]:
    """Execute ``blocks`` in order in one namespace (the current folder is the reader's);
    returns the lines of the blocks skipped for want of ../shared/data."""
    namespace: dict[str, object] = {"__name__": "__docs__"}
    skipped = []
    for block in blocks:
        if block.needs_data and not have_data:
            skipped.append(block.line)
            continue
        code = compile(block.code, f"{page}:{block.line}", "exec")
        exec(code, namespace)  # noqa: S102 - the documentation's own examples
    return skipped
