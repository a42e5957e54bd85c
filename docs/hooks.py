"""mkdocs hook: the Sphinx roles of posekit's numpydoc docstrings (``:func:`x```, ``:class:`~a.B```)
shown as code in the rendered API pages, as Sphinx would show them (``~`` keeps the last name)."""

from __future__ import annotations

import re
from typing import Any

_ROLE = re.compile(r":(?:func|class|mod|meth|attr|data|exc|obj|const|ref):<code>(~?)([^<]+)</code>")


def _code(match: re.Match[str]) -> str:
    target = match.group(2)
    return f"<code>{target.rsplit('.', 1)[-1] if match.group(1) else target}</code>"


def on_page_content(html: str, **_: Any) -> str:
    """Replace ``:role:<code>target</code>`` by ``<code>target</code>``."""
    return _ROLE.sub(_code, html)
