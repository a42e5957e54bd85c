"""``report.html``: the folder's ``report.md`` as one self-contained page.

A small Markdown → HTML converter for what posekit's reports use: ``#`` headings, paragraphs,
pipe tables (``---:`` right-aligned), ``-`` / ``1.`` lists, fenced code, inline code, ``**bold**``,
links and images.  Images that are files of the folder are embedded as base64 ``data:`` URIs and
the CSS is inline, so the page loads nothing from anywhere: it can be mailed or attached to a CI
run.  A missing image becomes its alt text (marked), a remote one a link.
"""

from __future__ import annotations

import base64
import html
import logging
import re
from pathlib import Path

from posekit.results import ResultsDir

__all__ = ["markdown_to_html", "write_report_html"]

log = logging.getLogger(__name__)

_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".gif": "image/gif",
         ".svg": "image/svg+xml"}
_MAX_IMAGE_BYTES = 32 * 2 ** 20
_RIGHT = ' class="r"'

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;max-width:60rem;margin:2rem auto;
padding:0 1rem;color:#1b1f24;line-height:1.45}
h1{font-size:1.6rem;border-bottom:2px solid #d0d7de;padding-bottom:.3rem}
h2{font-size:1.25rem;margin-top:2rem;border-bottom:1px solid #d0d7de}
h3,h4,h5,h6{font-size:1.05rem;margin-top:1.4rem}
table{border-collapse:collapse;margin:.6rem 0;font-size:.92rem}
th,td{border:1px solid #d0d7de;padding:.2rem .6rem;vertical-align:top}
th{background:#f3f5f7;text-align:left}
td.r{text-align:right;font-variant-numeric:tabular-nums}
code{background:#f3f5f7;padding:0 .25rem;border-radius:3px;font-size:.9em}
pre{background:#f3f5f7;padding:.6rem;overflow-x:auto}
pre code{padding:0}
figure{margin:1rem 0}
figure img{max-width:100%;height:auto;border:1px solid #d0d7de}
figcaption{color:#57606a;font-size:.9rem}
.missing{color:#b00020}
"""

_IMAGE = re.compile(r"!\[([^\]]*)\]\(([^)\s]+)\)")
_LINK = re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)")
_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*(.+?)\*\*")
_HEADING = re.compile(r"^(#{1,6})\s+(.*)$")
_BULLET = re.compile(r"^\s*[-*]\s+(.*)$")
_NUMBERED = re.compile(r"^\s*\d+\.\s+(.*)$")
_RULE = re.compile(r"^\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*$")


def _data_uri(base: Path, src: str) -> str | None:
    """``src`` (a file in ``base``) as a ``data:`` URI, or None when it is not a readable image."""
    if re.match(r"^[a-z][a-z0-9+.-]*:", src, re.IGNORECASE):
        return None
    target = (base / src).resolve()
    mime = _MIME.get(target.suffix.lower())
    if mime is None or not target.is_file():
        return None
    try:
        data = target.read_bytes()
    except OSError as exc:
        log.warning("%s: not embedded in report.html (%s)", target, exc)
        return None
    if len(data) > _MAX_IMAGE_BYTES:
        log.warning("%s: %d bytes, too large to embed in report.html", target, len(data))
        return None
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def _image(base: Path, alt: str, src: str) -> str:
    uri = _data_uri(base, src)
    if uri is not None:
        return f'<img src="{uri}" alt="{html.escape(alt)}">'
    if re.match(r"^https?:", src):
        return f'<a href="{html.escape(src)}">{html.escape(alt or src)}</a>'
    return f'<span class="missing">[missing figure: {html.escape(src)}]</span>'


def _inline(text: str, base: Path) -> str:
    """One line's inline Markdown as HTML (code spans first: nothing inside them is markup)."""
    out: list[str] = []
    pos = 0
    for m in _CODE.finditer(text):
        out.append(_inline_plain(text[pos: m.start()], base))
        out.append(f"<code>{html.escape(m.group(1))}</code>")
        pos = m.end()
    out.append(_inline_plain(text[pos:], base))
    return "".join(out)


def _inline_plain(text: str, base: Path) -> str:
    parts: list[str] = []
    pos = 0
    for m in _IMAGE.finditer(text):
        parts.append(_links(text[pos: m.start()]))
        parts.append(_image(base, m.group(1), m.group(2)))
        pos = m.end()
    parts.append(_links(text[pos:]))
    return "".join(parts)


def _links(text: str) -> str:
    text = text.replace("\\|", "|")
    pieces: list[str] = []
    pos = 0
    for m in _LINK.finditer(text):
        pieces.append(_emphasis(html.escape(text[pos: m.start()])))
        pieces.append(f'<a href="{html.escape(m.group(2))}">{_emphasis(html.escape(m.group(1)))}</a>')
        pos = m.end()
    pieces.append(_emphasis(html.escape(text[pos:])))
    return "".join(pieces)


def _emphasis(escaped: str) -> str:
    return _BOLD.sub(r"<strong>\1</strong>", escaped)


def _split_row(line: str) -> list[str]:
    body = line.strip()
    body = body.removeprefix("|")
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    cells = re.split(r"(?<!\\)\|", body)
    return [c.strip() for c in cells]


def _table(lines: list[str], base: Path) -> str:
    head, rule, body = _split_row(lines[0]), _split_row(lines[1]), [_split_row(x) for x in lines[2:]]
    right = [c.endswith(":") for c in rule]
    out = ["<table>", "<thead><tr>" + "".join(f"<th>{_inline(c, base)}</th>" for c in head) + "</tr></thead>", "<tbody>"]
    for row in body:
        row = (row + [""] * len(head))[: max(len(head), 1)]
        cells = "".join(f"<td{_RIGHT if i < len(right) and right[i] else ''}>{_inline(c, base)}</td>"
                        for i, c in enumerate(row))
        out.append(f"<tr>{cells}</tr>")
    out += ["</tbody>", "</table>"]
    return "\n".join(out)


def _list(lines: list[str], base: Path, ordered: bool) -> str:
    pattern = _NUMBERED if ordered else _BULLET
    items: list[str] = []
    for line in lines:
        m = pattern.match(line)
        if m:
            items.append(m.group(1))
        elif items:  # a continuation line of the item above
            items[-1] += " " + line.strip()
    tag = "ol" if ordered else "ul"
    return f"<{tag}>" + "".join(f"<li>{_inline(i, base)}</li>" for i in items) + f"</{tag}>"


def _paragraph(lines: list[str], base: Path) -> str:
    text = " ".join(x.strip() for x in lines)
    only_image = _IMAGE.fullmatch(text)
    if only_image:
        caption = html.escape(only_image.group(1))
        return f"<figure>{_image(base, only_image.group(1), only_image.group(2))}<figcaption>{caption}</figcaption></figure>"
    return f"<p>{_inline(text, base)}</p>"


def _kind(line: str) -> str:
    if _HEADING.match(line):
        return "heading"
    if line.lstrip().startswith("|"):
        return "table"
    if _BULLET.match(line):
        return "bullets"
    if _NUMBERED.match(line):
        return "numbered"
    return "text"


def markdown_to_html(text: str, *, base: Path, title: str | None = None) -> str:
    """A complete HTML page of the Markdown ``text`` (images relative to ``base`` embedded).

    Parameters
    ----------
    text
        The Markdown (the subset of the module notes).
    base
        The folder the images' paths are relative to.
    title
        The page's title (default: the first heading).
    """
    blocks: list[str] = []
    lines = text.splitlines()
    i, n = 0, len(lines)
    first_heading: str | None = None
    while i < n:
        line = lines[i]
        if not line.strip():
            i += 1
            continue
        if line.lstrip().startswith("```"):
            j = i + 1
            while j < n and not lines[j].lstrip().startswith("```"):
                j += 1
            blocks.append("<pre><code>" + html.escape("\n".join(lines[i + 1: j])) + "</code></pre>")
            i = j + 1
            continue
        heading = _HEADING.match(line)
        if heading is not None:  # _kind(line) == "heading"
            level, content = len(heading.group(1)), heading.group(2).strip()
            first_heading = first_heading or content
            blocks.append(f"<h{level}>{_inline(content, base)}</h{level}>")
            i += 1
            continue
        kind = _kind(line)
        j = i + 1
        while j < n and lines[j].strip() and not lines[j].lstrip().startswith("```"):
            nxt = _kind(lines[j])
            if nxt == "heading" or (nxt != kind and not (kind in ("bullets", "numbered") and lines[j].startswith("  "))):
                break
            j += 1
        chunk = lines[i:j]
        if kind == "table" and len(chunk) >= 2 and _RULE.match(chunk[1].strip()):
            blocks.append(_table(chunk, base))
        elif kind in ("bullets", "numbered"):
            blocks.append(_list(chunk, base, ordered=kind == "numbered"))
        else:
            blocks.append(_paragraph(chunk, base))
        i = j
    page_title = html.escape(title or _strip_markup(first_heading or "posekit report"))
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{page_title}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            + "\n".join(blocks) + "\n</body>\n</html>\n")


def _strip_markup(text: str) -> str:
    return re.sub(r"[`*]", "", text)


def write_report_html(results: ResultsDir) -> Path | None:
    """Write ``report.html`` of the run folder from its ``report.md``; None when it has none.

    Raises
    ------
    OutputError
        The page cannot be written.
    """
    source = results.path / "report.md"
    if not source.is_file():
        return None
    return results.write_text("report.html", markdown_to_html(source.read_text(encoding="utf-8"), base=results.path))
