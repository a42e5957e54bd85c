"""``report.md`` of a results folder: metrics as tables with units, every figure linked.

What a job's own report uses (:func:`metrics_tables`, :func:`figure_links`, :func:`format_value`)
and what :func:`~posekit.apps.run_folder.finish_run` writes for a job that has no report of its
own (:func:`generic_report`): a title, the command line and the settings that differ from the
defaults, the metrics as tables (nested dicts become sub-tables, lists short summaries, never a
JSON paste), the figures and the files of the folder.

Units come from the key's suffix (``path_length_m`` → m, ``timings_s`` → s for every value
inside, ``rot_mean_deg`` → °, …, :data:`UNIT_SUFFIXES`); a job can name the unit of a key with
no suffix (``units={"trans_mean": "m"}``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from posekit.results import to_jsonable

__all__ = ["FIGURE_SUFFIXES", "UNIT_SUFFIXES", "command_line", "figure_links", "format_value", "generic_report",
           "label_and_unit", "link_missing_figures", "metrics_tables", "records_table", "settings_changes"]

#: Key suffix → unit, longest first (``_m_s`` before ``_s``).
UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_m_per_s", "m/s"), ("_deg_per_s", "°/s"), ("_rad_per_s", "rad/s"), ("_m_s", "m/s"), ("_deg_s", "°/s"),
    ("_rad_s", "rad/s"), ("_m2", "m²"), ("_m3", "m³"), ("_per_s", "1/s"), ("_percent", "%"), ("_pct", "%"),
    ("_hz", "Hz"), ("_khz", "kHz"), ("_ms", "ms"), ("_us", "µs"), ("_ns", "ns"), ("_mib", "MiB"), ("_gib", "GiB"),
    ("_kib", "KiB"), ("_mb", "MB"), ("_bytes", "B"), ("_km", "km"), ("_mm", "mm"), ("_cm", "cm"), ("_px", "px"),
    ("_deg", "°"), ("_rad", "rad"), ("_m", "m"), ("_s", "s"),
)
#: Whole keys with a unit and no suffix.
_UNIT_WORDS = {"seconds": "s", "wall_s": "s", "cpu_s": "s", "metres": "m", "meters": "m", "degrees": "°"}
#: Units recognised inside a key (``icp_ms_median``): only words that are nothing but a unit.
_INFIX_UNITS = {"ms": "ms", "hz": "Hz", "deg": "°", "rad": "rad", "mm": "mm", "cm": "cm", "mib": "MiB",
                "percent": "%"}
#: Keys that end like a unit but are not one (``over_0_5_m``: a share above a threshold).
_NOT_UNITS = ("_over_", "_above_", "_below_", "_under_")

FIGURE_SUFFIXES = (".png", ".jpg", ".jpeg", ".svg", ".gif")
_MAX_ROWS = 15
_MAX_COLUMNS = 8
_MAX_ITEMS = 10
_MAX_FIGURES = 40
_MAX_DEPTH = 3
_MAX_FILE_DEPTH = 2


def label_and_unit(key: str, inherited: str = "", units: Mapping[str, str] | None = None) -> tuple[str, str]:
    """``("path length", "m")`` for ``"path_length_m"``: the readable name and the unit of a key.

    Parameters
    ----------
    key
        A metrics key.
    inherited
        The unit of the enclosing dict (``timings_s``), used when the key names none.
    units
        The job's units of keys without a suffix.
    """
    if units and key in units:
        return key.replace("_", " "), units[key]
    if key in _UNIT_WORDS:
        return key.replace("_", " "), _UNIT_WORDS[key]
    lowered = "_" + key.lower()
    if not any(word in lowered for word in _NOT_UNITS):
        for suffix, unit in UNIT_SUFFIXES:
            if lowered.endswith(suffix) and len(key) > len(suffix):
                return key[: -len(suffix)].replace("_", " "), unit
        words = key.split("_")  # a unit inside the key: icp_ms_median
        for k, word in enumerate(words[1:-1], start=1):
            if word.lower() in _INFIX_UNITS:
                return " ".join(words[:k] + words[k + 1:]), _INFIX_UNITS[word.lower()]
    return key.replace("_", " "), inherited


def format_value(value: Any) -> str:
    """A metric as a table cell: 4 significant digits, ``yes``/``no``, ``—`` for none."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "NaN"
        if math.isinf(value):
            return "∞" if value > 0 else "−∞"
        if value == 0.0:
            return "0"
        if abs(value) >= 1e6 or abs(value) < 1e-4:
            return f"{value:.3e}"
        return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.0f}"
    text = str(value)
    return text if len(text) <= 120 else text[:117] + "…"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _is_scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def _list_summary(values: Sequence[Any]) -> str:
    """A list as one cell: the values when few, else their count and range."""
    if not values:
        return "none"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        nums = [float(v) for v in values]
        if len(nums) <= 6:
            return ", ".join(format_value(v) for v in values)
        finite = [v for v in nums if math.isfinite(v)]
        if not finite:
            return f"{len(nums)} values, none finite"
        return (f"{len(nums)} values: {format_value(min(finite))} … {format_value(max(finite))}, "
                f"mean {format_value(sum(finite) / len(finite))}")
    if all(isinstance(v, (list, tuple)) for v in values):
        inner = {len(v) for v in values}
        shape = f"{len(values)}×{inner.pop()}" if len(inner) == 1 else f"{len(values)} rows"
        return f"{shape} matrix (metrics.json)"
    if all(_is_scalar(v) for v in values) and len(values) <= 6:
        return ", ".join(format_value(v) for v in values)
    return f"{len(values)} items (metrics.json)"


def records_table(rows: Sequence[Mapping[str, Any]], *, units: Mapping[str, str] | None = None,
                  columns: Sequence[str] | None = None, max_rows: int = _MAX_ROWS,
                  source: str = "metrics.json") -> list[str]:
    """A list of dicts as one Markdown table, the unit in each column's head.

    Parameters
    ----------
    rows
        The records.
    units
        Units of keys without a unit suffix.
    columns
        The keys to show (default: the first few scalar keys of the rows); a column no row has is
        left out.
    max_rows
        Rows shown; the rest are counted in a line after the table.
    source
        The file that holds every row (named in that line).
    """
    keys: list[str] = []
    for row in rows:
        keys += [k for k, v in row.items() if k not in keys and _is_scalar(v)]
    keys = [k for k in columns if k in keys] if columns is not None else keys[:_MAX_COLUMNS]
    heads = [f"{name} ({unit})" if unit else name for name, unit in (label_and_unit(k, "", units) for k in keys)]
    lines = ["| " + " | ".join(_cell(h) for h in heads) + " |", "|" + "---|" * len(keys)]
    for row in rows[:max_rows]:
        lines.append("| " + " | ".join(_cell(format_value(row.get(k))) for k in keys) + " |")
    if len(rows) > max_rows:
        lines += ["", f"… {len(rows) - max_rows} more rows in {source}."]
    return lines


def _flatten(d: Mapping[str, Any], prefix: str = "") -> Iterable[tuple[str, Any]]:
    for k, v in d.items():
        if isinstance(v, Mapping) and v:
            yield from _flatten(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def metrics_tables(metrics: Mapping[str, Any], *, level: int = 2, title: str = "Metrics",
                   units: Mapping[str, str] | None = None, skip: Iterable[str] = (), unit: str = "",
                   depth: int = 0) -> list[str]:
    """Markdown lines of ``metrics`` as tables with units (see the module notes).

    Parameters
    ----------
    metrics
        JSON-friendly metrics (what ``metrics.json`` holds).
    level
        Heading level of the section (its sub-dicts get the next level).
    title
        Heading of the section; ``""`` writes no heading.
    units
        Units of keys without a unit suffix.
    skip
        Top-level keys left out (a job's report shows them its own way).
    unit
        The unit the enclosing key gave the values (``timings_s``).
    depth
        How deep this call is: from :data:`_MAX_DEPTH` on, sub-dicts are flattened into rows.
    """
    skipped = set(skip)
    rows: list[tuple[str, str, str]] = []
    subs: list[list[str]] = []
    for key, value in metrics.items():
        if key in skipped:
            continue
        name, u = label_and_unit(str(key), unit, units)
        if isinstance(value, Mapping):
            if not value:
                rows.append((name, "none", ""))
            elif depth + 1 >= _MAX_DEPTH:
                for sub, v in _flatten(value):
                    parents, _, last = sub.rpartition(".")
                    sub_name, sub_unit = label_and_unit(last, u, units)
                    path = ": ".join([name, *(p.replace("_", " ") for p in parents.split(".") if p), sub_name])
                    rows.append((path, _value_cell(v), sub_unit))
            else:
                heading = f"{title}: {name}" if title and level <= 3 else name
                subs.append(metrics_tables(value, level=min(level + 1, 6), title=heading, units=units, unit=u,
                                           depth=depth + 1))
        elif isinstance(value, (list, tuple)) and value and all(isinstance(v, Mapping) for v in value):
            subs.append(["", "#" * min(level + 1, 6) + f" {name}", "", *records_table(value, units=units)])
        elif _small_matrix(value):
            subs.append(["", "#" * min(level + 1, 6) + f" {name}" + (f" ({u})" if u else ""), "",
                         *_matrix_table(value)])
        elif isinstance(value, (list, tuple)) and value and all(isinstance(v, str) for v in value) \
                and len(value) > 6:
            items = [f"- {_cell(format_value(v))}" for v in value[:_MAX_ITEMS]]
            if len(value) > _MAX_ITEMS:
                items.append(f"- … {len(value) - _MAX_ITEMS} more in metrics.json")
            subs.append(["", "#" * min(level + 1, 6) + f" {name}", "", *items])
        else:
            rows.append((name, _value_cell(value), u))
    lines: list[str] = []
    if title:
        lines += ["", "#" * level + f" {title}"]
    if rows:
        lines += ["", "| quantity | value | unit |", "|---|---:|---|"]
        lines += [f"| {_cell(n)} | {_cell(v)} | {_cell(u)} |" for n, v, u in rows]
    for section in subs:
        lines += section
    return lines


def _small_matrix(value: Any) -> bool:
    """A list of at most 6 equal rows of at most 6 numbers (a 4×4 transform, a 3×3 covariance)."""
    if not isinstance(value, (list, tuple)) or not 1 < len(value) <= 6:
        return False
    if not all(isinstance(r, (list, tuple)) and len(r) == len(value[0]) for r in value) or not 1 < len(value[0]) <= 6:
        return False
    return all(isinstance(x, (int, float)) and not isinstance(x, bool) for r in value for x in r)


def _matrix_table(rows: Sequence[Sequence[float]]) -> list[str]:
    lines = ["| row | " + " | ".join(str(j) for j in range(len(rows[0]))) + " |", "|---|" + "---:|" * len(rows[0])]
    lines += [f"| {i} | " + " | ".join(format_value(float(x)) for x in r) + " |" for i, r in enumerate(rows)]
    return lines


def _value_cell(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return _list_summary(value)
    if isinstance(value, Mapping):
        return f"{len(value)} entries (metrics.json)"
    return format_value(value)


def figure_links(folder: Path, *, exclude: Iterable[str] = ()) -> list[str]:
    """``![name](file)`` lines for the figures in ``folder`` (and its subfolders), minus ``exclude``."""
    skip = set(exclude)
    found = sorted(p.relative_to(folder).as_posix() for p in _files(folder)
                   if p.suffix.lower() in FIGURE_SUFFIXES)
    found = [f for f in found if f not in skip]
    lines: list[str] = []
    for rel in found[:_MAX_FIGURES]:
        lines += [f"![{Path(rel).stem.replace('_', ' ')}]({rel})", ""]
    if len(found) > _MAX_FIGURES:
        lines += [f"… {len(found) - _MAX_FIGURES} more figures in the folder.", ""]
    return lines


def _linked(text: str) -> set[str]:
    """The targets of the ``![…](…)`` images in ``text``."""
    out = set()
    start = text.find("](")
    while start >= 0:
        end = text.find(")", start)
        if end < 0:
            break
        out.add(text[start + 2: end].strip())
        start = text.find("](", end)
    return out


def link_missing_figures(folder: Path, text: str) -> str:
    """``text`` (a report) with a "More figures" section linking every figure it does not link yet."""
    lines = figure_links(folder, exclude=_linked(text))
    if not lines:
        return text
    return text.rstrip("\n") + "\n\n## More figures\n\n" + "\n".join(lines)


def command_line() -> str | None:
    """The ``posekit …`` command line of this process, or None when it is not the CLI."""
    prog = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else ""
    if prog == "posekit" or sys.argv[0].replace(os.sep, "/").endswith("posekit/__main__.py"):
        return " ".join(["posekit", *sys.argv[1:]])
    return None


def settings_changes(settings: Any) -> list[tuple[str, Any, Any]] | None:
    """``(key, value, default)`` of every setting that differs from its class's default, or None
    when ``settings`` is no dataclass whose defaults can be made."""
    if not dataclasses.is_dataclass(settings) or isinstance(settings, type):
        return None
    try:
        default = type(settings)()
    except TypeError:  # a required field: no defaults to compare with
        return None
    now, then = dict(_flatten(_plain(settings))), dict(_flatten(_plain(default)))
    return [(k, v, then.get(k)) for k, v in now.items() if then.get(k) != v]


def _plain(settings: Any) -> dict[str, Any]:
    return to_jsonable(dataclasses.asdict(settings))


def _files(folder: Path, depth: int = _MAX_FILE_DEPTH) -> list[Path]:
    """The files of ``folder`` and of its subfolders down to ``depth`` levels (not hidden ones: a
    sweep's trials, each a run folder of its own, are deeper and have their own reports)."""
    out: list[Path] = []
    for p in sorted(folder.iterdir()):
        if p.name.startswith("."):
            continue
        if p.is_file():
            out.append(p)
        elif p.is_dir() and depth > 1:
            out += _files(p, depth - 1)
    return out


def _files_table(folder: Path) -> list[str]:
    files = _files(folder)
    lines = ["| file | size |", "|---|---:|"]
    for p in files[:30]:
        lines.append(f"| `{p.relative_to(folder).as_posix()}` | {_size(p.stat().st_size)} |")
    if len(files) > 30:
        lines.append(f"| … {len(files) - 30} more | |")
    return lines


def _size(n: int) -> str:
    for unit, scale in (("MiB", 2 ** 20), ("KiB", 2 ** 10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def generic_report(folder: Path, command: str, metrics: Mapping[str, Any], *, state: str = "complete",
                   settings: Any = None, sections: Sequence[str] = (),
                   units: Mapping[str, str] | None = None) -> str:
    """The ``report.md`` of a job with no report of its own (see the module notes).

    Parameters
    ----------
    folder
        The run folder (its figures are linked, its files listed).
    command
        The command's name (the title).
    metrics
        What ``metrics.json`` holds.
    state
        How the run ended.
    settings
        The run's settings (a dataclass): those that differ from the defaults are listed.
    sections
        The job's own Markdown lines, placed before the metrics (a per-input table).
    units
        Units of metrics keys without a unit suffix.
    """
    lines = [f"# posekit {command}: {folder.name}", "", f"- status: {state}"]
    cli = command_line()
    if cli:
        lines.append(f"- command: `{cli}`")
    changes = settings_changes(settings)
    if changes is None:
        lines.append("- settings: `config.yml`")
    elif not changes:
        lines.append(f"- settings: the defaults (`config.yml`, `posekit config {command}`)")
    else:
        lines += [f"- settings: `config.yml`; {len(changes)} differ{'s' if len(changes) == 1 else ''} from the defaults:", "",
                  "| setting | value | default |", "|---|---|---|"]
        lines += [f"| `{k}` | {_cell(_value_cell(v))} | {_cell(_value_cell(d))} |" for k, v, d in changes[:30]]
    lines += list(sections)
    lines += metrics_tables(metrics, units=units)
    figures = figure_links(folder)
    if figures:
        lines += ["", "## Figures", "", *figures]
    lines += ["", "## Files", "", *_files_table(folder), ""]
    return "\n".join(lines)
